import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from egodepth.evaluation.motion import (
    cap_fraction,
    diagnostics_table,
    floor_fraction,
    motion_diagnostics,
    per_frame_motion,
)


def _drive(n=60, seed=0, yaw_gain=1.0, lateral=0.0, scale=1.0):
    """A drive forward 1 m/frame with a varying yaw rate; the 'prediction' variants scale the
    yaw, add sideways motion and change the overall translation scale."""
    rng = np.random.default_rng(seed)
    yaw = 0.03 * np.sin(np.linspace(0, 3, n - 1)) + 0.002 * rng.standard_normal(n - 1)
    poses = [np.eye(4)]
    for i in range(n - 1):
        rel = np.eye(4)
        rel[:3, :3] = Rotation.from_rotvec([0.0, yaw_gain * yaw[i], 0.0]).as_matrix()
        rel[:3, 3] = [lateral * yaw[i] * 30, 0.0, 1.0]
        rel[:3, 3] *= scale
        poses.append(poses[-1] @ rel)
    return np.stack(poses), yaw


def test_per_frame_motion_recovers_the_relative_motion():
    poses, yaw = _drive()
    m = per_frame_motion(poses)
    assert m.shape == (len(poses) - 1, 6)
    np.testing.assert_allclose(m[:, 3], yaw, atol=1e-12)  # yaw about the camera's y
    np.testing.assert_allclose(m[:, 2], 1.0, atol=1e-12)
    np.testing.assert_allclose(m[:, [0, 1, 4, 5]], 0.0, atol=1e-12)


def test_a_known_yaw_gain_comes_out_at_any_translation_scale():
    gt, yaw = _drive()
    pred, _ = _drive(yaw_gain=0.2, scale=0.13)
    d = motion_diagnostics(pred, gt)
    assert d["axes"]["yaw"]["gain"] == pytest.approx(0.2, rel=1e-9)
    assert d["axes"]["yaw"]["correlation"] == pytest.approx(1.0, abs=1e-9)
    assert d["translation_scale"] == pytest.approx(1 / 0.13, rel=1e-9)
    assert d["axes"]["tz"]["gain"] == pytest.approx(1.0, rel=1e-9)
    h = d["heading_deg"]
    assert h["true"] == pytest.approx(np.degrees(yaw.sum()), rel=1e-9)
    assert h["ratio"] == pytest.approx(0.2, rel=1e-9)


def test_a_yaw_offset_and_noise_come_apart():
    """pred yaw = true + offset + zero-mean noise: the heading error is offset x frames."""
    gt, yaw = _drive()
    rng = np.random.default_rng(1)
    noise = rng.standard_normal(len(yaw))
    noise = 0.003 * (noise - noise.mean()) / noise.std()
    pred = [np.eye(4)]
    for i, g in enumerate(np.linalg.inv(gt[:-1]) @ gt[1:]):
        rel = g.copy()
        rel[:3, :3] = Rotation.from_rotvec([0.0, yaw[i] + 0.004 + noise[i], 0.0]).as_matrix()
        pred.append(pred[-1] @ rel)
    h = motion_diagnostics(np.stack(pred), gt)["heading_deg"]
    assert h["offset_per_frame"] == pytest.approx(np.degrees(0.004), rel=1e-9)
    assert h["noise_per_frame"] == pytest.approx(np.degrees(0.003), rel=1e-9)
    assert h["predicted"] - h["true"] == pytest.approx(
        h["offset_per_frame"] * len(yaw), rel=1e-9)
    assert h["true_spread_per_frame"] == pytest.approx(np.degrees(yaw.std()), rel=1e-9)
    table = diagnostics_table({"03": motion_diagnostics(np.stack(pred), gt)})
    assert f"+0.229 ± 0.172 | {np.degrees(yaw.std()):.3f} |" in table


def _with_yaw(gt, rates):
    """gt's per-frame motion with its yaw replaced by `rates`, chained."""
    pred = [np.eye(4)]
    for r, g in zip(rates, np.linalg.inv(gt[:-1]) @ gt[1:], strict=True):
        rel = g.copy()
        rel[:3, :3] = Rotation.from_rotvec([0.0, r, 0.0]).as_matrix()
        pred.append(pred[-1] @ rel)
    return np.stack(pred)


def test_a_bias_is_told_from_a_gain_and_the_heading_error_splits_into_them():
    """pred yaw = 0.9 true - 0.003: the through-origin gain mixes the two on a drive that
    turns one way; the fit with an intercept recovers both, and its two parts of the heading
    error add up to the whole error exactly, with noise too."""
    gt, yaw = _drive()
    assert yaw.sum() > 0  # turns one way on the whole
    d = motion_diagnostics(_with_yaw(gt, 0.9 * yaw - 0.003), gt)
    h = d["heading_deg"]
    assert d["axes"]["yaw"]["gain"] < 0.9 - 0.05  # the bias reads as a lower gain
    assert h["fit_slope"] == pytest.approx(0.9, rel=1e-9)
    assert h["fit_bias_per_frame"] == pytest.approx(np.degrees(-0.003), rel=1e-9)
    assert h["error_from_slope"] == pytest.approx(-0.1 * np.degrees(yaw.sum()), rel=1e-9)
    assert h["error_from_bias"] == pytest.approx(np.degrees(-0.003) * len(yaw), rel=1e-9)
    # the slope alone is noise about the mean error, and no residual about the fit
    assert h["noise_per_frame"] == pytest.approx(0.1 * h["true_spread_per_frame"], rel=1e-6)
    assert h["fit_residual_per_frame"] == pytest.approx(0.0, abs=1e-9)
    noisy = 0.9 * yaw - 0.003 + 0.004 * np.random.default_rng(3).standard_normal(len(yaw))
    h = motion_diagnostics(_with_yaw(gt, noisy), gt)["heading_deg"]
    assert h["error_from_slope"] + h["error_from_bias"] == pytest.approx(
        h["predicted"] - h["true"], rel=1e-9)
    assert h["fit_bias_per_frame"] == pytest.approx(np.degrees(-0.003), abs=0.1)
    assert h["fit_residual_per_frame"] == pytest.approx(np.degrees(0.004), rel=0.1)
    table = diagnostics_table({"03": motion_diagnostics(_with_yaw(gt, 0.9 * yaw - 0.003), gt)})
    assert f"| 0.90, {np.degrees(-0.003):+.3f} ± 0.000 | " in table


def test_noise_against_the_true_spread_sets_the_yaw_correlation():
    """With noise independent of the truth, correlation = spread / hypot(spread, noise): the
    same noise that leaves a turning drive at 0.99 leaves a nearly straight one near 0.5."""
    rng = np.random.default_rng(2)
    for turn, expected in ((0.03, 0.99), (0.002, 0.5)):
        yaw = turn * np.sin(np.linspace(0, 6, 2000))
        noisy = yaw + 0.0025 * rng.standard_normal(len(yaw))
        poses = {}
        for name, rates in (("gt", yaw), ("pred", noisy)):
            chain = [np.eye(4)]
            for r in rates:
                rel = np.eye(4)
                rel[:3, :3] = Rotation.from_rotvec([0.0, r, 0.0]).as_matrix()
                rel[2, 3] = 1.0
                chain.append(chain[-1] @ rel)
            poses[name] = np.stack(chain)
        d = motion_diagnostics(poses["pred"], poses["gt"])
        h = d["heading_deg"]
        ceiling = h["true_spread_per_frame"] / np.hypot(h["true_spread_per_frame"],
                                                        h["noise_per_frame"])
        assert d["axes"]["yaw"]["correlation"] == pytest.approx(ceiling, abs=0.02)
        assert ceiling == pytest.approx(expected, abs=0.05)


def test_faked_turning_shows_as_sideways_gain():
    gt, _ = _drive(lateral=0.0)
    gt_side, _ = _drive(lateral=1.0)
    pred, _ = _drive(yaw_gain=0.0, lateral=1.0)
    d = motion_diagnostics(pred, gt_side)
    assert d["axes"]["tx"]["gain"] == pytest.approx(1.0, rel=1e-6)
    assert d["axes"]["yaw"]["gain"] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="pred_poses"):
        motion_diagnostics(pred[:-1], gt)


def test_cap_fraction_counts_disparities_within_one_percent_of_the_cap():
    disp = np.array([10.01, 9.92, 9.90, 5.0, 0.5])
    assert cap_fraction(disp, 10.01) == pytest.approx(2 / 5)
    assert cap_fraction(np.full((4, 4), 10.01), 10.01) == 1.0


def test_floor_fraction_counts_disparities_within_one_percent_of_the_sigmoid_above_the_floor():
    from egodepth.models import DispNet

    net = DispNet(width=0.25)
    level = net.floor_level()
    # DispNet's own activation at sigmoid 0.01 and a hair either side of it
    s = torch.tensor([0.0, 0.005, 0.0099, 0.0101, 0.5, 1.0])
    disp = net._disparity(s).numpy()
    assert level == pytest.approx(float(net._disparity(torch.tensor(0.01))))
    assert floor_fraction(disp, level) == pytest.approx(3 / 6)
    assert floor_fraction(np.full((4, 4), net.beta), level) == 1.0
    assert np.isnan(floor_fraction(np.zeros(0), level))
    assert level == pytest.approx(0.11)  # SfMLearner's 10 sigmoid + 0.01: the floor's 1 %
