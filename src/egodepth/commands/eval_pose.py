"""Ego-motion on KITTI odometry (paper Table 2) and full trajectories.

Snippet ATE by SfMLearner's protocol (5-frame snippets in the first frame's coordinates,
least-squares scale, sqrt(sum of squared errors) / 5, mean ± population std), with the
true RMSE beside it. Full trajectory: relative poses chained from the snippets (each pair
from the snippet centred on it, so --checkpoint and a re-scoring of its snippet files with
--predictions give the same trajectory), Sim(3)-aligned ATE and RPE
(evo) and KITTI's t_err / r_err over 100..800 m. A model trained on 3-frame snippets gets
its 5-frame snippets by chaining neighbouring predictions. --predictions also takes
another method's full KITTI trajectory (evaluation/trajectory_file.py): scored as given, its
snippets from its relative poses. Writes metrics.json,
per_snippet.csv, table.md, snippets/NN/%06d.txt (SfMLearner format), trajectories/ (KITTI
and TUM, readable by evo_ape) and figures/ to --out.
"""

from __future__ import annotations

import argparse
import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy is imported lazily, so `egodepth --help` stays fast
    import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from egodepth.commands import ListOption

    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="checkpoint file, or a run folder (its last.pt)")
    src.add_argument(
        "--predictions",
        help="another method's poses: SfMLearner snippet files (DIR/NN/%%06d.txt per "
        "sequence, or DIR/%%06d.txt for a single sequence), or full KITTI trajectories "
        "(DIR/NN.txt per sequence, or one FILE for a single sequence: 12 numbers a line, "
        "3x4 row-major camera-to-world, as ORB-SLAM and kitti-odom-eval write them)",
    )
    parser.add_argument("--kitti-odometry", required=True, help="root with sequences/, poses/")
    parser.add_argument("--sequences", action=ListOption, default=["09", "10"],
                        metavar="NN",
                        help="sequences to score, comma- or space-separated: 09,10 or 09 10 "
                        "(default 09 10, Table 2's)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    parser.add_argument("--batch-size", type=int, default=8, help="snippets per forward pass")
    parser.add_argument("--name", default="egodepth", help="method name in the table")
    parser.add_argument(
        "--refine-steps", type=int, default=0,
        help="test-time refinement: Adam steps on each snippet's photometric loss with the "
        "checkpoint's depth (default 0: PoseNet's raw output, the paper's protocol)")
    parser.add_argument("--refine-lr", type=float, default=1e-3,
                        help="Adam's rate for --refine-steps (pose-vector units)")
    parser.add_argument("--refine-what", choices=("rotation", "pose"), default="rotation",
                        help="what refinement moves: the rotations (PoseNet's translations "
                        "kept) or the whole pose")
    parser.add_argument(
        "--pose-passes", type=int, default=None,
        help="read PoseNet N times, each time on the sources turned back by the rotation read "
        "so far (translations from the first reading; default: the checkpoint's "
        "model.pose_passes, 1 for the paper's presets and protocol)")
    parser.add_argument(
        "--scaling", choices=("sim3", "camera-height"), default="sim3",
        help="sim3: the trajectory scaled (and aligned) by the GT, the protocol (default); "
        "camera-height: also scaled by the road plane in the checkpoint's depth (no GT), "
        "SE(3)-aligned, with its scale error against the Sim(3) scale")
    parser.add_argument(
        "--camera-height", default="auto", metavar="METRES",
        help="for --scaling camera-height: the camera's height above the road (default auto: "
        "a synthetic world's own, 1.659 m, else KITTI's 1.65 m)")
    parser.add_argument("--motion-prior", choices=("none", "circular"), default="none",
                        help="circular: each step's sideways translation from its turn, "
                        "tx = tz tan(yaw/2), as for a camera moving along its heading on an arc "
                        "(applied after any refinement; default none, the paper's protocol)")


def run(args) -> int:
    from egodepth.commands import at_least
    from egodepth.errors import InputError
    from egodepth.evaluation import pose as P
    from egodepth.paths import output_dir, owned_outputs, refuse_output_inside

    root = Path(args.kitti_odometry)
    if not root.is_dir():
        raise InputError(f"{root}: KITTI odometry folder not found")
    at_least(args, batch_size=1)
    if args.refine_steps < 0 or not args.refine_lr > 0:
        raise InputError(f"--refine-steps {args.refine_steps} --refine-lr {args.refine_lr}: "
                         "expected steps >= 0 and a rate > 0")
    if args.refine_steps and not args.checkpoint:
        raise InputError("--refine-steps: needs --checkpoint (the depth comes from its DispNet)")
    at_least(args, pose_passes=1)
    args.metric_height = None
    if args.scaling == "camera-height":
        if not args.checkpoint:
            raise InputError("--scaling camera-height: needs --checkpoint (the road plane is "
                             "fitted in its DispNet's depth)")
        from egodepth.evaluation.scale import camera_height_arg

        args.metric_height = camera_height_arg(args.camera_height, root)
    if (args.pose_passes or 1) > 1 and not args.checkpoint:
        raise InputError("--pose-passes: needs --checkpoint (PoseNet reads again)")
    sequences = [f"{int(s):02d}" if s.isdigit() else s for s in args.sequences]
    refuse_output_inside(args.out, {"--kitti-odometry": root, "--predictions": args.predictions})
    out = output_dir(args.out)

    nets = None
    if args.checkpoint:
        from egodepth.checkpoint import checkpoint_record, resolve_checkpoint
        from egodepth.inference import load_networks, resolve_device

        device = resolve_device(args.device)
        args.checkpoint = resolve_checkpoint(args.checkpoint)  # a run folder: its last.pt
        disp_net, pose_net, cfg = load_networks(args.checkpoint, device)
        scored = checkpoint_record(args.checkpoint)
        print(f"eval-pose: scoring {args.checkpoint} (step {scored['step']})")
        nets = (pose_net, cfg, device, disp_net)
    args.model_passes = nets[1].model.pose_passes if nets else 1
    if args.pose_passes is None:
        args.pose_passes = args.model_passes

    # Every sequence is read and scored before anything is written, so a bad file in the
    # last sequence leaves an earlier run's results in --out as they were.
    results = {seq: _score_sequence(root, seq, args, nets) for seq in sequences}

    source = str(args.predictions or args.checkpoint)
    summary: dict = {"protocol": {
        "snippet": "snippet ATE (SfMLearner protocol): 5-frame snippets, first frame = origin, "
        "scale = sum(gt*pred)/sum(pred^2), sqrt(sum ||s*pred-gt||^2)/5, mean ± population std",
        "rmse": "true RMSE over the 4 non-identity frames, same scale",
        "trajectory": "chained relative poses, Sim(3) Umeyama alignment (evo), "
        "KITTI t_err/r_err over 100..800 m (devkit calcSequenceErrors)",
        "chaining": P.CHAINING,
        "refinement": _refinement(args),
        "refine_steps": args.refine_steps,
        "pose_passes": args.pose_passes,
        "model_pose_passes": args.model_passes,
        "motion_prior": args.motion_prior,
    }, "source": source, "sequences": {}}
    if args.predictions:  # snippet files or trajectory files, per sequence
        from egodepth.evaluation.trajectory_file import predictions_protocol

        summary["protocol"]["chaining"], summary["protocol"]["predictions"] = \
            predictions_protocol(args.predictions, sequences, P.CHAINING)
    if args.checkpoint:
        summary["checkpoint"] = scored  # the file scored: its path, step, last or best
    with owned_outputs(out, "eval-pose", source):  # everything is scored: now write
        _write_results(out, args, sequences, results, summary)
    print(f"wrote {out / 'metrics.json'}, {out / 'per_snippet.csv'}, {out / 'trajectories'}")
    return 0


def _write_results(out: Path, args, sequences: list[str], results: dict, summary: dict) -> None:
    """metrics.json, per_snippet.csv, table.md and every sequence's files; the tables to
    standard output."""
    from egodepth.evaluation import pose as P
    from egodepth.evaluation.motion import diagnostics_table
    from egodepth.evaluation.report import json_safe, pose_table, trajectory_table

    table_rows: dict = {}
    rmse_rows: dict = {}
    traj_rows: dict = {}
    per_snippet_rows = []
    for seq, r in results.items():
        _write_sequence(out, seq, r)
        d = P.result_dict(r.snippet)
        rows = d.pop("per_snippet")
        per_snippet_rows += [{"sequence": seq, **row} for row in rows]
        summary["sequences"][seq] = {"snippet": d, "trajectory": P.result_dict(r.trajectory),
                                     "motion": r.motion}
        if r.metric is not None:
            summary["sequences"][seq]["trajectory_metric"] = r.metric
        table_rows[seq] = (r.snippet.ate_mean, r.snippet.ate_std)
        rmse_rows[seq] = (r.snippet.rmse_mean, r.snippet.rmse_std)
        traj_rows[seq] = P.result_dict(r.trajectory)

    (out / "metrics.json").write_text(json.dumps(json_safe(summary), indent=2) + "\n")
    with open(out / "per_snippet.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["sequence", "first_frame", "ate", "rmse"])
        w.writeheader()
        w.writerows(per_snippet_rows)
    t2 = pose_table(
        {f"{args.name}: snippet ATE (SfMLearner protocol)": table_rows,
         f"{args.name}: snippet RMSE (true)": rmse_rows},
        sequences,
    )
    t3 = trajectory_table(traj_rows)
    t4 = diagnostics_table({seq: summary["sequences"][seq]["motion"] for seq in sequences})
    chaining = (f"Trajectory chaining: {summary['protocol']['chaining']}. "
                f"Poses: {_refinement(args)}.")
    (out / "table.md").write_text(t2 + "\n\n" + t3 + "\n\n" + chaining + "\n\n" + t4 + "\n")
    print("KITTI odometry, snippet ATE (SfMLearner protocol), metres, mean ± std")
    print(t2)
    print("\nFull trajectory (chained, Sim(3)-aligned)")
    print(t3)
    print(chaining)
    metric = _metric_lines(args, results)
    if metric:
        print("\n" + metric)
        with open(out / "table.md", "a") as fh:
            fh.write("\n" + metric + "\n")
    print("\nPer-frame motion, predicted vs true: least-squares gain (correlation), heading change")
    print(t4)


@dataclass
class _Scored:
    """One sequence, scored and not yet written."""

    times: np.ndarray  # [N] seconds
    gt0: np.ndarray  # [N,4,4] GT with frame 0 as world
    snippets: dict  # first frame -> [5,4,4] T_first_from_k
    traj: np.ndarray  # [N,4,4] chained prediction
    aligned: np.ndarray  # [N,4,4] traj after the Sim(3) alignment
    snippet: object  # evaluation.pose.SnippetResult
    trajectory: object  # evaluation.pose.TrajectoryResult
    motion: dict  # evaluation.motion.motion_diagnostics
    metric: dict | None = None  # --scaling camera-height: the metric trajectory's scores
    metric_traj: np.ndarray | None = None  # [N,4,4] the same trajectory in metres


def _read_ground_truth(root: Path, seq: str) -> tuple[np.ndarray, np.ndarray]:
    """(poses [N,4,4], times [N]) of a sequence; InputError naming the file that is bad."""
    import numpy as np

    from egodepth.data.kitti_odometry import read_poses, read_times
    from egodepth.errors import InputError
    from egodepth.evaluation import pose as P

    pose_file = root / "poses" / f"{seq}.txt"
    times_file = root / "sequences" / seq / "times.txt"
    gt = read_poses(pose_file)
    P.check_gt_poses(gt, pose_file)
    times = read_times(times_file)
    if len(times) != len(gt):
        raise InputError(f"{times_file}: {len(times)} times for {len(gt)} poses")
    if not np.isfinite(times).all():  # a NaN time made every RPE nan, with exit 0
        raise InputError(f"{times_file}: non-finite time; expected seconds, one a line")
    if len(gt) < P.SNIPPET_LENGTH:
        raise InputError(f"{pose_file}: {len(gt)} poses, need at least 5")
    return gt, times


def _predicted_snippets(root: Path, seq: str, n: int, args, nets) -> dict:
    """first frame -> [5,4,4] T_first_from_k, from the network or the --predictions files."""
    from egodepth.errors import InputError
    from egodepth.evaluation import pose as P

    if nets is None:
        pdir = Path(args.predictions)
        return P.read_snippets(pdir / seq if (pdir / seq).is_dir() else pdir)
    from egodepth.data.kitti_odometry import image_paths
    from egodepth.evaluation._net import predict_middle_poses

    pose_net, cfg, device, disp_net = nets
    paths = image_paths(root, seq, 2)
    if len(paths) != n:
        raise InputError(f"{paths[0].parent if paths else root / 'sequences' / seq}: "
                         f"{len(paths)} images for {n} poses")
    refine = None
    if args.refine_steps or args.pose_passes > 1:
        refine = _refiner(root, seq, paths[0], nets, args)
    middle = predict_middle_poses(
        pose_net, paths, cfg.data.height, cfg.data.width, cfg.data.snippet_length,
        cfg.model.rotation, device, args.batch_size, refine=refine,
    )
    return P.snippets_from_middle_poses(middle, n)


def _refinement(args) -> str:
    prior = ("; sideways steps from the turns (circular motion, tx = tz tan(yaw/2); not the "
             "paper's protocol)" if args.motion_prior == "circular" else "")
    passes = args.pose_passes
    if not args.refine_steps and passes == 1:
        source = "the predictions" if args.predictions else "PoseNet's raw output"
        return source + (prior or " (the paper's protocol)")
    turned = ("the sources turned back by the rotation read so far (translations from the "
              "first reading)")
    if not args.refine_steps and passes == args.model_passes:
        return (f"PoseNet's output as the model reads it (model.pose_passes): {passes} passes, "
                f"{turned}; the paper's protocol reads once" + prior)
    read = f"PoseNet read {passes} times, {turned}" if passes > 1 else ""
    if not args.refine_steps:
        return read + " (not the paper's protocol)" + prior
    moved = "rotations" if args.refine_what == "rotation" else "poses"
    start = f", starting from {read}" if read else ""
    return (f"{moved} refined at test time, {args.refine_steps} Adam steps (rate "
            f"{args.refine_lr:g}) on each snippet's photometric loss with the checkpoint's "
            f"depth{start} (not the paper's protocol)" + prior)


def _refiner(root: Path, seq: str, first_image: Path, nets, args):
    """(tgt, srcs, PoseOutput) -> pose vectors read again (--pose-passes) and then refined
    (--refine-steps), with camera 2's intrinsics (calib.txt P2) scaled from the sequence's
    image size to the network's."""
    from dataclasses import replace

    import torch

    from egodepth.evaluation.derotate import derotated_poses
    from egodepth.evaluation.refine import refine_poses
    from egodepth.geometry import scale_intrinsics
    from egodepth.training.system import DepthPoseSystem

    pose_net, cfg, device, disp_net = nets
    P2, (w0, h0) = _camera_2(root, seq, first_image)
    K = torch.from_numpy(P2[:, :3]).float()
    K = scale_intrinsics(K, cfg.data.width / w0, cfg.data.height / h0).to(device)
    system = DepthPoseSystem(disp_net, pose_net, cfg)
    sideways = args.motion_prior if args.motion_prior == "circular" else "free"

    def refine(tgt, srcs, pose_out):
        Kb = K.expand(len(tgt), 3, 3)
        vec = derotated_poses(pose_net, tgt, srcs, Kb, pose_out.pose_vec,
                              passes=args.pose_passes)
        return refine_poses(system, tgt, srcs, Kb, replace(pose_out, pose_vec=vec),
                            steps=args.refine_steps, lr=args.refine_lr, what=args.refine_what,
                            sideways=sideways)

    return refine


def _score_sequence(root: Path, seq: str, args, nets) -> _Scored:
    import numpy as np

    from egodepth.evaluation import pose as P
    from egodepth.evaluation.motion import motion_diagnostics

    gt, times = _read_ground_truth(root, seq)
    given = None  # a KITTI trajectory file's poses, frame 0 = world
    if args.predictions:
        from egodepth.evaluation.trajectory_file import given_trajectory

        given = given_trajectory(args.predictions, seq, len(args.sequences), len(gt))
    if given is not None:  # its snippets, from its relative poses
        from egodepth.evaluation.trajectory_file import snippets_from_trajectory

        snippets = snippets_from_trajectory(given)
    else:
        snippets = _predicted_snippets(root, seq, len(gt), args, nets)
    if args.motion_prior == "circular":
        from egodepth.evaluation.motion_prior import apply_circular_motion

        snippets = apply_circular_motion(snippets)
    snippet = P.evaluate_snippets(gt, snippets, seq)  # first: it names missing snippets
    if given is not None and args.motion_prior == "none":
        traj = given  # the trajectory as given, not re-chained from its snippets
    else:
        traj = P.trajectory_from_snippets(snippets, len(gt))
    gt0 = np.linalg.inv(gt[0])[None] @ gt
    trajectory, aligned = P.evaluate_trajectory(gt0, traj, times, seq)
    scored = _Scored(times, gt0, snippets, traj, aligned, snippet, trajectory,
                     motion_diagnostics(traj, gt0))
    if args.metric_height is not None:
        scored.metric, scored.metric_traj = _metric_trajectory(
            root, seq, args, nets, gt0, traj, times, trajectory.sim3_scale)
    return scored


def _camera_2(root: Path, seq: str, first_image: Path):
    """(P2 [3,4], (width, height) of the sequence's images) from calib.txt; InputError
    naming the file when its principal point lies outside those images."""
    from PIL import Image

    from egodepth.data.kitti_odometry import read_odometry_calib
    from egodepth.data.kitti_raw import check_principal_point

    calib = root / "sequences" / seq / "calib.txt"
    P2 = read_odometry_calib(calib)["P2"]
    with Image.open(first_image) as im:
        size = im.size
    check_principal_point(P2[:, :3], size, f"{calib} (P2)", Path(first_image).parent)
    return P2, size


def _metric_trajectory(root: Path, seq: str, args, nets, gt0, traj, times,
                       sim3_scale: float) -> tuple[dict, np.ndarray]:
    """(scores, poses [N,4,4]) of the trajectory in metres by the camera height,
    SE(3)-aligned and scored: each pair's translation times its frame's road-plane scale
    (`scale.scaled_translations`; with loss.normalize_depth a translation is in units of
    its frame's mean depth, so one factor for the sequence is wrong wherever the mean
    depth changes: on the demo's drive 41 % off, per frame 10 %)."""
    import numpy as np

    from egodepth.data.kitti_odometry import image_paths
    from egodepth.errors import InputError
    from egodepth.evaluation import pose as P
    from egodepth.evaluation.scale import (
        frame_scales_from_depth,
        scaled_translations,
        sequence_scale,
    )

    pose_net, cfg, device, disp_net = nets
    paths = image_paths(root, seq, 2)
    P2, size = _camera_2(root, seq, paths[0])
    height, source = args.metric_height
    scales = frame_scales_from_depth(
        disp_net, paths, P2[:, :3], size, cfg.data.height, cfg.data.width, device, height,
        args.batch_size, normalize=cfg.loss.normalize_depth)
    median, fitted = sequence_scale(scales)
    if median is None:
        raise InputError(f"{paths[0].parent}: no road plane in the lower image band of any "
                         "frame; --scaling camera-height needs the road in view")
    rel = np.linalg.inv(traj[:-1]) @ traj[1:]
    metric = P.chain_relative(scaled_translations(rel, scales, cfg.data.snippet_length))
    res, _ = P.evaluate_trajectory(gt0, metric, times, seq, fixed_scale=1.0)
    # the scale the GT would still ask of the metric trajectory: 1 where the metres are right
    residual, _ = P.evaluate_trajectory(gt0, metric, times, seq)
    d = P.result_dict(res)
    d.pop("sim3_scale")
    return {"camera_height": height, "camera_height_from": source, "scale": median,
            "scale_per": "frame (translations in units of each frame's mean depth)"
            if cfg.loss.normalize_depth else "frame",
            "road_plane_frames": fitted, "frames": len(scales), "sim3_scale": sim3_scale,
            "scale_error": 1.0 / residual.sim3_scale - 1.0 if residual.sim3_scale > 0
            else float("nan"),
            "alignment": "SE(3) (no scale from the GT)", **d}, metric


def _metric_lines(args, results: dict) -> str:
    """The metric trajectories' lines for table.md and the terminal (empty without them)."""
    rows = [(seq, r.metric) for seq, r in results.items() if r.metric is not None]
    if not rows:
        return ""
    height, source = args.metric_height
    lines = [f"Metric trajectory: scaled by the camera height ({height:.3g} m, {source}) from "
             "the road plane in the checkpoint's depth, SE(3)-aligned"]
    for seq, m in rows:
        lines.append(f"- {seq}: median scale {m['scale']:.4g} a frame, scale error "
                     f"{100 * m['scale_error']:+.1f} % (the Sim(3) scale the GT still asks); "
                     f"road plane in {m['road_plane_frames']}"
                     f" of {m['frames']} frames, ATE RMSE {m['ate_rmse']:.4f} m, t_err "
                     f"{m['t_err']:.2f} %, r_err {m['r_err']:.2f} °/100 m")
    return "\n".join(lines)


def _write_sequence(out: Path, seq: str, r: _Scored) -> None:
    """snippets/, trajectories/ and figures/ of one sequence."""
    from egodepth.evaluation import pose as P
    from egodepth.visualize import six_dof_figure, trajectory_figure

    P.write_snippets(out / "snippets" / seq, r.snippets, r.times)
    P.write_trajectory(out / "trajectories" / f"{seq}_pred", r.traj, r.times)
    P.write_trajectory(out / "trajectories" / f"{seq}_pred_sim3", r.aligned, r.times)
    P.write_trajectory(out / "trajectories" / f"{seq}_gt", r.gt0, r.times)
    if r.metric_traj is not None:  # metres, by the camera height: no GT in it
        P.write_trajectory(out / "trajectories" / f"{seq}_pred_metric", r.metric_traj,
                           r.times)
    # Fig. 3 compares each DoF from the common start (frame 0 = identity in both), so
    # the prediction gets only the Sim(3) scale: the alignment's rotation would tilt
    # every orientation.
    scaled = r.traj.copy()
    scaled[:, :3, 3] *= r.trajectory.sim3_scale
    six_dof_figure(out / "figures" / f"{seq}_six_dof.png", scaled, r.gt0,
                   f"sequence {seq} (prediction scaled by the Sim(3) scale)")
    trajectory_figure(
        out / "figures" / f"{seq}_trajectory.png",
        {"ground truth": r.gt0, "prediction (Sim(3))": r.aligned}, f"sequence {seq}",
    )
