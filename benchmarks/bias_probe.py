"""Where does a trained PoseNet's yaw bias on a held-out drive come from? (docs/learning.md,
sections 22-23)

  .venv/bin/python benchmarks/bias_probe.py CHECKPOINT [--world-seed 0] [--drives 4]
      [--frames 100] [--out runs/bias_probe]

Scores the checkpoint's raw pose on the held-out drive of the synthetic world several ways
and prints, per way, eval-pose's fit of the per-frame yaw (predicted = slope x true + bias)
as JSON. Every world below is the same world rendered again with one thing changed, every
random draw kept (so road, facades and trajectory are the same):
- as trained, the world as `reproduce` renders it;
- without its traffic: is the bias the moving cars?
- every drive lit by the sun of training drive 0 (its direction only; each drive keeps its
  own colours and exposure), and, as the control, drive 0's colours and exposure under each
  drive's own sun: is it the light?
- the ego car in the road's middle instead of its right lane (no traffic, which would drive
  through it), under its own sun and under drive 0's: is it the scene's asymmetry?
- less PoseNet's reading of a still snippet (`model.pose_zero_reference=rotation`, switched
  on in the loaded network only): is it a reading of the scene rather than of the motion?
- averaged with the snippet played backwards (`model.pose_reversed_rotation`, likewise):
  does it keep its sign when time runs the other way?
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from egodepth import inference, pipeline
from egodepth.cli import main as cli
from egodepth.synth import world as synth_world

# world name -> what is changed: traffic kept, the ego lane's offset from the road's middle
# (metres), and what of drive 0's lighting every drive takes (None, "sun" or "colours")
WORLDS = {
    "world": (True, synth_world.LANE_OFFSET, None),
    "world_no_traffic": (False, synth_world.LANE_OFFSET, None),
    "world_sun_of_drive_0": (True, synth_world.LANE_OFFSET, "sun"),
    "world_colours_of_drive_0": (True, synth_world.LANE_OFFSET, "colours"),
    "world_ego_in_the_middle": (False, 0.0, None),
    "world_ego_in_the_middle_sun_of_drive_0": (False, 0.0, "sun"),
}
PROBES = {  # name -> (world, the PoseNet attribute and value switched on after loading)
    "as trained": ("world", None),
    "no traffic": ("world_no_traffic", None),
    "the sun of drive 0": ("world_sun_of_drive_0", None),
    "the colours of drive 0": ("world_colours_of_drive_0", None),
    "ego in the road's middle": ("world_ego_in_the_middle", None),
    "ego in the middle, the sun of drive 0": ("world_ego_in_the_middle_sun_of_drive_0", None),
    "less a still snippet": ("world", ("zero_reference", "rotation")),
    "with the backward reading": ("world", ("reversed_rotation", True)),
}


def _lighting(draw, keep: str | None):
    """random_lighting that still makes every draw, but gives each drive drive 0's sun
    direction (keep="sun") or drive 0's lighting except the sun direction (keep="colours")."""
    first = []

    def lighting(rng):
        lt = draw(rng)
        if not first:
            first.append(lt)
        if keep == "sun":
            return dataclasses.replace(lt, sun_dir=first[0].sun_dir)
        return dataclasses.replace(first[0], sun_dir=lt.sun_dir)

    return draw if keep is None else lighting


def _world(out: Path, a, traffic: bool, lane_offset: float, keep_of_drive_0: str | None):
    saved = synth_world._traffic, synth_world.random_lighting, synth_world.LANE_OFFSET
    draw = saved[0]

    def no_traffic(*args):
        draw(*args)  # the same random draws, so the rest of the world is unchanged
        return []

    synth_world._traffic = draw if traffic else no_traffic
    synth_world.random_lighting = _lighting(saved[1], keep_of_drive_0)
    synth_world.LANE_OFFSET = lane_offset
    try:
        return pipeline.make_world(out, drives=a.drives, frames=a.frames, size=(416, 128),
                                   seed=a.world_seed, velo_azimuth_step=0.16)
    finally:
        synth_world._traffic, synth_world.random_lighting, synth_world.LANE_OFFSET = saved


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
    worlds = {name: _world(out / name, a, *spec) for name, spec in WORLDS.items()}
    for i, (name, (world, probe)) in enumerate(PROBES.items()):
        row = _score(a, worlds[world], probe, out / f"eval_{i}")
        print(json.dumps({"probe": name, "sequences": row}), flush=True)


if __name__ == "__main__":
    main()
