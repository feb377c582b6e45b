"""`egodepth reproduce`: the paper's four-variant ablation on a synthetic benchmark.

All four variants (baseline, bf, attention, bf_attention) train with the same seed, data
and step budget on one rendered world; each is scored by eval-depth (Table 1 layout)
and eval-pose (Table 2 layout) on the held-out drives, with model size and training time
per variant (the paper's Section IV-C claims) and the attention-vs-motion numbers. With
several seeds every number is reported as mean ± std over seeds. Pose is scored as
PoseNet's output as the model reads it (model.pose_passes; a single reading is the paper's
protocol) and, unless refine_steps is 0, with its rotations
refined at test time (`evaluation.refine`), each in rows of its own; with pose_passes > 1 also
PoseNet read that many times on turned-back sources (`evaluation.derotate`).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egodepth import pipeline
from egodepth.config import VARIANTS
from egodepth.demo import DEFAULT_STEPS, DemoSettings, held_out

DEPTH_KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")


@dataclass
class ReproduceSettings:
    out: Path
    steps: int = DEFAULT_STEPS  # optimizer steps per variant and seed (the demo's budget)
    minutes: float = 0.0  # optional wall-time cap per run (0 = none; machine-dependent)
    seeds: list[int] = field(default_factory=lambda: [0])
    variants: list[str] = field(default_factory=lambda: list(VARIANTS))
    # The demo's world by default (8 drives of 100 frames, drive 3 held out), so that
    # `egodepth reproduce --seeds 0 1 2` is the README's ablation on `make demo`'s world.
    drives: int = DemoSettings.drives
    test_drives: list[int] | None = None  # held-out drives; None: demo.held_out's choice
    frames: int = DemoSettings.frames
    render_size: tuple[int, int] = DemoSettings.render_size
    velo_azimuth_step: float = DemoSettings.velo_azimuth_step  # degrees
    world_seed: int = 0  # one world for every variant and training seed
    config: str = "cpu_small"
    overrides: list[str] = field(default_factory=list)
    refine_steps: int = pipeline.REFINE_STEPS  # test-time rotation refinement (0 = raw output only)
    motion_prior: str = "none"  # circular: the refined rows also get eval-pose --motion-prior
    # > 1: rows of PoseNet read that many times (eval-pose --pose-passes); None:
    # pipeline.POSE_PASSES for a mirrored PoseNet (model.pose_mirrored), which it helps, else 1
    pose_passes: int | None = None


@dataclass
class VariantRun:
    """What one (variant, seed) training left, as reproduce's tables need it."""

    variant: str
    seed: int
    depth: dict[str, float]
    ate: dict[str, float]  # sequence -> snippet ATE mean
    parameters: int
    train_s: float
    steps: int
    attention: dict | None = None
    disparity_at_cap: float | None = None  # collapse detectors (eval-depth)
    disparity_at_floor: float | None = None
    motion: dict | None = None  # first test sequence's eval-pose motion diagnostics
    ate_refined: dict[str, float] | None = None  # the same with refined rotations
    motion_refined: dict | None = None
    motion_prior: str = "none"  # of the refined rows (eval-pose --motion-prior)
    ate_passes: dict[str, float] | None = None  # PoseNet read pose_passes times
    motion_passes: dict | None = None
    pose_passes: int = 1
    reading: int = 1  # the passes of the main rows: the model's own (model.pose_passes)


def run_reproduce(s: ReproduceSettings, *, progress: bool = True):
    from egodepth.config import load_config, preset_path
    from egodepth.paths import output_dir

    # Every run's config first: a bad override or --config is refused before any rendering.
    configs = [load_config(preset_path(s.config), [f"train.max_steps={s.steps}", *s.overrides,
                                                   f"variant={variant}",
                                                   f"train.minutes={s.minutes}",
                                                   f"train.seed={seed}"])
               for seed in s.seeds for variant in s.variants]
    out = output_dir(s.out)
    world = pipeline.make_world(out / "world", drives=s.drives, frames=s.frames,
                                size=s.render_size, seed=s.world_seed,
                                velo_azimuth_step=s.velo_azimuth_step,
                                progress=progress,
                                test_drives=held_out(s.drives, s.test_drives))
    runs = []
    for cfg in configs:
        prepared = pipeline.prepare_world(world, out / "prepared", height=cfg.data.height,
                                          width=cfg.data.width)
        cfg.data.root = str(prepared)
        runs.append(_train_and_score(cfg, world, out / f"{cfg.variant}_seed{cfg.train.seed}",
                                     progress, s.refine_steps, s.motion_prior,
                                     pipeline.pose_passes(s.pose_passes, cfg)))
    (out / "runs.json").write_text(json.dumps([r.__dict__ for r in runs], indent=2) + "\n")
    baselines = pipeline.evaluate_trivial_baselines(world, out / "baselines")
    doc = report(runs, world, baselines)
    return doc.write(out)


def _train_and_score(cfg, world, folder: Path, progress: bool, refine_steps: int = 0,
                     motion_prior: str = "none", pose_passes: int = 1) -> VariantRun:
    from egodepth.models import build_disp_net, build_pose_net

    done = folder / "train.json"
    if not done.is_file():
        t0 = time.perf_counter()
        result = pipeline.train_run(cfg, folder / "run", progress=progress)
        done.write_text(json.dumps({"steps": result.steps,
                                    "train_s": time.perf_counter() - t0}) + "\n")
    info = json.loads(done.read_text())
    metrics = pipeline.evaluate_checkpoint(folder / "run" / "last.pt", world, folder / "eval",
                                           name=cfg.variant, refine_steps=refine_steps,
                                           motion_prior=motion_prior, pose_passes=pose_passes,
                                           reading=cfg.model.pose_passes)
    nets = (build_disp_net(cfg), build_pose_net(cfg))
    refined, passes = metrics.get("pose_refined"), metrics.get("pose_passes")
    params = sum(p.numel() for m in nets for p in m.parameters())
    return VariantRun(
        variant=cfg.variant, seed=cfg.train.seed, depth=metrics["depth"]["mean"],
        ate=_ate_means(metrics, "pose"),
        parameters=params, train_s=info["train_s"], steps=info["steps"],
        attention=metrics["depth"].get("attention_motion"),
        disparity_at_cap=metrics["depth"].get("disparity_at_cap"),
        disparity_at_floor=metrics["depth"].get("disparity_at_floor"),
        motion=pipeline.first_motion(metrics["pose"]),
        ate_refined=refined and _ate_means(metrics, "pose_refined"),
        motion_refined=refined and pipeline.first_motion(refined),
        motion_prior=refined["protocol"].get("motion_prior", "none") if refined else "none",
        ate_passes=passes and _ate_means(metrics, "pose_passes"),
        motion_passes=passes and pipeline.first_motion(passes),
        pose_passes=passes["protocol"]["pose_passes"] if passes else 1,
        reading=metrics["pose"]["protocol"].get("pose_passes", 1),
    )


def _ate_means(metrics: dict, part: str) -> dict[str, float]:
    """sequence -> mean snippet ATE of read_metrics's part."""
    return {seq: mean for seq, (mean, _) in pipeline.snippet_ate(metrics, part).items()}


REFINED = "refined"


def _readouts(runs: list[VariantRun]) -> list[tuple[str, str, str]]:
    """(row label, ATE field, motion field) of the read-outs beside PoseNet's single one."""
    out = [(REFINED, "ate_refined", "motion_refined")]
    passes = {r.pose_passes for r in runs if r.ate_passes}
    if len(passes) == 1:
        out.append((f"read {passes.pop()} times", "ate_passes", "motion_passes"))
    return out


def _turning_cells(motions: list[dict], cell) -> str:
    """yaw gain | yaw correlation | tx gain | heading | yaw bias | of eval-pose motion
    diagnostics (the bias "-" for evaluations written before eval-pose fitted it)."""
    ax, heading = [m["axes"] for m in motions], [m["heading_deg"] for m in motions]
    bias = [h.get("fit_bias_per_frame") for h in heading]
    return (f"{cell([a['yaw']['gain'] for a in ax], '{:.2f}')} | "
            f"{cell([a['yaw']['correlation'] for a in ax], '{:.2f}')} | "
            f"{cell([a['tx']['gain'] for a in ax], '{:.2f}')} | "
            f"{cell([h['predicted'] for h in heading], '{:.1f}')}° | "
            + (f"{cell(bias, '{:.3f}')}° |" if None not in bias else "- |"))


def _true_heading(runs: list[VariantRun]) -> float:
    return next((r.motion["heading_deg"]["true"] for r in runs if r.motion), float("nan"))


def _mean_std(values: list[float]) -> tuple[float, float]:
    return float(np.mean(values)), float(np.std(values))


def report(runs: list[VariantRun], world, baselines: dict | None = None):
    """Table 1 and Table 2 layouts (mean ± std over seeds) beside the trivial baselines,
    collapse and turning diagnostics, size/time, attention numbers."""
    from egodepth.evaluation.report import DEPTH_COLUMNS, Document

    variants = list(dict.fromkeys(r.variant for r in runs))
    seeds = sorted({r.seed for r in runs})
    by = {v: [r for r in runs if r.variant == v] for v in variants}

    def cell(values, fmt="{:.3f}"):
        m, sd = _mean_std(values)
        return fmt.format(m) + (f" ± {fmt.format(sd)}" if len(values) > 1 else "")

    doc = Document("egodepth reproduce: the four-variant ablation on a synthetic benchmark")
    doc.text(f"{len(seeds)} seed(s) {seeds}; held-out {pipeline.held_out_names(world)}; "
             f"world rendered at {world.size[0]}x{world.size[1]} (WIDTHxHEIGHT). Every cell: "
             "mean ± std over seeds.")

    doc.heading("Table 1 layout: depth, Eigen protocol (velodyne GT, median scaling)")
    lines = ["| Variant | " + " | ".join(t for _, t in DEPTH_COLUMNS) + " |",
             "|---|" + "---|" * len(DEPTH_COLUMNS)]
    for v in variants:
        lines.append(f"| {v} | " + " | ".join(cell([r.depth[k] for r in by[v]])
                                              for k in DEPTH_KEYS) + " |")
    if baselines:
        m = baselines["constant depth"]["depth"]["mean"]
        lines.append("| constant depth (median-scaled) | "
                     + " | ".join(f"{m[k]:.3f}" for k in DEPTH_KEYS) + " |")
    doc.table("\n".join(lines))

    doc.heading("Table 2 layout: snippet ATE (SfMLearner protocol), metres")
    seqs = world.test_sequences
    lines = ["| Variant | " + " | ".join(f"Seq. {q}" for q in seqs) + " |",
             "|---|" + "---|" * len(seqs)]
    for v in variants:
        lines.append(f"| {v} | " + " | ".join(cell([r.ate[q] for r in by[v]], "{:.4f}")
                                              for q in seqs) + " |")
        for label, ate, _ in _readouts(by[v]):
            other = [getattr(r, ate) for r in by[v] if getattr(r, ate)]
            if len(other) == len(by[v]):
                lines.append(f"| {v}, {label} | " + " | ".join(
                    cell([a[q] for a in other], "{:.4f}") for q in seqs) + " |")
    for name in ("zero motion", "constant velocity") if baselines else ():
        ate = pipeline.snippet_ate(baselines[name])
        lines.append(f"| {name} | " + " | ".join(f"{ate[q][0]:.4f}" for q in seqs) + " |")
    doc.table("\n".join(lines))
    readings = sorted({r.reading for r in runs})
    if readings != [1]:
        doc.text("The variants' rows are PoseNet's output as each model reads it: "
                 f"{' / '.join(map(str, readings))} passes (model.pose_passes), each after the "
                 "first on the sources turned back by the rotation read so far, translations "
                 "from the first; the paper's protocol reads once (eval-pose --pose-passes 1).")

    doc.heading("Collapse and turning (eval-depth / eval-pose diagnostics)")
    lines = ["| Variant | disparities at the cap / floor | yaw gain | yaw correlation | tx gain | "
             f"heading, predicted (true {_true_heading(runs):.1f}°) | yaw bias a frame |",
             "|---|" + "---|" * 6]
    for v in variants:
        rs = [r for r in by[v] if r.motion and r.disparity_at_cap is not None]
        if not rs:
            continue
        floors = [r.disparity_at_floor for r in rs]
        floor = "n/a" if None in floors else cell([100 * f for f in floors], "{:.1f}")
        cap = f"{cell([100 * r.disparity_at_cap for r in rs], '{:.1f}')} / {floor} %"
        lines.append(f"| {v} | {cap} | " + _turning_cells([r.motion for r in rs], cell))
        for label, _, motion in _readouts(rs):
            if all(getattr(r, motion) for r in rs):
                lines.append(f"| {v}, {label} | {cap} | "
                             + _turning_cells([getattr(r, motion) for r in rs], cell))
    doc.table("\n".join(lines))
    doc.text("Yaw bias: the intercept of the fit predicted = slope x true + bias of the "
             "per-frame yaw; the heading error is (slope - 1) x the true heading + bias x "
             "frames, so a bias of -0.2° a frame over 100 frames misses 20° (eval-pose's "
             "table.md has both parts).")
    if any(r.ate_refined for r in runs):
        doc.text(f"Rows \"{REFINED}\": PoseNet's rotations refined at test time on each "
                 "snippet's photometric loss with the checkpoint's depth, translations "
                 "PoseNet's (eval-pose --refine-steps; not the paper's protocol, which scores "
                 "PoseNet's output as in the rows above them)."
                 + (" Their sideways steps follow from their turns, tx = tz tan(yaw/2), as for "
                    "a camera moving along its heading on an arc (eval-pose --motion-prior "
                    "circular)." if any(r.motion_prior == "circular" for r in runs) else ""))
    passes = [label for label, *_ in _readouts(runs)[1:]]
    if passes:
        doc.text(f"Rows \"{passes[0]}\": PoseNet read again on its sources turned back by the "
                 "rotation read so far, translations from the first reading (eval-pose "
                 "--pose-passes; not the paper's protocol).")

    doc.heading("Model size and training speed (paper Section IV-C)")
    base = by.get("baseline")
    lines = ["| Variant | parameters | vs baseline | steps in budget | s/step | vs baseline |",
             "|---|---|---|---|---|---|"]
    for v in variants:
        p = by[v][0].parameters
        sps = float(np.mean([r.train_s / max(r.steps, 1) for r in by[v]]))
        if base:
            bp = base[0].parameters
            bs = float(np.mean([r.train_s / max(r.steps, 1) for r in base]))
            rel_p, rel_t = f"{p / bp:.3f}x", f"{sps / bs:.3f}x"
        else:
            rel_p = rel_t = "–"
        steps = cell([r.steps for r in by[v]], "{:.0f}")
        lines.append(f"| {v} | {p:,} | {rel_p} | {steps} | {sps:.3f} | {rel_t} |")
    doc.table("\n".join(lines))

    att = {v: [r.attention for r in by[v] if r.attention] for v in variants}
    att = {v: a for v, a in att.items() if a}
    if att:
        doc.heading("Attention vs moving objects (the paper's Fig. 2 claim as numbers)")
        lines = ["| Variant | ROC AUC of 1 - alpha | mean alpha, moving | mean alpha, static |",
                 "|---|---|---|---|"]
        for v, a in att.items():
            lines.append(f"| {v} | {cell([x['auc'] for x in a])} | "
                         f"{cell([x['mean_alpha_moving'] for x in a])} | "
                         f"{cell([x['mean_alpha_static'] for x in a])} |")
        doc.table("\n".join(lines))
        doc.text("AUC 0.5 = alpha says nothing about motion; above 0.5 = lower alpha on "
                 "moving objects, as the paper's Fig. 2 suggests.")
        for v in att:
            fig = f"{v}_seed{seeds[0]}/eval/depth/figures/attention.png"
            doc.image(fig, f"{v}: images and attention (white = high alpha)")
    return doc
