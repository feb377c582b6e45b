"""Batches/s of SnippetDataset + DataLoader at 128x416, batch 4, with 0 and 2 workers.

Builds a throw-away prepared folder (random-texture frames, depth, poses, as a synthetic
world has) so it needs no data. Prints one JSON object.

    .venv/bin/python benchmarks/dataloader.py [--batches 40] [--no-augment] [--workers 0,2]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from torch.utils.data import DataLoader

from egodepth.config import AugmentConfig
from egodepth.data.batch import collate
from egodepth.data.dataset import SnippetDataset
from egodepth.data.kitti_odometry import write_poses

H, W, BATCH = 128, 416, 4


def make_folder(root: Path, frames: int) -> None:
    rng = np.random.default_rng(0)
    seq = root / "seq"
    (seq / "depth").mkdir(parents=True)
    base = rng.integers(0, 256, (H * 2, W * 2, 3), dtype=np.uint8)
    for i in range(frames):
        # shifted crops of one noise image: compresses like real frames, not like pure noise
        arr = np.ascontiguousarray(base[i % H : i % H + H, i : i + W])
        Image.fromarray(arr).save(seq / f"{i:06d}.png", compress_level=1)
        np.save(seq / "depth" / f"{i:06d}.npy", rng.uniform(1, 80, (H, W)).astype(np.float32))
    (seq / "cam.txt").write_text("241.7 0 208\n0 246.3 60\n0 0 1\n")
    poses = np.tile(np.eye(4), (frames, 1, 1))
    poses[:, 2, 3] = np.arange(frames)
    write_poses(seq / "poses.txt", poses)
    (seq / ".done").write_text(json.dumps({"frames": frames}))
    (root / "train.txt").write_text("".join(f"seq {t}\n" for t in range(2, frames - 2)))


def measure(ds: SnippetDataset, workers: int, batches: int) -> float:
    loader = DataLoader(ds, batch_size=BATCH, shuffle=True, num_workers=workers,
                        collate_fn=collate, drop_last=True, persistent_workers=workers > 0)
    it = iter(loader)
    next(it)  # worker start-up is not the steady-state rate
    start = time.perf_counter()
    n = 0
    while n < batches:
        try:
            next(it)
        except StopIteration:
            it = iter(loader)
            continue
        n += 1
    return n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, default=40)
    parser.add_argument("--augment", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--workers", default="0,2", help="comma-separated worker counts (0,2)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        make_folder(root, frames=60)
        ds = SnippetDataset(root, height=H, width=W, snippet_length=3,
                            augment=AugmentConfig() if args.augment else None)
        result = {
            "benchmark": "dataloader",
            "size": [H, W],
            "batch_size": BATCH,
            "snippet_length": 3,
            "augment": args.augment,
            "batches_per_s": {
                f"workers_{w}": round(measure(ds, w, args.batches), 2)
                for w in (int(v) for v in args.workers.split(","))
            },
            "torch_threads": torch.get_num_threads(),
        }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
