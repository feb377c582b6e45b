import json
from pathlib import Path

import pytest

from egodepth.pipeline import World
from egodepth.reproduce import VariantRun, report

WORLD = World(root=Path("w"), raw_root=Path("w/raw"), odometry_root=Path("w/odometry"),
              test_files=Path("t"), test_scenes=Path("s"), test_sequences=["05"],
              size=(416, 128), test_drives=["2011_09_26_drive_0006_sync"])


def run(variant, seed, abs_rel, ate, params, train_s, steps, auc=None):
    depth = {k: abs_rel for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")}
    attention = (
        {"auc": auc, "mean_alpha_moving": 0.4, "mean_alpha_static": 0.8} if auc else None
    )
    return VariantRun(variant, seed, depth, {"05": ate}, params, train_s, steps, attention)


def test_tables_from_fixed_numbers():
    runs = [
        run("baseline", 0, 0.30, 0.020, 1000, 100.0, 100),
        run("baseline", 1, 0.20, 0.010, 1000, 100.0, 100),
        run("attention", 0, 0.10, 0.008, 950, 120.0, 100, auc=0.7),
        run("attention", 1, 0.10, 0.006, 950, 120.0, 100, auc=0.9),
    ]
    md = report(runs, WORLD).markdown()
    # mean ± population std over the two seeds
    assert "| baseline | 0.250 ± 0.050 |" in md
    assert "| attention | 0.0070 ± 0.0010 |" in md
    assert "| baseline | 1,000 | 1.000x | 100 ± 0 | 1.000 | 1.000x |" in md
    assert "| attention | 950 | 0.950x | 100 ± 0 | 1.200 | 1.200x |" in md
    assert "| attention | 0.800 ± 0.100 | 0.400 ± 0.000 | 0.800 ± 0.000 |" in md
    assert "Seq. 05" in md
    # both names of the held-out drive, once; sizes WIDTHxHEIGHT
    assert md.count("sequence 05 (drive 2011_09_26_drive_0006_sync)") == 1
    assert "rendered at 416x128 (WIDTHxHEIGHT)" in md


def test_single_seed_has_no_std_and_html_has_the_tables():
    doc = report([run("bf", 0, 0.123, 0.0042, 10, 5.0, 10)], WORLD)
    assert "| bf | 0.123 | 0.123 |" in doc.markdown()
    assert "| bf | 0.0042 |" in doc.markdown()
    html = doc.html()
    assert "<td>bf</td><td>0.123</td>" in html and "<th>Variant</th>" in html
    assert "as each model reads it" not in doc.markdown()  # one reading: the paper's


def test_a_model_that_reads_in_passes_says_so_under_table_2():
    two = run("attention", 0, 0.2, 0.02, 10, 5.0, 10)
    two.reading = 2
    md = report([two], WORLD).markdown()
    assert "as each model reads it: 2 passes (model.pose_passes)" in md


def test_trivial_baselines_and_collapse_and_turning_rows():
    def motion(yaw_gain, heading):
        axes = {a: {"gain": 1.0, "correlation": 1.0} for a in ("tx", "ty", "tz", "pitch", "roll")}
        axes["yaw"] = {"gain": yaw_gain, "correlation": 0.9}
        return {"axes": axes, "heading_deg": {"predicted": heading, "true": 50.0}}

    runs = [run("baseline", s, 0.3, 0.02, 10, 5.0, 10) for s in (0, 1)]
    for r, cap, yaw, head in zip(runs, (0.01, 0.03), (0.4, 0.6), (20.0, 30.0), strict=True):
        r.disparity_at_cap, r.motion = cap, motion(yaw, head)
    # a run scored before the floor detector existed has no floor figure
    assert "| baseline | 2.0 ± 1.0 / n/a % |" in report(runs, WORLD).markdown()
    for r, floor in zip(runs, (0.5, 0.7), strict=True):
        r.disparity_at_floor = floor
    depth = {k: 0.45 for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")}
    pose = {"pose": {"sequences": {"05": {"snippet": {"ate_mean": 0.04, "ate_std": 0.01}}}}}
    baselines = {"constant depth": {"depth": {"mean": depth}}, "zero motion": pose,
                 "constant velocity": pose}
    md = report(runs, WORLD, baselines).markdown()
    assert "| constant depth (median-scaled) | 0.450 |" in md
    assert "| constant velocity | 0.0400 |" in md
    row = ("| baseline | 2.0 ± 1.0 / 60.0 ± 10.0 % | 0.50 ± 0.10 | 0.90 ± 0.00 | 1.00 ± 0.00 "
           "| 25.0 ± 5.0° |")
    assert row + " - |" in md  # evaluations from before the yaw fit have no bias
    assert "true 50.0°" in md
    for r, bias in zip(runs, (-0.1, -0.3), strict=True):
        r.motion["heading_deg"]["fit_bias_per_frame"] = bias
    assert row + " -0.200 ± 0.100° |" in report(runs, WORLD, baselines).markdown()
    assert "refined" not in md  # no refined rows unless every seed has them

    for r, yaw, head in zip(runs, (0.9, 1.1), (45.0, 55.0), strict=True):
        r.ate_refined, r.motion_refined = {"05": r.ate["05"] / 2}, motion(yaw, head)
    md = report(runs, WORLD, baselines).markdown()
    assert "| baseline, refined | 0.0100 ± 0.0000 |" in md
    assert "| baseline, refined | 2.0 ± 1.0 / 60.0 ± 10.0 % | 1.00 ± 0.10 | 0.90 ± 0.00 | " \
        "1.00 ± 0.00 | 50.0 ± 5.0° |" in md
    assert "not the paper's protocol" in md
    assert "motion-prior" not in md
    for r in runs:
        r.motion_prior = "circular"
    assert "--motion-prior circular" in report(runs, WORLD, baselines).markdown()
    assert "read 5 times" not in md  # no rows of PoseNet read again unless asked

    for r, yaw, head in zip(runs, (0.95, 1.05), (48.0, 52.0), strict=True):
        r.ate_passes, r.motion_passes = {"05": r.ate["05"] * 0.75}, motion(yaw, head)
        r.pose_passes = 5
    md = report(runs, WORLD, baselines).markdown()
    assert "| baseline, read 5 times | 0.0150 ± 0.0000 |" in md
    assert "| baseline, read 5 times | 2.0 ± 1.0 / 60.0 ± 10.0 % | 1.00 ± 0.05 | 0.90 ± 0.00 " \
        "| 1.00 ± 0.00 | 50.0 ± 2.0° |" in md
    assert "--pose-passes" in md


def test_an_interrupted_run_is_neither_scored_nor_marked_done(tmp_path, monkeypatch):
    from egodepth import pipeline, reproduce
    from egodepth.config import Config
    from egodepth.training import trainer

    def interrupted(cfg, out_dir, **kw):
        return trainer.TrainResult(steps=7, best_checkpoint=None, last_checkpoint=None,
                                   stopped_by="interrupt")

    scored = []
    monkeypatch.setattr(trainer, "train", interrupted)
    monkeypatch.setattr(pipeline, "evaluate_checkpoint", lambda *a, **k: scored.append(a))
    with pytest.raises(KeyboardInterrupt):
        reproduce._train_and_score(Config(), None, tmp_path / "attention_seed0", False)
    assert not (tmp_path / "attention_seed0" / "train.json").exists()  # a rerun resumes
    assert scored == []


def test_refined_results_are_reused_only_for_the_same_steps_and_prior(tmp_path):
    from egodepth.pipeline import _refined_with

    f = tmp_path / "metrics.json"
    assert not _refined_with(tmp_path, 50, "none")
    f.write_text(json.dumps({"protocol": {"refine_steps": 50}}))  # written before the prior
    assert _refined_with(tmp_path, 50, "none")
    assert not _refined_with(tmp_path, 50, "circular") and not _refined_with(tmp_path, 25, "none")
    f.write_text(json.dumps({"protocol": {"refine_steps": 50, "motion_prior": "circular"}}))
    assert _refined_with(tmp_path, 50, "circular") and not _refined_with(tmp_path, 50, "none")


def test_pose_passes_are_scored_once_and_only_when_asked(tmp_path, monkeypatch):
    from egodepth import pipeline

    calls = []

    def fake_cli(*argv):
        calls.append(argv)
        out = Path(argv[argv.index("--out") + 1])
        out.mkdir(parents=True, exist_ok=True)
        passes = int(argv[argv.index("--pose-passes") + 1]) if "--pose-passes" in argv else 1
        (out / "metrics.json").write_text(json.dumps({"protocol": {"pose_passes": passes}}))

    monkeypatch.setattr(pipeline, "_cli", fake_cli)
    metrics = pipeline.evaluate_checkpoint(Path("m.pt"), WORLD, tmp_path, name="a")
    assert "pose_passes" not in metrics and len(calls) == 2  # eval-depth, eval-pose
    metrics = pipeline.evaluate_checkpoint(Path("m.pt"), WORLD, tmp_path, name="a",
                                           pose_passes=5)
    assert metrics["pose_passes"]["protocol"]["pose_passes"] == 5
    assert calls[-1][-2:] == ("--pose-passes", "5") and len(calls) == 3
    pipeline.evaluate_checkpoint(Path("m.pt"), WORLD, tmp_path, name="a", pose_passes=5)
    assert len(calls) == 3  # reused
    pipeline.evaluate_checkpoint(Path("m.pt"), WORLD, tmp_path, name="a", pose_passes=3)
    assert calls[-1][-2:] == ("--pose-passes", "3") and len(calls) == 4
    # the model's own reading (model.pose_passes) is the pose row, scored again when it changes
    metrics = pipeline.evaluate_checkpoint(Path("m.pt"), WORLD, tmp_path, name="a", reading=2)
    assert calls[-1][-3:] == (tmp_path / "pose", "--pose-passes", "2") and len(calls) == 5
    assert metrics["pose"]["protocol"]["pose_passes"] == 2
    pipeline.evaluate_checkpoint(Path("m.pt"), WORLD, tmp_path, name="a", reading=2)
    assert len(calls) == 5


def test_passes_are_scored_by_default_for_a_mirrored_posenet_only():
    from egodepth import pipeline
    from egodepth.config import Config

    cfg = Config()
    assert pipeline.pose_passes(None, cfg) == 1 and pipeline.pose_passes(3, cfg) == 3
    cfg.model.pose_mirrored = True
    assert pipeline.pose_passes(None, cfg) == pipeline.POSE_PASSES
    assert pipeline.pose_passes(1, cfg) == 1


def test_reproduce_renders_the_demos_world_by_default(tmp_path):
    from egodepth.demo import DemoSettings, held_out
    from egodepth.reproduce import ReproduceSettings

    r, d = ReproduceSettings(out=tmp_path), DemoSettings(out=tmp_path)
    assert (r.drives, r.frames, r.render_size, r.velo_azimuth_step, r.world_seed, r.steps) == \
        (d.drives, d.frames, d.render_size, d.velo_azimuth_step, d.seed, d.steps)
    assert held_out(r.drives, r.test_drives) == held_out(d.drives, d.test_drives) == [3]


def test_reproduce_end_to_end_at_a_tiny_size_and_a_rerun_reuses_the_runs(tmp_path, one_thread):
    from egodepth.reproduce import ReproduceSettings, run_reproduce

    s = ReproduceSettings(
        out=tmp_path / "r", steps=3, seeds=[0], variants=["attention"], drives=2, frames=12,
        render_size=(104, 32), refine_steps=0, pose_passes=1,
        overrides=["data.height=32", "data.width=104", "model.width=0.25",
                   "data.num_workers=0", "train.val_every=0", "train.image_every=0"])
    md, _ = run_reproduce(s, progress=False)
    text = md.read_text()
    assert "| Seq. 01 |" in text  # 2 drives: the last one is held out
    assert "held-out sequence 01 (drive 2011_09_26_drive_0002_sync)" in text
    assert "| attention | 0." in text and "| constant velocity |" in text
    runs = json.loads((s.out / "runs.json").read_text())
    assert [(r["variant"], r["seed"], r["steps"]) for r in runs] == [("attention", 0, 3)]
    last = s.out / "attention_seed0" / "run" / "last.pt"
    stamp = last.stat().st_mtime_ns
    run_reproduce(s, progress=False)
    assert last.stat().st_mtime_ns == stamp  # trained once; the rerun only reports
