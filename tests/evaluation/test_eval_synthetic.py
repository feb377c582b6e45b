"""Against a rendered synthetic world (egodepth.synth), where dense GT is exact."""

import json

import numpy as np
import pytest

synth = pytest.importorskip("egodepth.synth")
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not hasattr(synth, "synthesize"), reason="egodepth.synth.synthesize"),
]


def test_velodyne_gt_matches_dense_depth_and_cli_dense_metrics(tmp_path):
    from egodepth.cli import main
    from egodepth.evaluation import depth as D

    root = tmp_path / "world"
    synth.synthesize(root, layout="raw", drives=1, frames=3, size=(256, 80), seed=0)
    images = sorted(root.glob("*/*_sync/image_02/data/*.png"))
    assert images
    lines = ["/".join(p.relative_to(root).parts) for p in images]
    frames = D.parse_file_list(lines)
    dense, moving = D.read_dense_gt(root, frames[0])
    gt = D.gt_depth_for_frame(root, frames[0], "proj-z")
    # The protocol stores a point projecting to (u, v) at (round(u) - 1, round(v) - 1): the
    # MATLAB devkit's 1-based index, kept by monodepth2's generate_depth_map and by us. The
    # renderer's pixel centres are 0-based, so GT pixel (r, c) sees dense pixel (r+1, c+1).
    g, d = gt[:-1, :-1], dense[1:, 1:]
    hit = (g > 0) & (d > 0)
    assert hit.sum() > 50
    rel = np.abs(g[hit] - d[hit]) / d[hit]
    assert np.median(rel) < 0.01
    same = (gt > 0) & (dense > 0)
    unshifted = np.abs(gt[same] - dense[same]) / dense[same]
    assert np.median(unshifted) > 2 * np.median(rel)  # the one-pixel shift is real
    pred = np.stack([D.read_dense_gt(root, f)[0] for f in frames])
    pred = np.where(pred > 0, pred, 1.0).astype(np.float32)
    np.save(tmp_path / "pred.npy", pred)
    (tmp_path / "files.txt").write_text("\n".join(lines) + "\n")
    assert main(["eval-depth", "--predictions", str(tmp_path / "pred.npy"), "--kitti-raw",
                 str(root), "--files", str(tmp_path / "files.txt"), "--gt-depth", "proj-z",
                 "--out", str(tmp_path / "out")]) == 0
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["dense"]["all"]["abs_rel"] < 1e-6 and m["mean"]["a1"] > 0.95
