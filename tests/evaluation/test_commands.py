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


def test_eval_pose_cli_gt_predictions_score_zero(kitti_odometry, tmp_path):
    from egodepth.evaluation import pose as P

    root, G = kitti_odometry
    pdir = tmp_path / "pred" / "09"
    P.write_snippets(pdir, {s: P.gt_snippet(G, s) for s in P.snippet_starts(len(G))},
                     np.arange(len(G)) * 0.1)
    out = tmp_path / "out"
    rc = main(["eval-pose", "--predictions", str(tmp_path / "pred"), "--kitti-odometry",
               str(root), "--sequences", "09", "--out", str(out)])
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())["sequences"]["09"]
    assert m["snippet"]["n_snippets"] == 26 and m["snippet"]["ate_mean"] < 1e-5
    assert m["trajectory"]["ate_rmse"] < 1e-4 and m["trajectory"]["t_err"] is None  # < 100 m
    # perfect predictions: every axis with motion has gain 1, the heading change is the truth's
    assert m["motion"]["axes"]["tz"]["gain"] == pytest.approx(1.0, abs=1e-4)
    assert m["motion"]["heading_deg"]["predicted"] == pytest.approx(
        m["motion"]["heading_deg"]["true"], abs=1e-3)
    assert "yaw gain" in (out / "table.md").read_text()
    assert (out / "snippets" / "09" / "000025.txt").is_file()
    assert (out / "figures" / "09_six_dof.png").is_file()
    from evo.tools import file_interface

    t = file_interface.read_kitti_poses_file(str(out / "trajectories" / "09_pred.kitti.txt"))
    assert t.num_poses == len(G)


@pytest.mark.parametrize("snippet_length", [3, 5])
def test_eval_pose_and_depth_cli_from_checkpoint(kitti_odometry, kitti_raw, tmp_path,
                                                 snippet_length, make_checkpoint):
    ckpt = make_checkpoint(tmp_path / "m.pt", snippet_length)
    root, G = kitti_odometry
    rc = main(["eval-pose", "--checkpoint", str(ckpt), "--kitti-odometry", str(root),
               "--sequences", "9", "--out", str(tmp_path / "p"), "--device", "cpu"])
    assert rc == 0
    m = json.loads((tmp_path / "p" / "metrics.json").read_text())["sequences"]["09"]
    assert m["snippet"]["n_snippets"] == 26 and np.isfinite(m["snippet"]["ate_mean"])
    if snippet_length == 3:
        raw, files, _ = kitti_raw
        rc = main(["eval-depth", "--checkpoint", str(ckpt), "--kitti-raw", str(raw),
                   "--files", str(files), "--out", str(tmp_path / "d"), "--device", "cpu"])
        assert rc == 0
        m = json.loads((tmp_path / "d" / "metrics.json").read_text())
        assert 0 < m["mean"]["abs_rel"] and m["protocol"]["n_frames"] == 3
        assert 0.0 <= m["disparity_at_cap"] <= 1.0 and 0.0 <= m["disparity_at_floor"] <= 1.0
        assert (tmp_path / "d" / "figures" / "attention.png").is_file()


def test_eval_commands_score_a_run_folders_last_pt_and_name_it(kitti_odometry, kitti_raw,
                                                                tmp_path, make_checkpoint):
    """#50: a run folder means last.pt for every command (never best.pt unless named), and
    metrics.json names the file scored, its step and how a best.pt was chosen."""
    from egodepth.checkpoint import load_checkpoint, save_checkpoint

    run = tmp_path / "run"
    payload = load_checkpoint(make_checkpoint(tmp_path / "m.pt"))
    save_checkpoint(run / "best.pt", {**payload, "step": 2, "saved_as": "best",
                                      "best_metric_name": "val/photometric", "best_metric": 0.1})
    save_checkpoint(run / "last.pt", {**payload, "step": 5, "saved_as": "last"})
    odom, _ = kitti_odometry
    raw, files, _ = kitti_raw
    pose = ["eval-pose", "--kitti-odometry", str(odom), "--sequences", "09", "--device", "cpu"]
    depth = ["eval-depth", "--kitti-raw", str(raw), "--files", str(files), "--device", "cpu"]
    for argv, name in ((pose, "p"), (depth, "d")):
        assert main([*argv, "--checkpoint", str(run), "--out", str(tmp_path / name)]) == 0
        m = json.loads((tmp_path / name / "metrics.json").read_text())
        assert m["checkpoint"] == {"file": str(run / "last.pt"), "step": 5, "saved_as": "last"}
        assert m["source"] == str(run / "last.pt")
    assert main([*pose, "--checkpoint", str(run / "best.pt"), "--out", str(tmp_path / "b")]) == 0
    m = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert m["checkpoint"] == {"file": str(run / "best.pt"), "step": 2, "saved_as": "best",
                               "selected_on": "val/photometric", "selected_value": 0.1}


@pytest.mark.parametrize("snippet_length", [3, 5])
def test_rescoring_written_snippets_gives_the_same_trajectory(kitti_odometry, tmp_path,
                                                              snippet_length, make_checkpoint):
    """Issue #12: --predictions on eval-pose's own snippet files changed the full-trajectory
    ATE (the two modes chained differently; the files kept 6 decimals)."""
    ckpt = make_checkpoint(tmp_path / "m.pt", snippet_length)
    root, _ = kitti_odometry
    common = ["--kitti-odometry", str(root), "--sequences", "09"]
    assert main(["eval-pose", "--checkpoint", str(ckpt), *common, "--out",
                 str(tmp_path / "a"), "--device", "cpu"]) == 0
    assert main(["eval-pose", "--predictions", str(tmp_path / "a" / "snippets"), *common,
                 "--out", str(tmp_path / "b")]) == 0
    a, b = (json.loads((tmp_path / x / "metrics.json").read_text()) for x in "ab")
    ta, tb = a["sequences"]["09"]["trajectory"], b["sequences"]["09"]["trajectory"]
    assert ta["ate_rmse"] > 0
    for key in ("ate_rmse", "sim3_scale", "rpe_trans_rmse", "rpe_rot_rmse"):
        assert tb[key] == pytest.approx(ta[key], rel=1e-6), key
    assert a["sequences"]["09"]["snippet"] == pytest.approx(b["sequences"]["09"]["snippet"])
    assert a["protocol"]["chaining"] == b["protocol"]["chaining"]
    assert "centred" in a["protocol"]["chaining"]
    assert "Trajectory chaining:" in (tmp_path / "a" / "table.md").read_text()


def test_eval_pose_owns_its_outputs_in_a_reused_out(kitti_odometry, tmp_path):
    """A reused --out: the previous run's snippets, trajectories and figures go (they were
    another source's), a user's own file stays, and a refused run changes nothing."""
    from egodepth.evaluation import pose as P
    from egodepth.paths import OUTPUTS_RECORD

    root, G = kitti_odometry
    starts = P.snippet_starts(len(G))
    pdir = tmp_path / "pred" / "09"
    P.write_snippets(pdir, {s: P.gt_snippet(G, s) for s in starts}, np.arange(len(G)) * 0.1)
    out = tmp_path / "out"
    argv = ["eval-pose", "--kitti-odometry", str(root), "--sequences", "09", "--out", str(out)]
    assert main([*argv, "--predictions", str(tmp_path / "pred")]) == 0
    (out / "snippets" / "09" / "000099.txt").write_text("left by an older tool\n")  # not ours
    (out / "notes.txt").write_text("mine\n")
    ours = json.loads((out / OUTPUTS_RECORD).read_text())
    assert ours["command"] == "eval-pose" and "snippets/09/000000.txt" in ours["files"]
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}

    # a refused run (a snippet past the sequence's end) changes nothing
    bad = tmp_path / "bad" / "09"
    P.write_snippets(bad, {s: P.gt_snippet(G, s) for s in starts}, np.arange(len(G)) * 0.1)
    (bad / "000099.txt").write_text((bad / "000000.txt").read_text())
    assert main([*argv, "--predictions", str(tmp_path / "bad")]) == 2
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before

    # another source: only its own files remain, besides what it never wrote
    other = tmp_path / "other" / "09"
    P.write_snippets(other, {s: P.gt_snippet(G, s) for s in starts[:-1]} |
                     {starts[-1]: P.gt_snippet(G, starts[-2])}, np.arange(len(G)) * 0.1)
    assert main([*argv, "--predictions", str(tmp_path / "other")]) == 0
    assert (out / "notes.txt").read_text() == "mine\n"
    assert (out / "snippets" / "09" / "000099.txt").exists()  # never ours: kept
    record = json.loads((out / OUTPUTS_RECORD).read_text())
    assert record["source"] == str(tmp_path / "other")
    assert sorted(record["files"]) == sorted(ours["files"])  # the same names, rewritten


def test_eval_depth_finds_a_synthetic_worlds_own_test_list(tmp_path, capsys):
    """Without --files, a world's drives are not the shipped list's real KITTI drives."""
    from egodepth.synth import synthesize

    root = tmp_path / "world"
    synthesize(root, layout="raw", drives=2, frames=10, size=(64, 32), seed=0, stereo=False,
               velo_azimuth_step=2.0, progress=False)
    n = len((root / "test_files_eigen.txt").read_text().split())
    pred = np.full((n, 32, 64), 10.0, dtype=np.float32)
    np.save(tmp_path / "pred.npy", pred)
    out = tmp_path / "out"
    assert main(["eval-depth", "--predictions", str(tmp_path / "pred.npy"), "--kitti-raw",
                 str(root), "--out", str(out)]) == 0
    assert f"test files from {root / 'test_files_eigen.txt'}" in capsys.readouterr().out
    assert json.loads((out / "metrics.json").read_text())["files"] == str(
        root / "test_files_eigen.txt")
