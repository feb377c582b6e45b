import csv
import json

import numpy as np
import pytest

from egodepth.cli import main


def test_eval_depth_cli_perfect_predictions(kitti_raw, tmp_path):
    root, files, depths = kitti_raw
    # perfect proj-z predictions, filled in where the scan has no point
    pred = np.where(depths > 0, depths, 10.0).astype(np.float32)
    np.save(tmp_path / "pred.npy", pred)
    out = tmp_path / "out"
    rc = main(["eval-depth", "--predictions", str(tmp_path / "pred.npy"), "--kitti-raw",
               str(root), "--files", str(files), "--gt-depth", "proj-z", "--out", str(out)])
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["mean"]["abs_rel"] < 1e-6 and m["mean"]["a1"] == 1.0
    assert m["protocol"]["gt_depth"] == "proj-z"
    rows = list(csv.DictReader(open(out / "per_frame.csv")))
    assert len(rows) == 3 and float(rows[0]["ratio"]) == pytest.approx(1.0)
    assert list((out / "gt_cache").glob("*.npz"))
    # velo-x GT is 0.27 m farther: median scaling absorbs most of it, not all
    rc = main(["eval-depth", "--predictions", str(tmp_path / "pred.npy"), "--kitti-raw",
               str(root), "--files", str(files), "--out", str(out), "--scaling", "none"])
    m = json.loads((out / "metrics.json").read_text())
    gt = depths[depths > 0]
    assert m["mean"]["rmse"] == pytest.approx(0.27, abs=1e-3) and gt.min() > 4


def test_eval_depth_cli_missing_file_names_it(kitti_raw, tmp_path, capsys):
    root, files, depths = kitti_raw
    np.save(tmp_path / "pred.npy", np.ones((3, 10, 10), np.float32))
    (root / "2011_09_26/2011_09_26_drive_0001_sync/velodyne_points/data/0000000001.bin").unlink()
    rc = main(["eval-depth", "--predictions", str(tmp_path / "pred.npy"), "--kitti-raw",
               str(root), "--files", str(files), "--out", str(tmp_path / "o")])
    assert rc == 2 and "0000000001.bin" in capsys.readouterr().err
    np.save(tmp_path / "bad.npy", np.ones((2, 10, 10), np.float32))
    rc = main(["eval-depth", "--predictions", str(tmp_path / "bad.npy"), "--kitti-raw",
               str(root), "--files", str(files), "--out", str(tmp_path / "o")])
    assert rc == 2 and "bad.npy" in capsys.readouterr().err
