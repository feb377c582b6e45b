"""`egodepth demo`: the whole chain on a small synthetic world, on a CPU (about 21 min on 2
cores, AMD EPYC, measured: the README's run).

Renders a world in both KITTI layouts, prepares its training drives, trains the `cpu_small`
preset (the attention variant) for a step budget, evaluates depth (Eigen protocol) and pose
(snippet ATE) on the held-out drive, and writes report.md / report.html beside two trivial
baselines, so a reader sees whether anything was learned.
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from egodepth import pipeline

DEFAULT_STEPS = 2500
# The held-out drive by default: drive 3, the last of a 4-drive world. A drive renders the
# same in any world of its seed, so the demo's figures stay comparable with every 4-drive
# run of docs/learning.md.
DEFAULT_TEST_DRIVE = 3


@dataclass
class DemoSettings:
    out: Path
    # Training budget in optimizer steps, so that the schedule is the same on any machine
    # (the numbers too on the same CPU type and thread count; elsewhere rounding makes it
    # another run, within the seed spread); the default is 8-15 minutes of training on a
    # 2-core CPU (0.18-0.37 s a step on the machines measured; docs/learning.md s. 31, 48).
    steps: int = DEFAULT_STEPS
    minutes: float = 0.0  # optional wall-time cap on training (0 = none; machine-dependent)
    # Rendered drives: 7 to train on and drive 3 held out. Against 4 drives and 1500 steps
    # (attention, 3 worlds x 3 seeds): mean AbsRel 0.238 -> 0.223 (demo world), 0.176 ->
    # 0.156, 0.207 -> 0.190; yaw correlation as good or better on all nine runs; the demo
    # world and world 2 then meet every learning target on every seed
    # (docs/learning.md section 31).
    drives: int = 8
    # held-out drives; None: DEFAULT_TEST_DRIVE, or the last drive of a smaller world
    test_drives: list[int] | None = None
    frames: int = 100  # frames per drive (10 Hz)
    render_size: tuple[int, int] = (416, 128)  # (W, H) of the rendered world
    velo_azimuth_step: float = 0.16  # degrees; KITTI's 0.08 doubles the render time
    seed: int = 0
    config: str = "cpu_small"  # preset (or YAML path) to train with
    overrides: list[str] = field(default_factory=list)  # key=value on top of the preset
    refine_steps: int = pipeline.REFINE_STEPS  # pose also with refined rotations (0 = not)
    # pose also read this many times on turned-back sources (eval-pose --pose-passes); None:
    # pipeline.POSE_PASSES for a mirrored PoseNet, which it helps, else 1 (no such rows)
    pose_passes: int | None = None
    fresh: bool = False  # delete a previous demo under `out` first (clean) instead of resuming


@dataclass
class DemoResult:
    report_md: Path
    report_html: Path
    beats_baselines: bool
    verdict: str


def held_out(drives: int, test_drives: list[int] | None = None) -> list[int]:
    """The held-out drive indices of a demo-style world: test_drives if given, else
    DEFAULT_TEST_DRIVE, or the last drive of a smaller world."""
    if test_drives is not None:
        return list(test_drives)
    return [min(DEFAULT_TEST_DRIVE, drives - 1)]


def _relpath(path: Path, start: Path) -> str:
    return os.path.relpath(path, start)


def run_demo(s: DemoSettings, *, progress: bool = True) -> DemoResult:
    from egodepth.config import load_config, preset_path
    from egodepth.paths import output_dir

    # The config first: a bad override or --config costs no rendering and deletes nothing.
    cfg = load_config(preset_path(s.config), [f"train.max_steps={s.steps}", *s.overrides,
                                              f"train.minutes={s.minutes}",
                                              f"train.seed={s.seed}"])
    if s.fresh:
        clean(s.out)
    out = output_dir(s.out)
    timings = {}

    t0 = time.perf_counter()
    world = pipeline.make_world(out / "world", drives=s.drives, frames=s.frames,
                                size=s.render_size, seed=s.seed,
                                velo_azimuth_step=s.velo_azimuth_step,
                                progress=progress, test_drives=held_out(s.drives, s.test_drives))
    timings["render"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    prepared = pipeline.prepare_world(world, out / "prepared", height=cfg.data.height,
                                      width=cfg.data.width)
    cfg.data.root = str(prepared)
    timings["prepare"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    run_dir = out / "run"
    if not (run_dir / "done.json").is_file():
        result = pipeline.train_run(cfg, run_dir, progress=progress)
        (run_dir / "done.json").write_text(
            f'{{"steps": {result.steps}, "stopped_by": "{result.stopped_by}"}}\n'
        )
    timings["train"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    checkpoint = run_dir / "last.pt"
    model = pipeline.evaluate_checkpoint(checkpoint, world, out / "eval" / "model",
                                         name=cfg.variant, refine_steps=s.refine_steps,
                                         pose_passes=pipeline.pose_passes(s.pose_passes, cfg),
                                         reading=cfg.model.pose_passes)
    baselines = pipeline.evaluate_trivial_baselines(world, out / "eval")
    timings["evaluate"] = time.perf_counter() - t0

    verdict, ok = _verdict(model, baselines)
    doc = _report(out, cfg, world, model, baselines, verdict, timings, run_dir)
    md, html = doc.write(out)
    return DemoResult(md, html, ok, verdict)


def _verdict(model: dict, baselines: dict) -> tuple[str, bool]:
    """Clearly better = at least 10 % lower AbsRel and 10 % lower mean snippet ATE, the ATE
    of PoseNet's output as the model reads it (model.pose_passes; one reading is the paper's
    protocol); the refined one is said beside it."""
    abs_rel = model["depth"]["mean"]["abs_rel"]
    abs_rel_const = baselines["constant depth"]["depth"]["mean"]["abs_rel"]
    ate = pipeline.mean_ate(model)
    ate_base = min(pipeline.mean_ate(baselines[n]) for n in ("zero motion", "constant velocity"))
    depth_ok, pose_ok = abs_rel < 0.9 * abs_rel_const, ate < 0.9 * ate_base
    text = (
        f"depth: AbsRel {abs_rel:.3f} vs {abs_rel_const:.3f} for a constant depth "
        f"({'better' if depth_ok else 'NOT clearly better'}); "
        f"pose: snippet ATE {ate:.4f} vs {ate_base:.4f} for the better trivial motion "
        f"({'better' if pose_ok else 'NOT clearly better'})"
    )
    for part, name in _readouts(model)[1:]:
        text += (f"; {name}: snippet ATE {pipeline.mean_ate(model, part):.4f} "
                 f"({_heading(model[part])})")
    return text, depth_ok and pose_ok


def _readouts(model: dict) -> list[tuple[str, str]]:
    """(metrics part, name) of every pose read-out the model was scored with, PoseNet's own
    (the paper's protocol) first."""
    out = [("pose", "PoseNet's output")]
    if "pose_passes" in model:
        n = model["pose_passes"]["protocol"]["pose_passes"]
        out.append(("pose_passes", f"PoseNet read {n} times on turned-back sources"))
    if "pose_refined" in model:
        out.append(("pose_refined", "rotations refined at test time"))
    return out


def _heading(pose_metrics: dict) -> str:
    """'heading 54.0° of 51.4°' for the first sequence, from eval-pose's motion diagnostics."""
    m = pipeline.first_motion(pose_metrics)
    if not m:
        return "no ground-truth motion"
    h = m["heading_deg"]
    return f"heading {h['predicted']:.1f}° of {h['true']:.1f}°"


def _report(out, cfg, world, model, baselines, verdict, timings, run_dir):
    from egodepth.evaluation.report import Document, depth_table, pose_table

    doc = Document("egodepth demo report")
    doc.text(
        f"Variant {cfg.variant}, width {cfg.model.width}, input {cfg.data.width}x"
        f"{cfg.data.height}, trained for {_steps(run_dir)} steps ({timings['train'] / 60:.1f} min) "
        f"on a synthetic world "
        f"rendered at {world.size[0]}x{world.size[1]} (sizes WIDTHxHEIGHT); evaluated on the "
        f"held-out {pipeline.held_out_names(world)} by the paper's protocols. Timings: "
        + ", ".join(f"{k} {v:.0f} s" for k, v in timings.items()) + "."
    )
    doc.text(_scored_sentence(out, cfg, model, run_dir))
    doc.heading("Verdict")
    doc.text(verdict)

    doc.heading("Depth (Table 1 layout; Eigen protocol: velodyne GT, Garg crop, median scaling)")
    rows = {cfg.variant: model["depth"]["mean"],
            "constant depth": baselines["constant depth"]["depth"]["mean"]}
    for part, m in model["depth"].get("dense", {}).items():
        rows[f"{cfg.variant}, dense GT, {part} pixels"] = m
    doc.table(depth_table(rows))
    att = model["depth"].get("attention_motion")
    if att:
        doc.text(
            f"Attention vs moving objects: ROC AUC of 1 - alpha as a moving-pixel score "
            f"{att['auc']:.3f}; mean alpha on moving pixels {att['mean_alpha_moving']:.3f}, "
            f"on static pixels {att['mean_alpha_static']:.3f}."
        )

    doc.heading("Pose (Table 2 layout; snippet ATE, SfMLearner protocol, metres)")
    readouts = _readouts(model)
    rows = {cfg.variant if part == "pose" else f"{cfg.variant}, {name}":
            pipeline.snippet_ate(model, part) for part, name in readouts}
    rows.update({name: pipeline.snippet_ate(baselines[name])
                 for name in ("zero motion", "constant velocity")})
    doc.table(pose_table(rows))
    for part, name in readouts:
        for seq, r in model[part]["sequences"].items():
            m = r.get("motion")
            if m:
                yaw, h = m["axes"]["yaw"], m["heading_deg"]
                doc.text(f"Sequence {seq}, {name}: yaw gain {yaw['gain']:.2f} (correlation "
                         f"{yaw['correlation']:.2f}) of predicted on true per-frame yaw; "
                         f"heading change {h['predicted']:.1f}° predicted, {h['true']:.1f}° "
                         "true." + _heading_split_sentence(h))
    for part, name in readouts[1:]:
        doc.text(f"{name[0].upper()}{name[1:]}: {model[part]['protocol']['refinement']}; the "
                 f"first row is {model['pose']['protocol']['refinement']}.")
    cap = model["depth"].get("disparity_at_cap")
    floor = model["depth"].get("disparity_at_floor")
    if cap is not None and floor is not None:
        doc.text(f"Disparities at DispNet's cap / floor (collapse detectors): {100 * cap:.1f} "
                 f"/ {100 * floor:.1f} % of pixels.")

    ev = out / "eval" / "model"
    figures = [
        *[(f, "") for f in sorted((ev / "depth" / "figures").glob("disp_*.png"))[:2]],
        (ev / "depth" / "figures" / "attention.png", ""),
        *[(f, "") for f in sorted((ev / "pose" / "figures").glob("*.png"))],
    ]
    for part, name in readouts[1:]:
        figures += [(f, f", {name}") for f in sorted((ev / part / "figures").glob("*.png"))]
    doc.heading("Figures")
    for f, suffix in figures:
        if f.is_file():
            doc.image(_relpath(f, out), f.stem.replace("_", " ") + suffix)
    doc.text(f"TensorBoard: tensorboard --logdir {_relpath(run_dir, Path.cwd())}")
    return doc


def _scored_sentence(out: Path, cfg, model: dict, run_dir: Path) -> str:
    """Which checkpoint file every number below scores, as eval-depth's metrics.json
    records it."""
    ck = model["depth"].get("checkpoint") or {"file": str(run_dir / "last.pt"), "step": None}
    step = f", step {ck['step']}" if ck.get("step") is not None else ""
    return (f"Scored checkpoint: {_relpath(Path(ck['file']), out)}{step}, the state training "
            "ended with (a run folder given to eval-depth, eval-pose, infer or export means its "
            f"last.pt; best.pt, chosen on train.select_on={cfg.train.select_on}, only when named).")


def _heading_split_sentence(h: dict) -> str:
    """The heading error's parts under the fit predicted = slope x true + bias (per-frame
    yaw), for evaluations that have it."""
    if "fit_bias_per_frame" not in h:
        return ""
    return (f" Fitted per frame, predicted = {h['fit_slope']:.2f} x true "
            f"{h['fit_bias_per_frame']:+.3f}°: of the {h['predicted'] - h['true']:+.1f}° "
            f"heading error, {h['error_from_slope']:+.1f}° from the slope and "
            f"{h['error_from_bias']:+.1f}° from the bias.")


def _steps(run_dir: Path) -> str:
    import json

    done = run_dir / "done.json"
    return str(json.loads(done.read_text())["steps"]) if done.is_file() else "?"


# What run_demo writes under --out: --fresh deletes a folder that holds nothing else.
DEMO_ENTRIES = frozenset({"world", "prepared", "run", "eval", "report.md", "report.html"})


def clean(out: Path) -> None:
    """Remove a previous demo folder (for --fresh). A folder holding anything the demo does
    not write is refused (InputError) and left as it is: --out may be mistyped."""
    from egodepth.errors import InputError

    out = Path(out)
    if not out.exists():
        return
    if not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    foreign = sorted(p.name for p in out.iterdir() if p.name not in DEMO_ENTRIES)
    if foreign:
        raise InputError(f"--out {out}: not a demo folder (it holds {foreign[0]!r}); --fresh "
                         "deletes only a folder the demo wrote")
    shutil.rmtree(out)
