"""The first training steps of every preset on a tiny rendered world, as logged to
TensorBoard: the record `test_preset_steps.py` holds each preset to.

Run as a script to write the record (`python tests/training/preset_steps.py`) after a change
that is meant to move what a preset learns; a change that is not must leave it as it is.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch

RECORD = Path(__file__).with_name("preset_steps.json")
STEPS = 4
# every preset at cpu_small's input size, so the paper presets' full-width networks cost
# seconds here; each preset's own augmentation, losses, clips and optimizer as they ship
OVERRIDES = [
    "data.height=64", "data.width=208", "data.num_workers=0", "optim.batch_size=2",
    f"train.max_steps={STEPS}", "train.val_every=0", "train.val_batches=2",
    "train.log_every=1", "train.image_every=0", "train.checkpoint_every=0",
    "train.device=cpu", "train.seed=3",
]
# scalars that depend on the wall clock, not on the arithmetic
UNTIMED = ("train/samples_per_s",)


def tiny_world(root: Path) -> Path:
    """A prepared folder from 2 rendered drives of 14 frames at 208x64 (with ground truth,
    so the final validation computes depth and pose metrics)."""
    from egodepth.data.prepare import prepare_kitti_raw
    from egodepth.synth import synthesize

    synthesize(root / "raw", layout="raw", drives=2, frames=14, size=(208, 64),
               velodyne=False, seed=5)
    prepare_kitti_raw(root / "raw", root / "prepared", size=(64, 208), cameras=(2,),
                      test_scenes=None)
    return root / "prepared"


def preset_scalars(preset: str, data: Path, out: Path) -> dict[str, list[float]]:
    """Every scalar `egodepth train` logs for `preset` on `data`, by tag, in step order."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from egodepth.config import load_config, preset_path
    from egodepth.training.trainer import train

    cfg = load_config(preset_path(preset), [*OVERRIDES, f"data.root={data}"])
    before = torch.get_num_threads()
    torch.set_num_threads(1)  # the record is one thread's arithmetic
    try:
        train(cfg, out, progress=False)
    finally:
        torch.set_num_threads(before)
    events = EventAccumulator(str(out)).Reload()
    return {tag: [e.value for e in events.Scalars(tag)]
            for tag in sorted(events.Tags()["scalars"]) if tag not in UNTIMED}


def record(root: Path) -> dict:
    from egodepth.config import PRESETS

    data = tiny_world(root)
    return {p: preset_scalars(p, data, root / p) for p in PRESETS}


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        RECORD.write_text(json.dumps(record(Path(tmp)), indent=1) + "\n")
    print(f"wrote {RECORD}", file=sys.stderr)
