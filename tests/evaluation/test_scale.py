"""Metric scale from the camera height: a flat road seen from a known height."""

import numpy as np
import pytest

from egodepth.evaluation.scale import (
    KITTI_CAMERA_HEIGHT,
    camera_height_scale,
    fit_ground_plane,
    scaled_translations,
    sequence_scale,
)

W, H = 416, 128
# KITTI's P_rect_02 at 416x128 (pixel-centre convention)
K = np.array([[241.7, 0.0, 204.0], [0.0, 246.3, 58.8], [0.0, 0.0, 1.0]])


def road_depth(height=KITTI_CAMERA_HEIGHT, pitch_deg=2.0, roll_deg=1.0, noise=0.0, car=True,
               seed=0):
    """Depth [H,W] of a camera `height` above a flat road (pitched down, rolled), a wall
    30 m ahead above the horizon and, optionally, a car's back 8 m ahead in the lower band."""
    p, r = np.deg2rad(pitch_deg), np.deg2rad(roll_deg)
    Rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    Rz = np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
    n = Rz @ Rx @ np.array([0.0, 1.0, 0.0])  # the road's down normal in camera axes
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays = np.linalg.solve(K, np.stack([u.ravel(), v.ravel(), np.ones(u.size)]))
    down = n @ rays
    with np.errstate(divide="ignore"):
        depth = np.where(down > 1e-6, height / down, np.inf).reshape(H, W)
    depth = np.minimum(depth, 30.0)
    if car:
        depth[int(0.62 * H):int(0.8 * H), 150:260] = 8.0
    if noise:
        depth *= 1 + np.random.default_rng(seed).normal(0, noise, depth.shape)
    return depth, n


@pytest.mark.parametrize("noise", [0.0, 0.01])
def test_flat_road_gives_the_camera_height_within_one_percent(noise):
    depth, n = road_depth(noise=noise)
    plane = fit_ground_plane(depth, K)
    assert plane is not None
    assert plane.height == pytest.approx(KITTI_CAMERA_HEIGHT, rel=0.01)
    assert np.degrees(np.arccos(min(1.0, abs(plane.normal @ n)))) < 1.0


@pytest.mark.parametrize("factor", [0.05, 0.37, 4.0])
def test_scaled_depth_gives_back_the_scale(factor):
    depth, _ = road_depth(height=1.65, noise=0.01)
    ratio = camera_height_scale(depth * factor, K, 1.65)
    assert ratio == pytest.approx(1.0 / factor, rel=0.01)


def test_no_road_gives_none_and_the_sequence_median_skips_it():
    wall = np.full((H, W), 5.0)  # a fronto-parallel wall fills the view: no level plane
    assert fit_ground_plane(wall, K) is None
    assert sequence_scale([2.0, None, 3.0, 2.5]) == (2.5, 3)
    assert sequence_scale([None]) == (None, 0)


def test_synthetic_world_camera_height_is_kittis_rig():
    from egodepth.synth.calib import camera_height

    assert camera_height() == pytest.approx(1.659, abs=1e-3)


def _road_world(tmp_path, height=1.65, frames=3):
    """A KITTI raw tree (tests/eval_trees.py's calibration) of a flat road `height` below
    camera 02 and a wall 30 m ahead; returns (root, file list, true depth [H,W])."""
    from eval_trees import DATE, DRIVE, _write_calib, scan_of_depth
    from eval_trees import H as HT
    from eval_trees import K as K_TREE
    from eval_trees import W as WT
    from PIL import Image

    v, u = np.mgrid[0:HT, 0:WT].astype(np.float64)
    down = (np.linalg.inv(K_TREE) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)]))[1]
    depth = np.minimum(np.where(down > 1e-6, height / np.maximum(down, 1e-6), 30.0), 30.0)
    depth = depth.reshape(HT, WT)
    root = tmp_path / "raw"
    _write_calib(root / DATE)
    drive = root / DATE / DRIVE
    (drive / "image_02" / "data").mkdir(parents=True)
    (drive / "velodyne_points" / "data").mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(frames):
        sparse = depth * (rng.random(depth.shape) < 0.3)
        scan_of_depth(sparse).tofile(drive / "velodyne_points" / "data" / f"{i:010d}.bin")
        Image.fromarray((rng.random((HT, WT, 3)) * 255).astype(np.uint8)).save(
            drive / "image_02" / "data" / f"{i:010d}.png")
    files = tmp_path / "files.txt"
    files.write_text("".join(f"{DATE}/{DRIVE}/image_02/data/{i:010d}.png\n"
                             for i in range(frames)))
    return root, files, depth


def test_eval_depth_camera_height_scaling_is_metric_beside_median(tmp_path):
    import json

    from egodepth.cli import main

    root, files, depth = _road_world(tmp_path)
    pred = np.repeat((0.25 * depth)[None], 3, 0).astype(np.float32)  # scale-free: 1/4
    pred[2, 40:50, 60:120] = 0.25 * 6.0  # a car on the road in the last frame's band
    np.save(tmp_path / "pred.npy", pred)
    out = tmp_path / "out"
    assert main(["eval-depth", "--predictions", str(tmp_path / "pred.npy"), "--kitti-raw",
                 str(root), "--files", str(files), "--gt-depth", "proj-z", "--out", str(out),
                 "--scaling", "camera-height", "--camera-height", "1.65"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["protocol"]["scaling"] == "camera-height" and m["protocol"]["camera_height"] == 1.65
    assert m["scale"]["road_plane_frames"] == 3 and m["scale"]["error_mean_abs"] < 0.01
    # the car is not in the GT: both scalings pay for it alike
    assert m["mean"]["abs_rel"] == pytest.approx(m["median_scaled"]["abs_rel"], rel=0.01)
    assert m["mean"]["abs_rel"] < 0.02
    assert "median-scaled" in (out / "table.md").read_text()
    # a wrong height is a wrong scale, by the same factor
    assert main(["eval-depth", "--predictions", str(tmp_path / "pred.npy"), "--kitti-raw",
                 str(root), "--files", str(files), "--gt-depth", "proj-z", "--out", str(out),
                 "--scaling", "camera-height", "--camera-height", "1.80"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["scale"]["error_median"] == pytest.approx(1.80 / 1.65 - 1, abs=0.01)


def test_a_fixed_scale_is_scored_without_the_gts_scale():
    from egodepth.evaluation.pose import evaluate_trajectory

    n = 40
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, 2, 3] = np.arange(n) * 1.0
    gt[:, 0, 3] = 0.02 * np.arange(n) ** 1.5
    pred = gt.copy()
    pred[:, :3, 3] /= 3.0
    exact, _ = evaluate_trajectory(gt, pred, fixed_scale=3.0)
    off, _ = evaluate_trajectory(gt, pred, fixed_scale=3.3)
    sim3, _ = evaluate_trajectory(gt, pred)
    assert exact.ate_rmse < 1e-6 and sim3.sim3_scale == pytest.approx(3.0)
    assert off.ate_rmse > 0.5  # 10 % too long: the GT does not take it back
    assert off.sim3_scale == 3.3


def test_eval_pose_camera_height_scaling(kitti_odometry, make_checkpoint, tmp_path, monkeypatch):
    """DispNet stubbed to see a flat road 1.65 m below at 1/4 of metric depth: the metric
    trajectory is PoseNet's scaled by 4, SE(3)-aligned, with its error against the GT's."""
    import json

    import egodepth.evaluation._net as net
    from egodepth.cli import main

    root, _ = kitti_odometry
    ckpt = make_checkpoint(tmp_path / "model.pt")
    K = np.array([[100.0, 0, 63.5], [0, 100.0, 31.5], [0, 0, 1]])  # calib.txt's P2, 128x64
    v, u = np.mgrid[0:64, 0:128].astype(np.float64)
    down = (np.linalg.inv(K) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)]))[1]
    road = np.minimum(np.where(down > 1e-6, 1.65 / np.maximum(down, 1e-6), 40.0), 40.0)

    def stub(disp_net, paths, height, width, device, batch_size=8, attention=False):
        for _ in paths:
            yield 0.25 * road.reshape(64, 128), None

    monkeypatch.setattr(net, "predict_depths", stub)
    out = tmp_path / "out"
    assert main(["eval-pose", "--checkpoint", str(ckpt), "--kitti-odometry", str(root),
                 "--sequences", "09", "--out", str(out), "--device", "cpu",
                 "--scaling", "camera-height", "--camera-height", "1.65"]) == 0
    m = json.loads((out / "metrics.json").read_text())["sequences"]["09"]
    metric = m["trajectory_metric"]
    assert metric["scale"] == pytest.approx(4.0, rel=0.01) and metric["road_plane_frames"] == 30
    sim3 = m["trajectory"]["sim3_scale"]
    assert metric["scale_error"] == pytest.approx(metric["scale"] / sim3 - 1)
    assert (out / "trajectories" / "09_pred_metric.kitti.txt").is_file()
    assert "Metric trajectory" in (out / "table.md").read_text()
    assert main(["eval-pose", "--predictions", str(out / "snippets"), "--kitti-odometry",
                 str(root), "--sequences", "09", "--out", str(tmp_path / "o2"),
                 "--scaling", "camera-height"]) == 2


def _steps(n: int, lengths) -> np.ndarray:
    """rel [n-1,4,4]: straight ahead, pair t moving lengths[t] along z."""
    rel = np.tile(np.eye(4), (n - 1, 1, 1))
    rel[:, 2, 3] = lengths
    return rel


def test_scaled_translations_use_the_frame_each_pair_was_read_from():
    # 7 frames, 5-frame snippets: the targets are frames 2..4, so pairs 0-1 take frame 2's
    # scale and pair 5 frame 4's; a frame without a road plane takes the median
    scales = [10.0, 10.0, 2.0, None, 4.0, 10.0, 10.0]
    out = scaled_translations(_steps(7, np.ones(6)), scales, length=5)
    assert out[:, 2, 3].tolist() == [2.0, 2.0, 2.0, 10.0, 4.0, 4.0]
    assert np.array_equal(out[:, :3, :3], np.tile(np.eye(3), (6, 1, 1)))
    with pytest.raises(ValueError, match="no frame"):
        scaled_translations(_steps(7, np.ones(6)), [None] * 7, length=5)


def test_a_normalized_models_translations_are_in_each_frames_mean_depth():
    # trained with loss.normalize_depth, PoseNet's translation is in units of its target's
    # mean depth: a camera moving 1 m a frame past scenes whose mean depth alternates 10 m
    # and 20 m reads 0.1 and 0.05; the metric trajectory must come back at 1 m a frame
    from egodepth.evaluation.pose import chain_relative
    from egodepth.inference import _metric_poses

    n, length = 9, 3
    true_mean = np.array([10.0, 20.0] * 5)[:n]
    raw_scale = 0.5  # metres per network unit: the network's depth is true / 0.5
    read = chain_relative(_steps(n, 1.0 / true_mean[:-1]))
    ratios = [raw_scale] * n
    metric = _metric_poses(read, raw_scale, ratios, list(true_mean / raw_scale), True, length)
    steps = np.diff(metric[:, 2, 3])
    # the pairs at the ends are read from the first / last snippet's target (frames 1, 7)
    assert np.allclose(steps[1:-1], 1.0)
    plain = _metric_poses(read, raw_scale, None, list(true_mean / raw_scale), False, length)
    assert np.allclose(np.diff(plain[:, 2, 3]), raw_scale / true_mean[:-1])
