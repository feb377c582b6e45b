"""eval-pose --predictions on full KITTI trajectories (ORB-SLAM / kitti-odom-eval format):
trajectories whose errors are known by hand score those errors, the ground truth zero."""

import json
import math

import numpy as np
import pytest

from egodepth.cli import main
from egodepth.data.kitti_odometry import write_poses


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _chain(steps: list[np.ndarray]) -> np.ndarray:
    """Relative poses T_{t from t+1} -> [N,4,4] T_world_from_t, frame 0 = identity."""
    out = [np.eye(4)]
    for T in steps:
        out.append(out[-1] @ T)
    return np.stack(out)


def _step(yaw: float, forward: float = 1.0) -> np.ndarray:
    """Move `forward` metres along the camera's z, then turn by `yaw` about its y."""
    T = np.eye(4)
    T[:3, :3] = _rot_y(yaw)
    T[2, 3] = forward
    return T


def _odometry_root(tmp_path, seq: str, gt: np.ndarray):
    """The part of a KITTI odometry tree that --predictions reads: poses/NN.txt, times.txt."""
    root = tmp_path / "odom"
    (root / "sequences" / seq).mkdir(parents=True)
    (root / "poses").mkdir()
    write_poses(root / "poses" / f"{seq}.txt", gt)
    (root / "sequences" / seq / "times.txt").write_text(
        "".join(f"{0.1 * i:e}\n" for i in range(len(gt))))
    return root


def _score(root, predictions, out, *sequences):
    rc = main(["eval-pose", "--predictions", str(predictions), "--kitti-odometry", str(root),
               "--sequences", *sequences, "--out", str(out)])
    assert rc == 0
    return json.loads((out / "metrics.json").read_text())


N = 130  # 1 m a frame: 129 m, so KITTI's 100 m segments start at frames 0, 10 and 20


def test_the_ground_truth_itself_scores_zero(tmp_path):
    gt = _chain([_step(0.01 * math.sin(0.1 * t)) for t in range(N - 1)])
    gt = np.array([[1, 0, 0, 5.0], [0, 1, 0, -2], [0, 0, 1, 7], [0, 0, 0, 1]]) @ gt  # any world
    root = _odometry_root(tmp_path, "00", gt)
    (tmp_path / "pred").mkdir()
    write_poses(tmp_path / "pred" / "00.txt", gt)
    m = _score(root, tmp_path / "pred", tmp_path / "out", "00")
    s, t = m["sequences"]["00"]["snippet"], m["sequences"]["00"]["trajectory"]
    assert s["n_snippets"] == N - 4 and s["ate_mean"] < 1e-7 and s["rmse_mean"] < 1e-7
    assert t["sim3_scale"] == pytest.approx(1.0, abs=1e-9) and t["n_segments"] == 3
    for key in ("ate_rmse", "rpe_trans_rmse", "rpe_rot_rmse", "t_err", "r_err"):
        assert t[key] == pytest.approx(0.0, abs=1e-5), key
    assert m["protocol"]["predictions"] == {"00": f"KITTI trajectory file {tmp_path}/pred/00.txt"}
    assert "as given" in m["protocol"]["chaining"]
    assert "as given" in (tmp_path / "out" / "table.md").read_text()


def test_a_constant_scale_is_removed_by_every_protocol(tmp_path):
    """A monocular method's trajectory at 2.5x the true scale: the Sim(3) scale is 1/2.5 and
    every error is zero, the snippet ATE too (its own least-squares scale)."""
    gt = _chain([_step(0.02) for _ in range(N - 1)])  # an arc: not collinear
    pred = gt.copy()
    pred[:, :3, 3] *= 2.5
    root = _odometry_root(tmp_path, "09", gt)
    write_poses(tmp_path / "09.txt", pred)
    m = _score(root, tmp_path / "09.txt", tmp_path / "out", "09")  # one FILE, one sequence
    s, t = m["sequences"]["09"]["snippet"], m["sequences"]["09"]["trajectory"]
    assert t["sim3_scale"] == pytest.approx(0.4, rel=1e-9)
    assert s["ate_mean"] < 1e-7  # the files hold 10 significant digits
    for key in ("ate_rmse", "rpe_trans_rmse", "rpe_rot_rmse", "t_err", "r_err"):
        assert t[key] == pytest.approx(0.0, abs=1e-5), key


def test_a_per_frame_yaw_drift_scores_what_it_is_by_hand(tmp_path):
    """GT straight ahead at 1 m a frame; the prediction turns by d = 0.2° every frame. By
    hand: every pair's rotation error is d (RPE), every 100 m segment spans 101 frames and
    turns 101 d (r_err = 101 d / 100 m), its translation error is |(0,0,101) - s p_101| with
    p_m = sum_{j<m} R_y(j d) e_z and s the Sim(3) scale, and every snippet is the same one."""
    d = math.radians(0.2)
    gt = _chain([_step(0.0) for _ in range(N - 1)])
    pred = _chain([_step(d) for _ in range(N - 1)])
    root = _odometry_root(tmp_path, "10", gt)
    (tmp_path / "pred").mkdir()
    write_poses(tmp_path / "pred" / "10.txt", pred)
    m = _score(root, tmp_path / "pred", tmp_path / "out", "10")
    s, t = m["sequences"]["10"]["snippet"], m["sequences"]["10"]["trajectory"]

    assert t["rpe_rot_rmse"] == pytest.approx(0.2, rel=1e-6)
    assert t["n_segments"] == 3
    assert t["r_err"] == pytest.approx(101 * 0.2 / 100 * 100, rel=1e-6)  # deg / 100 m

    def p(k):  # the prediction's position k frames after a snippet's or segment's first
        return sum(_rot_y(j * d) @ np.array([0.0, 0, 1]) for j in range(k))

    err = np.linalg.norm(np.array([0, 0, 101.0]) - t["sim3_scale"] * p(101))
    assert t["t_err"] == pytest.approx(100 * err / 100, rel=1e-6)  # %

    # the snippet ATE by SfMLearner's formula on the 5 positions written out
    gt_xyz = np.array([[0, 0, k] for k in range(5)], float)
    pred_xyz = np.stack([p(k) if k else np.zeros(3) for k in range(5)])
    scale = np.sum(gt_xyz * pred_xyz) / np.sum(pred_xyz**2)
    ate = math.sqrt(np.sum((scale * pred_xyz - gt_xyz) ** 2)) / 5
    assert ate > 0
    # (the files' 10 significant digits on positions up to 130 m: about 1e-7 m)
    assert s["ate_mean"] == pytest.approx(ate, abs=1e-6) and s["ate_std"] < 1e-6
    assert s["rmse_mean"] == pytest.approx(ate * 5 / 2, abs=1e-6)  # sqrt(sum / 4)


def test_a_checkpoints_own_trajectory_file_rescores_to_its_trajectory_metrics(
        kitti_odometry, tmp_path, make_checkpoint):
    ckpt = make_checkpoint(tmp_path / "m.pt")
    root, _ = kitti_odometry
    common = ["--kitti-odometry", str(root), "--sequences", "09"]
    assert main(["eval-pose", "--checkpoint", str(ckpt), *common, "--out", str(tmp_path / "a"),
                 "--device", "cpu"]) == 0
    (tmp_path / "traj").mkdir()
    (tmp_path / "traj" / "09.txt").write_text(
        (tmp_path / "a" / "trajectories" / "09_pred.kitti.txt").read_text())
    b = _score(root, tmp_path / "traj", tmp_path / "b", "09")["sequences"]["09"]["trajectory"]
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())["sequences"]["09"]
    assert a["trajectory"]["ate_rmse"] > 0
    for key in ("ate_rmse", "sim3_scale", "rpe_trans_rmse", "rpe_rot_rmse"):
        assert b[key] == pytest.approx(a["trajectory"][key], rel=1e-6), key


def test_bad_trajectory_files_are_named(tmp_path, capsys):
    gt = _chain([_step(0.02) for _ in range(29)])
    root = _odometry_root(tmp_path, "09", gt)
    argv = ["eval-pose", "--kitti-odometry", str(root), "--out", str(tmp_path / "o")]
    write_poses(tmp_path / "short.txt", gt[:-3])
    assert main([*argv, "--predictions", str(tmp_path / "short.txt"), "--sequences", "9"]) == 2
    assert "short.txt: 27 poses for a sequence of 30 frames" in capsys.readouterr().err
    skew = gt.copy()
    skew[4, :3, :3] *= 2
    write_poses(tmp_path / "skew.txt", skew)
    assert main([*argv, "--predictions", str(tmp_path / "skew.txt"), "--sequences", "9"]) == 2
    assert "skew.txt:5: the left 3x3 is not a rotation" in capsys.readouterr().err
    write_poses(tmp_path / "one.txt", gt)
    assert main([*argv, "--predictions", str(tmp_path / "one.txt"), "--sequences", "9",
                 "10"]) == 2
    assert "one trajectory file scores one sequence" in capsys.readouterr().err
    assert not (tmp_path / "o" / "metrics.json").exists()
