"""What a held-out drive's yaw error follows: the true motion, cars that move on their own,
the other runs.

  .venv/bin/python studies/learning/yaw_error_sources.py WORLD EVAL_POSE_OUT [EVAL_POSE_OUT ...] \
      [--sequence 03]

WORLD is a synthetic world folder (`egodepth synth` / `reproduce`'s world/: odometry/ and
raw/ with the moving-object masks egodepth_gt/motion_02/); each EVAL_POSE_OUT an `egodepth
eval-pose` output folder, whose trajectories/NN_pred.kitti.txt is chained as eval-pose
chains it. For each run, the per-frame yaw error (predicted minus true yaw rate, degrees a
frame) less its least-squares fit on the true yaw rate (eval-pose's slope and bias), i.e.
its noise; that noise's correlation with each true motion axis and with the fraction of
moving-object pixels in the frame pair. Then for the runs together: how much of the noise
they share (the mean of their errors and its correlations), and each pair's correlation.
A noise that the runs share and that follows the moving pixels is a property of the input,
not of one network's weights (docs/learning.md, section 27).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from PIL import Image

from egodepth.data.kitti_odometry import read_poses
from egodepth.evaluation.motion import per_frame_motion

AXES = ("tx", "ty", "tz", "yaw", "pitch", "roll")


def moving_fraction(world: Path, sequence: str) -> np.ndarray:
    """Per frame pair (t, t+1): the mean fraction of moving-object pixels of the two frames."""
    summary = json.loads((world / "synth_summary.json").read_text())
    drive = summary["drives"][summary["sequences"].index(sequence)]
    date = drive[:10]
    folder = world / summary["raw_root"] / date / drive / "egodepth_gt" / "motion_02"
    files = sorted(folder.glob("*.png"))
    if not files:
        raise SystemExit(f"{folder}: no moving-object masks (expected a synthetic world)")
    per_frame = np.array([(np.asarray(Image.open(f)) > 127).mean() for f in files])
    return (per_frame[:-1] + per_frame[1:]) / 2


def noise(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """The yaw error less its least-squares line on the true yaw (slope and bias)."""
    error = pred - true
    return error - np.polyval(np.polyfit(true, error, 1), true)


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1]) if a.std() > 0 and b.std() > 0 else float("nan")


def sources(world: Path, runs: list[Path], sequence: str) -> dict:
    gt = per_frame_motion(read_poses(world / "odometry" / "poses" / f"{sequence}.txt"))
    moving = moving_fraction(world, sequence)
    true_yaw = np.degrees(gt[:, 3])
    noises = []
    out: dict = {"true_yaw_spread_deg": round(float(true_yaw.std()), 4), "runs": {}}
    for run in runs:
        pred = per_frame_motion(read_poses(run / "trajectories" / f"{sequence}_pred.kitti.txt"))
        n = noise(np.degrees(pred[:, 3]), true_yaw)
        noises.append(n)
        out["runs"][str(run)] = _row(n, gt, moving)
    if len(runs) > 1:
        shared = np.mean(noises, 0)
        out["shared"] = _row(shared, gt, moving)
        out["pairwise_correlation"] = np.corrcoef(noises).round(2).tolist()
    return out


def _row(n: np.ndarray, gt: np.ndarray, moving: np.ndarray) -> dict:
    return {
        "noise_std_deg": round(float(n.std()), 4),
        "corr_moving_pixels": round(_corr(n, moving), 2),
        "corr_true": {a: round(_corr(n, gt[:, i]), 2) for i, a in enumerate(AXES)},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("world", type=Path)
    ap.add_argument("runs", nargs="+", type=Path, metavar="EVAL_POSE_OUT")
    ap.add_argument("--sequence", default="03")
    a = ap.parse_args()
    print(json.dumps(sources(a.world, a.runs, a.sequence), indent=1))


if __name__ == "__main__":
    main()
