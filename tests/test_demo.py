import json

import pytest

from egodepth.demo import DemoSettings, run_demo


def test_demo_chain_end_to_end_at_a_tiny_size(tmp_path, one_thread):
    s = DemoSettings(
        out=tmp_path / "demo", minutes=1.0, drives=2, frames=12, render_size=(104, 32),
        velo_azimuth_step=1.0,
        overrides=["data.height=32", "data.width=104", "model.width=0.25", "train.max_steps=3",
                   "data.num_workers=0", "train.val_every=0", "train.image_every=0"],
        pose_passes=2,
    )
    result = run_demo(s, progress=False)
    md = result.report_md.read_text()
    for expected in ("## Depth", "## Pose", "constant depth", "zero motion",
                     "constant velocity", "Abs Rel", "Seq. 01", "Attention vs moving",
                     "heading change", "from the bias", "collapse detector",
                     "rotations refined at test time", "50 Adam steps",
                     "pose_refined/figures/01_trajectory.png", "read 2 times",
                     "pose_passes/figures/01_trajectory.png"):
        assert expected in md
    # sizes WIDTHxHEIGHT, as on the command line; the held-out drive by both names, once
    assert "input 104x32" in md and "rendered at 104x32" in md
    assert md.count("sequence 01 (drive 2011_09_26_drive_0002_sync)") == 1
    assert "<table>" in result.report_html.read_text()
    # the numbers in the report are the eval commands' own metrics.json
    depth = json.loads((s.out / "eval" / "model" / "depth" / "metrics.json").read_text())
    assert f"{depth['mean']['abs_rel']:.3f}" in md
    assert (s.out / "run" / "last.pt").is_file()
    # every output names the file it scored: the run's last.pt
    assert "Scored checkpoint: run/last.pt, step 3" in md
    pose = json.loads((s.out / "eval" / "model" / "pose" / "metrics.json").read_text())
    for metrics in (depth, pose):
        assert metrics["checkpoint"] == {"file": str(s.out / "run" / "last.pt"), "step": 3,
                                         "saved_as": "last"}
    assert isinstance(result.beats_baselines, bool) and result.verdict.startswith("depth:")
    refined = json.loads((s.out / "eval" / "model" / "pose_refined" / "metrics.json").read_text())
    assert f"{refined['sequences']['01']['snippet']['ate_mean']:.4f}" in result.verdict
    passes = json.loads((s.out / "eval" / "model" / "pose_passes" / "metrics.json").read_text())
    assert f"{passes['sequences']['01']['snippet']['ate_mean']:.4f}" in result.verdict

    # a rerun reuses every stage (nothing is rendered, trained or scored again)
    stamp = (s.out / "run" / "last.pt").stat().st_mtime_ns
    run_demo(s, progress=False)
    assert (s.out / "run" / "last.pt").stat().st_mtime_ns == stamp


def test_demo_budget_is_steps_and_the_same_seed_gives_the_same_numbers(tmp_path, one_thread):
    def demo(out):
        s = DemoSettings(
            out=out, steps=4, drives=2, frames=12, render_size=(104, 32),
            velo_azimuth_step=1.0,
            overrides=["data.height=32", "data.width=104", "model.width=0.25",
                       "data.num_workers=0", "train.val_every=0", "train.image_every=0"],
        )
        run_demo(s, progress=False)
        done = json.loads((out / "run" / "done.json").read_text())
        depth = json.loads((out / "eval" / "model" / "depth" / "metrics.json").read_text())
        pose = json.loads((out / "eval" / "model" / "pose" / "metrics.json").read_text())
        refined = json.loads((out / "eval" / "model" / "pose_refined" / "metrics.json")
                             .read_text())
        return done, depth["mean"], pose["sequences"], refined["sequences"]

    a, b = demo(tmp_path / "a"), demo(tmp_path / "b")
    assert a[0] == {"steps": 4, "stopped_by": "steps"}
    assert a[0] == b[0]
    for k, v in a[1].items():
        assert b[1][k] == pytest.approx(v, rel=1e-6, abs=1e-9), k
    for part in (2, 3):  # PoseNet's output, and refined
        for seq, r in a[part].items():
            assert b[part][seq]["snippet"]["ate_mean"] == pytest.approx(
                r["snippet"]["ate_mean"], rel=1e-6)


def test_an_interrupted_demo_resumes_instead_of_scoring_the_cut_short_run(
        tmp_path, monkeypatch, one_thread):
    from egodepth.training import trainer

    def interrupted(cfg, out_dir, **kw):
        return trainer.TrainResult(steps=2, best_checkpoint=None, last_checkpoint=None,
                                   stopped_by="interrupt")

    monkeypatch.setattr(trainer, "train", interrupted)
    s = DemoSettings(out=tmp_path / "demo", steps=4, drives=2, frames=12,
                     render_size=(104, 32), velo_azimuth_step=1.0,
                     overrides=["data.height=32", "data.width=104", "model.width=0.25",
                                "data.num_workers=0"])
    with pytest.raises(KeyboardInterrupt):
        run_demo(s, progress=False)
    assert not (s.out / "run" / "done.json").exists()
    assert not (s.out / "eval" / "model").exists()


def test_the_demo_holds_out_drive_3_or_the_last_of_a_smaller_world(tmp_path):
    from egodepth.demo import held_out

    assert held_out(DemoSettings(out=tmp_path).drives) == [3]  # 8 drives: 7 to train on
    assert held_out(4) == [3]
    assert held_out(2) == [1]
    assert held_out(8, [5, 6]) == [5, 6]
