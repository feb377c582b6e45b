"""Metric scale from the camera height: a flat road seen from a known height."""

import numpy as np
import pytest

from egodepth.evaluation.scale import (
    KITTI_CAMERA_HEIGHT,
    camera_height_scale,
    fit_ground_plane,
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
