"""The circular-motion prior (evaluation.motion_prior): exact on an arc, in either direction
and over any gap; it moves only the sideways translation; eval-pose applies it when asked."""

from __future__ import annotations

import json

import numpy as np
import pytest

from egodepth.cli import main
from egodepth.data.kitti_odometry import read_poses, read_times
from egodepth.evaluation import pose as P
from egodepth.evaluation.motion_prior import apply_circular_motion, circular_steps


def _arc(n: int, radius: float, step: float) -> np.ndarray:
    """T_world_from_cam [n,4,4] of a camera moving along its heading on a circle in the
    x-z plane (camera axes: x right, y down, z forward); radius < 0 turns left."""
    phi = np.arange(n) * step / radius
    T = np.tile(np.eye(4), (n, 1, 1))
    c, s = np.cos(phi), np.sin(phi)
    T[:, 0, 0], T[:, 0, 2], T[:, 2, 0], T[:, 2, 2] = c, s, -s, c  # Ry(phi)
    T[:, 0, 3], T[:, 2, 3] = 2 * radius * np.sin(phi / 2) ** 2, radius * s  # 1 - cos, exactly
    return T


@pytest.mark.parametrize("radius", [12.0, -30.0, 1e6])
def test_an_arc_is_left_as_it_is_forwards_backwards_and_over_gaps(radius):
    G = _arc(9, radius, 1.1)
    for gap in (1, 2, 4):
        fwd = np.linalg.inv(G[:-gap]) @ G[gap:]  # T_{k from k+gap}
        back = np.linalg.inv(fwd)  # T_{k+gap from k}
        for T in (fwd, back):
            np.testing.assert_allclose(circular_steps(T), T, atol=1e-12)


def test_only_the_sideways_translation_moves():
    G = _arc(6, 15.0, 1.0)
    T = np.linalg.inv(G[:-1]) @ G[1:]
    noisy = T.copy()
    rng = np.random.default_rng(0)
    noisy[:, 0, 3] += rng.normal(0, 0.05, len(T))  # PoseNet's sideways noise, any sign
    out = circular_steps(noisy)
    np.testing.assert_allclose(out[:, 0, 3], T[:, 0, 3], atol=1e-12)
    keep = np.ones((4, 4), bool)
    keep[0, 3] = False
    np.testing.assert_array_equal(out[:, keep], noisy[:, keep])


def test_snippets_of_an_arc_with_sideways_noise_come_back_exact():
    G = _arc(12, -20.0, 0.9)
    true = {f: P.gt_snippet(G, f) for f in P.snippet_starts(len(G))}
    rng = np.random.default_rng(1)
    noisy = {}
    for f, S in true.items():
        steps = np.linalg.inv(S[:-1]) @ S[1:]
        steps[:, 0, 3] += rng.normal(0, 0.04, len(steps))
        noisy[f] = P.chain_relative(steps)
    fixed = apply_circular_motion(noisy)
    before = P.evaluate_snippets(G, noisy).ate_mean
    after = P.evaluate_snippets(G, fixed).ate_mean
    assert before > 1e-3 and after < 1e-9
    for f in true:
        np.testing.assert_allclose(fixed[f], true[f], atol=1e-9)


def test_eval_pose_applies_it_only_when_asked(kitti_odometry, tmp_path):
    root, _ = kitti_odometry
    G = read_poses(root / "poses" / "09.txt")
    rng = np.random.default_rng(2)
    snippets = {}
    for f in P.snippet_starts(len(G)):
        steps = np.linalg.inv(P.gt_snippet(G, f)[:-1]) @ P.gt_snippet(G, f)[1:]
        steps[:, 0, 3] += rng.normal(0, 0.05, len(steps))
        snippets[f] = P.chain_relative(steps)
    P.write_snippets(tmp_path / "pred", snippets, read_times(root / "sequences/09/times.txt"))
    common = ["eval-pose", "--predictions", str(tmp_path / "pred"), "--kitti-odometry",
              str(root), "--sequences", "09"]
    assert main([*common, "--out", str(tmp_path / "plain")]) == 0
    assert main([*common, "--out", str(tmp_path / "prior"), "--motion-prior", "circular"]) == 0
    plain, prior = (json.loads((tmp_path / d / "metrics.json").read_text())
                    for d in ("plain", "prior"))
    assert (plain["protocol"]["motion_prior"], prior["protocol"]["motion_prior"]) == \
        ("none", "circular")
    assert "circular motion" in (tmp_path / "prior" / "table.md").read_text()
    ate = [m["sequences"]["09"]["snippet"]["ate_mean"] for m in (plain, prior)]
    assert ate[1] < 0.5 * ate[0]


def test_eval_pose_of_a_checkpoint_with_refinement_and_the_prior(kitti_odometry, tmp_path,
                                                                  make_checkpoint):
    ckpt = make_checkpoint(tmp_path / "m.pt", 5)
    root, _ = kitti_odometry
    assert main(["eval-pose", "--checkpoint", str(ckpt), "--kitti-odometry", str(root),
                 "--sequences", "09", "--device", "cpu", "--out", str(tmp_path / "out"),
                 "--refine-steps", "2", "--motion-prior", "circular"]) == 0
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert (m["protocol"]["refine_steps"], m["protocol"]["motion_prior"]) == (2, "circular")
    for S in P.read_snippets(tmp_path / "out" / "snippets" / "09").values():
        steps = np.linalg.inv(S[:-1]) @ S[1:]
        np.testing.assert_allclose(circular_steps(steps), steps, atol=1e-7)
