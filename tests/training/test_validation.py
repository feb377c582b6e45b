"""Validation's depth metrics are eval-depth's: the same number for the same frames."""

import math

import numpy as np
import pytest
import torch
from eval_trees import build_kitti_raw

from egodepth.evaluation import depth as D
from egodepth.training.validation import _median_scaled_depth_metrics

pytestmark = pytest.mark.usefixtures("one_thread")


def test_validation_depth_metrics_equal_evaluate_eigens_on_the_same_prediction(tmp_path):
    root, files, _ = build_kitti_raw(tmp_path)
    frames = D.load_file_list(files)
    gt = np.stack([D.gt_depth_for_frame(root, f, "proj-z") for f in frames])  # [3,H,W]
    H, W = gt.shape[1:]
    # a prediction at half the size (validation and eval-depth both resize it to the GT's)
    # that is wrong by more than a scale, so every metric is far from perfect
    rng = np.random.default_rng(4)
    disp = torch.from_numpy(rng.uniform(0.02, 0.5, (3, 1, H // 2, W // 2))).float()
    val = D.mean_metrics(_median_scaled_depth_metrics(torch.from_numpy(gt)[:, None], disp))
    ref = D.evaluate_eigen(root, frames, 1.0 / disp[:, 0].double().numpy(), gt_mode="proj-z",
                           progress=False).mean
    assert set(val) == set(D.METRIC_NAMES) and val["abs_rel"] > 0.1
    for k in D.METRIC_NAMES:
        assert math.isclose(val[k], ref[k], rel_tol=1e-12), k


def test_validation_applies_the_cap_the_crop_and_the_clip():
    H, W = 40, 120
    gt = np.full((H, W), 10.0)
    r0, r1, c0, c1 = D.garg_crop(H, W)
    gt[:r0] = 500.0  # outside the crop: not scored
    gt[r0:r1, c0:c0 + 10] = 90.0  # beyond 80 m: not scored
    disp = torch.full((1, 1, H, W), 0.1)
    disp[..., r0:r1, c0 + 10:c0 + 20] = 1e-4  # 10000 (scaled) -> clipped to 80 m
    (got,) = _median_scaled_depth_metrics(torch.from_numpy(gt)[None, None].float(), disp)
    m = D.eval_mask(gt)
    n_far = 10 * (r1 - r0)
    assert m.sum() == (r1 - r0) * (c1 - c0) - n_far
    # median scaling makes 10 -> 10 m; the far column is clipped to 80 m
    frac = n_far / m.sum()
    assert math.isclose(got["abs_rel"], frac * 70 / 10, rel_tol=1e-6)
    assert math.isclose(got["rmse"], math.sqrt(frac * 70**2), rel_tol=1e-6)
    assert math.isclose(got["a1"], 1 - frac, rel_tol=1e-9)
    # sky everywhere (no depth inside the range): the image is left out
    assert _median_scaled_depth_metrics(torch.full((1, 1, H, W), 200.0), disp) == []
