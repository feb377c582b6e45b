"""Where does a trained PoseNet's yaw bias on a held-out drive come from? (docs/learning.md,
section 22)

  .venv/bin/python benchmarks/bias_probe.py CHECKPOINT [--world-seed 0] [--drives 4]
      [--frames 100] [--out runs/bias_probe]

Scores the checkpoint's raw pose on the held-out drive of the synthetic world four ways and
prints, per way, eval-pose's fit of the per-frame yaw (predicted = slope x true + bias) as
JSON:
- as trained, on the world as `reproduce` renders it;
- on the same world rendered again without its traffic (every random draw kept, so road,
  facades and trajectory are the same): is the bias the moving cars?
- less PoseNet's reading of a still snippet (`model.pose_zero_reference=rotation`, switched
  on in the loaded network only): is it a reading of the scene rather than of the motion?
- averaged with the snippet played backwards (`model.pose_reversed_rotation`, likewise):
  does it keep its sign when time runs the other way?
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from egodepth import inference, pipeline
from egodepth.cli import main as cli
from egodepth.synth import world as synth_world

PROBES = {  # name -> (world, the PoseNet attribute and value switched on after loading)
    "as trained": ("world", None),
    "no traffic": ("world_no_traffic", None),
    "less a still snippet": ("world", ("zero_reference", "rotation")),
    "with the backward reading": ("world", ("reversed_rotation", True)),
}


def _world(out: Path, a, *, traffic: bool):
    draw = synth_world._traffic

    def no_traffic(*args):
        draw(*args)  # the same random draws, so the rest of the world is unchanged
        return []

    synth_world._traffic = draw if traffic else no_traffic
    try:
        return pipeline.make_world(out, drives=a.drives, frames=a.frames, size=(416, 128),
                                   seed=a.world_seed, velo_azimuth_step=0.16)
    finally:
        synth_world._traffic = draw


def _score(a, world, probe: tuple | None, out: Path) -> dict:
    load = inference.load_networks

    def switched(*args, **kwargs):
        disp_net, pose_net, cfg = load(*args, **kwargs)
        setattr(pose_net, *probe)
        return disp_net, pose_net, cfg

    inference.load_networks = switched if probe else load
    try:
        if cli(["eval-pose", "--checkpoint", a.checkpoint, "--kitti-odometry",
                str(world.odometry_root), "--sequences", *world.test_sequences,
                "--out", str(out)]) != 0:
            raise SystemExit(f"eval-pose failed for {out}")
    finally:
        inference.load_networks = load
    metrics = json.loads((out / "metrics.json").read_text())
    return {seq: {k: r["motion"]["heading_deg"][k]
                  for k in ("fit_slope", "fit_bias_per_frame", "predicted", "true")}
            for seq, r in metrics["sequences"].items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--world-seed", type=int, default=0)
    ap.add_argument("--drives", type=int, default=4)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--out", default="runs/bias_probe")
    a = ap.parse_args()
    out = Path(a.out)
    worlds = {name: _world(out / name, a, traffic=name == "world")
              for name in ("world", "world_no_traffic")}
    for i, (name, (world, probe)) in enumerate(PROBES.items()):
        row = _score(a, worlds[world], probe, out / f"eval_{i}")
        print(json.dumps({"probe": name, "sequences": row}), flush=True)


if __name__ == "__main__":
    main()
