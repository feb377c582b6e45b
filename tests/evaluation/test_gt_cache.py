"""The eval-depth GT cache: reused only for the same inputs, recomputed when damaged (#12)."""

import json

import numpy as np
import pytest

from egodepth.cli import main
from egodepth.evaluation import depth as D


def _eval(root, files, pred, out, cache=None):
    argv = ["eval-depth", "--predictions", str(pred), "--kitti-raw", str(root), "--files",
            str(files), "--out", str(out), "--figures", "0"]
    assert main(argv + (["--cache", str(cache)] if cache else [])) == 0
    return json.loads((out / "metrics.json").read_text())["mean"]


@pytest.fixture
def perfect(kitti_raw, tmp_path):
    """(root, file list, predictions.npy): depths equal to the scan's velodyne x."""
    root, files, depths = kitti_raw
    pred = tmp_path / "pred.npy"
    np.save(pred, np.where(depths > 0, depths + 0.27, 10.0).astype(np.float32))
    return root, files, pred


def test_changed_calibration_recomputes_the_gt(perfect, tmp_path):
    root, files, pred = perfect
    out = tmp_path / "out"
    before = _eval(root, files, pred, out)
    assert before["abs_rel"] < 1e-6
    calib = root / "2011_09_26" / "calib_velo_to_cam.txt"
    # 0.3 m down in the camera: every point lands on other rows, so a per-row depth no
    # longer matches the prediction
    text = calib.read_text()
    calib.write_text(text.replace("T: 0.0 0.0 -0.27", "T: 0.0 0.3 -0.27"))
    assert calib.read_text() != text
    after = _eval(root, files, pred, out)
    fresh = _eval(root, files, pred, tmp_path / "fresh")
    assert after == fresh
    assert after["abs_rel"] > 0.01


@pytest.mark.parametrize("damage", ["truncate", "garbage", "tamper", "foreign"])
def test_damaged_cache_entry_is_recomputed(perfect, tmp_path, damage):
    root, files, pred = perfect
    out = tmp_path / "out"
    reference = _eval(root, files, pred, out)
    entries = sorted((out / "gt_cache").glob("*.npz"))
    assert len(entries) == 3
    entry = entries[0]
    if damage == "truncate":
        entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])
    elif damage == "garbage":
        entry.write_bytes(b"\0" * 100)
    elif damage == "tamper":  # a valid archive, same key, values changed
        with np.load(entry) as z:
            fields = dict(z)
        fields["value"] = fields["value"] * 2
        np.savez(entry, **fields)
    else:  # indices past the image, e.g. an entry written for another image size
        with np.load(entry) as z:
            fields = dict(z)
        fields["index"] = fields["index"] + 10**9
        np.savez(entry, **fields)
    assert _eval(root, files, pred, out) == reference
    # and the entry was rewritten with the right map, so the next run can use it
    fresh = D.gt_depth_for_frame(root, D.load_file_list(files)[0], "velo-x")
    with np.load(entry) as z:
        np.testing.assert_array_equal(z["value"], fresh[fresh > 0])


def test_cache_hit_returns_the_computed_map(kitti_raw, tmp_path):
    root, files, _ = kitti_raw
    frame = D.load_file_list(files)[0]
    computed = D.gt_depth_for_frame(root, frame, "velo-x", tmp_path / "c")
    entry = next((tmp_path / "c").glob("*.npz"))
    stamp = entry.stat().st_mtime_ns
    cached = D.gt_depth_for_frame(root, frame, "velo-x", tmp_path / "c")
    assert entry.stat().st_mtime_ns == stamp  # read, not rewritten
    np.testing.assert_array_equal(cached, computed)
    assert cached.dtype == np.float32 and (cached > 0).sum() > 100
    # the other GT mode is a separate entry
    proj = D.gt_depth_for_frame(root, frame, "proj-z", tmp_path / "c")
    assert len(list((tmp_path / "c").glob("*.npz"))) == 2
    np.testing.assert_allclose(proj[proj > 0] + 0.27, computed[computed > 0], atol=1e-5)
