"""eval-depth's pace split (vehicles moving with the camera) and its hole detector."""

import json

import numpy as np
import pytest
from eval_trees import DATE, DRIVE
from PIL import Image

from egodepth.evaluation import depth as D

H, W = 64, 128


def _scene():
    """Dense depth [H,W], moving and pace masks: a road, a car moving with the camera and a
    car passing by, both inside the Garg crop."""
    rows = np.arange(H)[:, None].repeat(W, 1).astype(np.float64)
    depth = 4.0 + 0.5 * rows + np.arange(W)[None] * 0.05
    moving = np.zeros((H, W), bool)
    pace = np.zeros((H, W), bool)
    pace[34:44, 50:70] = True
    depth[pace] = 12.0
    moving |= pace
    moving[40:50, 90:100] = True
    depth[40:50, 90:100] = 9.0
    return depth, moving, pace


def _scaled_abs_rel(depth, pred):
    """AbsRel of pace pixels predicted 5x too far, after the image's median scaling."""
    m = D.eval_mask(depth)
    ratio = np.median(depth[m]) / np.median(pred[m])
    return abs(5.0 * ratio - 1.0)


def test_a_hole_on_the_pace_car_is_found_and_static_metrics_stay():
    depth, moving, pace = _scene()
    pred = depth.copy()
    pred[pace] *= 5.0  # DispNet paints the car that keeps pace as far away
    without = D.evaluate_dense(depth, moving, pred, 80.0, "none")
    got = D.evaluate_dense(depth, moving, pred, 80.0, "none", pace)
    assert "pace" not in without and set(got) == {"all", "static", "moving", "pace"}
    assert got["pace"]["beyond_2x"] == 1.0
    assert got["pace"]["abs_rel"] == pytest.approx(4.0)
    m = D.eval_mask(depth)
    share = (pace & m).sum() / (moving & m).sum()
    assert got["moving"]["beyond_2x"] == pytest.approx(share)
    assert got["moving"]["abs_rel"] == pytest.approx(4.0 * share)
    assert got["static"] == without["static"] and got["static"]["abs_rel"] == 0.0
    assert "beyond_2x" not in got["static"] and "beyond_2x" not in got["all"]
    # median scaling: the ratio comes from all pixels, as without the split
    med = D.evaluate_dense(depth, moving, pred, 80.0, "median", pace)
    assert med["static"] == D.evaluate_dense(depth, moving, pred, 80.0, "median")["static"]
    assert med["pace"]["beyond_2x"] == 1.0
    assert med["pace"]["abs_rel"] == pytest.approx(_scaled_abs_rel(depth, pred))
    # a right prediction has no holes
    exact = D.evaluate_dense(depth, moving, depth, 80.0, "median", pace)
    assert exact["pace"]["beyond_2x"] == 0.0 and exact["pace"]["abs_rel"] < 1e-12


def test_eval_depth_reports_the_pace_split_only_where_masks_exist(kitti_raw, tmp_path):
    from egodepth.cli import main

    root, files, _ = kitti_raw
    depth, moving, pace = _scene()
    gt = root / DATE / DRIVE / "egodepth_gt"
    for sub in ("depth_02", "motion_02", "pace_02"):
        (gt / sub).mkdir(parents=True)
    for i in range(3):
        np.save(gt / "depth_02" / f"{i:010d}.npy", depth.astype(np.float32))
        Image.fromarray(np.where(moving, 255, 0).astype(np.uint8)).save(
            gt / "motion_02" / f"{i:010d}.png")
    pred = np.repeat(depth[None], 3, 0)
    pred[:, pace] *= 5.0
    np.save(tmp_path / "pred.npy", pred.astype(np.float32))
    args = ["eval-depth", "--predictions", str(tmp_path / "pred.npy"), "--kitti-raw",
            str(root), "--files", str(files), "--figures", "0"]
    # no pace masks: the splits of before, and beyond_2x on the moving pixels
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert set(a["dense"]) == {"all", "static", "moving"}
    assert a["dense"]["moving"]["beyond_2x"] > 0
    for i in range(3):
        Image.fromarray(np.where(pace, 255, 0).astype(np.uint8)).save(
            gt / "pace_02" / f"{i:010d}.png")
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert b["dense"]["pace"]["beyond_2x"] == 1.0
    assert b["dense"]["pace"]["abs_rel"] == pytest.approx(_scaled_abs_rel(depth, pred[0]),
                                                          rel=1e-5)
    assert b["dense"]["static"] == a["dense"]["static"]
    assert b["mean"] == a["mean"]  # the velodyne protocol is untouched
    table = (tmp_path / "b" / "table.md").read_text()
    assert "pace pixels" in table and "pace 100.0 %" in table
    header = (tmp_path / "b" / "per_frame.csv").read_text().splitlines()[0]
    assert "dense_pace_beyond_2x" in header
