"""Where does a snippet ATE come from? Swap parts of the predicted motion for the truth.

  .venv/bin/python studies/learning/pose_error_split.py EVAL_POSE_OUT KITTI_ODOMETRY [--sequence 03]
  .venv/bin/python studies/learning/pose_error_split.py --truth-only KITTI_ODOMETRY|POSES \
      [--sequence 03]

EVAL_POSE_OUT is an `egodepth eval-pose` output folder (its snippets/NN/ files). Each
snippet is taken apart into its four steps T_{k from k+1}; one part of every step is
replaced by the truth's (the translation's direction, its x/y/z component scaled to the
prediction's length, its length, the rotation), the snippet is chained again and scored by
the same snippet ATE; then how much of the speed profile within a snippet the prediction
reads (`speed_profile`: slope and correlation of each step's length over its snippet's
mean, docs/learning.md section 33). The truth itself with one part removed (tx = 0, ty = 0,
or tx from the circular-motion rule of `evaluation.motion_prior`) says what a method blind
to that part can reach at best; "constant speed" gives every step the snippet's mean
length. Then the share of each camera axis in the squared position error (after the
protocol's scale), and how much of the true sideways step the turn explains (least-squares
fit of tx on tz*ry, ry and the roll; R^2). docs/learning.md, section 18.

--truth-only takes no prediction: the truth's rows alone, each as a fraction of constant
velocity's (straight ahead at constant speed), for any pose file in KITTI's format (a real
KITTI sequence too). They say what a world's drive asks of a method before it can score
0.7x constant velocity: "truth, ty = 0 at constant speed" is what a method scores that gets
every rotation and the sideways steps exactly, but neither the speed profile within a snippet
nor the vertical step ty (the body's heave on its suspension), section 24.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from egodepth.data.kitti_odometry import read_poses
from egodepth.evaluation.motion import motion_vectors
from egodepth.evaluation.motion_prior import circular_steps
from egodepth.evaluation.pose import (
    chain_relative,
    compute_snippet_ate,
    gt_snippet,
    read_snippets,
    snippet_starts,
)


def _steps(P: np.ndarray) -> np.ndarray:
    return np.linalg.inv(P[:-1]) @ P[1:]


def _true_part(p: np.ndarray, g: np.ndarray, part: str) -> np.ndarray:
    """Prediction steps p [4,4,4] with `part` taken from the true steps g."""
    q = p.copy()
    length = np.linalg.norm(p[:, :3, 3], axis=1, keepdims=True)
    g_unit = g[:, :3, 3] / np.linalg.norm(g[:, :3, 3], axis=1, keepdims=True).clip(1e-12)
    if part == "rotation":
        q[:, :3, :3] = g[:, :3, :3]
    elif part == "direction":
        q[:, :3, 3] = g_unit * length
    elif part == "lengths":  # the speed profile; the protocol's scale takes the mean
        q[:, :3, 3] = p[:, :3, 3] / length.clip(1e-12) * np.linalg.norm(g[:, :3, 3], axis=1,
                                                                          keepdims=True)
    else:  # one axis, at the prediction's length
        i = "xyz".index(part[-1])
        q[:, i, 3] = g_unit[:, i] * length[:, 0]
    return q


def split(pred: dict[int, np.ndarray], gt: np.ndarray) -> dict:
    variants = {
        "prediction": lambda p, g: p,
        "true rotation": lambda p, g: _true_part(p, g, "rotation"),
        "true direction": lambda p, g: _true_part(p, g, "direction"),
        "true tx": lambda p, g: _true_part(p, g, "tx"),
        "true ty": lambda p, g: _true_part(p, g, "ty"),
        "true tz": lambda p, g: _true_part(p, g, "tz"),
        "true lengths": lambda p, g: _true_part(p, g, "lengths"),
        "constant speed": lambda p, g: _constant_speed(p),
        "circular tx": lambda p, g: circular_steps(p),
        "circular tx, true ty": lambda p, g: _true_part(circular_steps(p), g, "ty"),
        **{name: (lambda p, g, f=f: f(g)) for name, f in TRUTH_ROWS.items()},
    }
    ate = {k: [] for k in variants}
    sq = np.zeros(3)
    for first, P in sorted(pred.items()):
        G = gt_snippet(gt, first, len(P))
        p, g = _steps(P), _steps(G)
        for name, f in variants.items():
            ate[name].append(compute_snippet_ate(G[:, :3, 3], chain_relative(f(p, g))[:, :3, 3])[0])
        x = P[:, :3, 3] - P[0, :3, 3]
        s = np.sum(G[:, :3, 3] * x) / max(np.sum(x**2), 1e-12)
        sq += np.sum((s * x - G[:, :3, 3]) ** 2, axis=0)
    m = motion_vectors(np.linalg.inv(gt[:-1]) @ gt[1:])  # tx ty tz yaw pitch roll
    A = np.c_[m[:, 2] * m[:, 3], m[:, 3], m[:, 5]]
    coef, *_ = np.linalg.lstsq(A, m[:, 0], rcond=None)
    r2 = 1 - np.sum((A @ coef - m[:, 0]) ** 2) / np.sum((m[:, 0] - m[:, 0].mean()) ** 2)
    return {"snippet_ate": {k: float(np.mean(v)) for k, v in ate.items()},
            "error_share_xyz": (sq / sq.sum()).round(3).tolist(),
            "speed_profile": speed_profile(pred, gt),
            "true_tx_fit": {"tz*yaw, yaw, roll": coef.round(3).tolist(), "r2": round(r2, 3)},
            "true_step_std_m": dict(zip(("tx", "ty", "tz"), m[:, :3].std(0).round(4).tolist(),
                                        strict=True))}


def speed_profile(pred: dict[int, np.ndarray], gt: np.ndarray, *,
                  min_step_m: float = 0.05) -> dict:
    """How much of the speed profile within a snippet the prediction reads: each step's
    length over its snippet's mean length, minus 1, predicted against true, over the
    snippets whose true mean step is at least min_step_m (a standing car has no profile).
    slope 1 = read in full, 0 = every snippet at constant speed; the two spreads say how
    uneven the true and the predicted snippets are."""
    p_all, g_all = [], []
    for first, P in sorted(pred.items()):
        lp = np.linalg.norm(_steps(P)[:, :3, 3], axis=1)
        lg = np.linalg.norm(_steps(gt_snippet(gt, first, len(P)))[:, :3, 3], axis=1)
        if lg.mean() >= min_step_m and lp.mean() > 0:
            p_all.append(lp / lp.mean() - 1)
            g_all.append(lg / lg.mean() - 1)
    if not g_all:
        return {"snippets": 0}
    p, g = np.concatenate(p_all), np.concatenate(g_all)
    return {"snippets": len(g_all), "slope": round(float(p @ g / max(g @ g, 1e-12)), 3),
            "correlation": round(float(np.corrcoef(p, g)[0, 1]), 3),
            "true_spread": round(float(g.std()), 4), "predicted_spread": round(float(p.std()), 4)}


def truth_split(gt: np.ndarray) -> dict:
    """--truth-only: the truth's rows, and the truth at constant speed with ty = 0, over
    every snippet of the sequence, each also as a fraction of constant velocity's."""
    rows = {**TRUTH_ROWS,
            "truth, ty = 0 at constant speed": lambda g: _constant_speed(_zero(g, 1)),
            "constant velocity": lambda g: _straight(len(g))}
    ate = {k: [] for k in rows}
    for first in snippet_starts(len(gt)):
        G = gt_snippet(gt, first)
        for name, f in rows.items():
            ate[name].append(compute_snippet_ate(G[:, :3, 3],
                                                 chain_relative(f(_steps(G)))[:, :3, 3])[0])
    ate = {k: float(np.mean(v)) for k, v in ate.items()}
    return {"snippet_ate": ate, "of_constant_velocity": {
        k: round(v / ate["constant velocity"], 3) for k, v in ate.items()}}


def _constant_speed(p: np.ndarray) -> np.ndarray:
    """Steps with every translation's length set to the snippet's mean length."""
    q = p.copy()
    length = np.linalg.norm(p[:, :3, 3], axis=1, keepdims=True)
    q[:, :3, 3] = p[:, :3, 3] / length.clip(1e-12) * length.mean()
    return q


def _straight(n: int) -> np.ndarray:
    """n unit steps straight ahead (+z): constant velocity's snippet, in steps."""
    q = np.tile(np.eye(4), (n, 1, 1))
    q[:, 2, 3] = 1.0
    return q


def _zero(g: np.ndarray, axis: int) -> np.ndarray:
    q = g.copy()
    q[:, axis, 3] = 0.0
    return q


# the truth with one part removed: what a method blind to that part can reach at best
TRUTH_ROWS = {
    "truth, tx = 0": lambda g: _zero(g, 0),
    "truth, ty = 0": lambda g: _zero(g, 1),
    "truth, circular tx": circular_steps,
    "truth, constant speed": _constant_speed,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", metavar="EVAL_POSE_OUT KITTI_ODOMETRY")
    ap.add_argument("--sequence", default="03")
    ap.add_argument("--truth-only", action="store_true",
                    help="one path: KITTI_ODOMETRY or a poses file; the truth's rows alone")
    a = ap.parse_args()
    if len(a.paths) != (1 if a.truth_only else 2):
        ap.error("expected EVAL_POSE_OUT KITTI_ODOMETRY, or --truth-only and one path")
    truth = Path(a.paths[-1])
    gt = read_poses(truth if truth.is_file() else truth / "poses" / f"{a.sequence}.txt")
    if a.truth_only:
        print(json.dumps(truth_split(gt), indent=1))
        return
    pred = read_snippets(Path(a.paths[0]) / "snippets" / a.sequence)
    print(json.dumps(split(pred, gt), indent=1))


if __name__ == "__main__":
    main()
