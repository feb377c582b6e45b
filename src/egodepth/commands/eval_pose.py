"""Ego-motion on KITTI odometry (paper Table 2) and full trajectories.

Snippet ATE by SfMLearner's protocol (5-frame snippets in the first frame's coordinates,
least-squares scale, sqrt(sum of squared errors) / 5, mean ± population std), with the
true RMSE beside it. Full trajectory: relative poses chained from the snippets (each pair
from the snippet centred on it, so --checkpoint and a re-scoring of its snippet files with
--predictions give the same trajectory), Sim(3)-aligned ATE and RPE
(evo) and KITTI's t_err / r_err over 100..800 m. A model trained on 3-frame snippets gets
its 5-frame snippets by chaining neighbouring predictions. Writes metrics.json,
per_snippet.csv, table.md, snippets/NN/%06d.txt (SfMLearner format), trajectories/ (KITTI
and TUM, readable by evo_ape) and figures/ to --out.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="checkpoint file or run folder")
    src.add_argument(
        "--predictions",
        help="folder of SfMLearner snippet files: DIR/NN/%%06d.txt per sequence "
        "(or DIR/%%06d.txt for a single sequence)",
    )
    parser.add_argument("--kitti-odometry", required=True, help="root with sequences/, poses/")
    parser.add_argument("--sequences", nargs="+", default=["09", "10"])
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--name", default="egodepth", help="method name in the table")


def run(args) -> int:
    import numpy as np

    from egodepth.data.kitti_odometry import image_paths, read_poses, read_times
    from egodepth.errors import InputError
    from egodepth.evaluation import pose as P
    from egodepth.evaluation.motion import diagnostics_table, motion_diagnostics
    from egodepth.evaluation.report import json_safe, pose_table, trajectory_table
    from egodepth.visualize import six_dof_figure, trajectory_figure

    root = Path(args.kitti_odometry)
    if not root.is_dir():
        raise InputError(f"{root}: KITTI odometry folder not found")
    if args.batch_size < 1:
        raise InputError(f"--batch-size {args.batch_size}: expected >= 1")
    sequences = [f"{int(s):02d}" if s.isdigit() else s for s in args.sequences]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    nets = None
    if args.checkpoint:
        from egodepth.checkpoint import load_models
        from egodepth.inference import resolve_device

        device = resolve_device(args.device)
        _, pose_net, cfg = load_models(args.checkpoint, device)
        nets = (pose_net, cfg, device)

    summary: dict = {"protocol": {
        "snippet": "snippet ATE (SfMLearner protocol): 5-frame snippets, first frame = origin, "
        "scale = sum(gt*pred)/sum(pred^2), sqrt(sum ||s*pred-gt||^2)/5, mean ± population std",
        "rmse": "true RMSE over the 4 non-identity frames, same scale",
        "trajectory": "chained relative poses, Sim(3) Umeyama alignment (evo), "
        "KITTI t_err/r_err over 100..800 m (devkit calcSequenceErrors)",
        "chaining": P.CHAINING,
    }, "source": str(args.predictions or args.checkpoint), "sequences": {}}
    table_rows: dict = {}
    traj_rows: dict = {}
    per_snippet_rows = []
    for seq in sequences:
        gt = read_poses(root / "poses" / f"{seq}.txt")
        times = read_times(root / "sequences" / seq / "times.txt")
        if len(times) != len(gt):
            raise InputError(
                f"{root / 'sequences' / seq / 'times.txt'}: {len(times)} times for "
                f"{len(gt)} poses"
            )
        n = len(gt)
        if n < P.SNIPPET_LENGTH:
            raise InputError(f"{root / 'poses' / f'{seq}.txt'}: {n} poses, need at least 5")
        if nets is not None:
            from egodepth.evaluation._net import predict_middle_poses

            pose_net, cfg, device = nets
            paths = image_paths(root, seq, 2)
            if len(paths) != n:
                raise InputError(
                    f"{root / 'sequences' / seq / 'image_2'}: {len(paths)} images for {n} poses"
                )
            middle = predict_middle_poses(
                pose_net, paths, cfg.data.height, cfg.data.width, cfg.data.snippet_length,
                cfg.model.rotation, device, args.batch_size,
            )
            snippets = P.snippets_from_middle_poses(middle, n)
        else:
            pdir = Path(args.predictions)
            pdir = pdir / seq if (pdir / seq).is_dir() else pdir
            snippets = P.read_snippets(pdir)
        snip = P.evaluate_snippets(gt, snippets, seq)  # first, as it names missing snippets
        traj = P.trajectory_from_snippets(snippets, n)
        P.write_snippets(out / "snippets" / seq, snippets, times)
        gt0 = np.linalg.inv(gt[0])[None] @ gt
        tres, aligned = P.evaluate_trajectory(gt0, traj, times, seq)
        P.write_trajectory(out / "trajectories" / f"{seq}_pred", traj, times)
        P.write_trajectory(out / "trajectories" / f"{seq}_pred_sim3", aligned, times)
        P.write_trajectory(out / "trajectories" / f"{seq}_gt", gt0, times)
        # Fig. 3 compares each DoF from the common start (frame 0 = identity in both), so
        # the prediction gets only the Sim(3) scale: the alignment's rotation would tilt
        # every orientation.
        scaled = traj.copy()
        scaled[:, :3, 3] *= tres.sim3_scale
        six_dof_figure(out / "figures" / f"{seq}_six_dof.png", scaled, gt0,
                       f"sequence {seq} (prediction scaled by the Sim(3) scale)")
        trajectory_figure(
            out / "figures" / f"{seq}_trajectory.png",
            {"ground truth": gt0, "prediction (Sim(3))": aligned}, f"sequence {seq}",
        )
        d = P.result_dict(snip)
        rows = d.pop("per_snippet")
        per_snippet_rows += [{"sequence": seq, **r} for r in rows]
        summary["sequences"][seq] = {"snippet": d, "trajectory": P.result_dict(tres),
                                     "motion": motion_diagnostics(traj, gt0)}
        table_rows[seq] = (snip.ate_mean, snip.ate_std)
        traj_rows[seq] = P.result_dict(tres)

    (out / "metrics.json").write_text(json.dumps(json_safe(summary), indent=2) + "\n")
    with open(out / "per_snippet.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["sequence", "first_frame", "ate", "rmse"])
        w.writeheader()
        w.writerows(per_snippet_rows)
    rmse_rows = {
        seq: (summary["sequences"][seq]["snippet"]["rmse_mean"],
              summary["sequences"][seq]["snippet"]["rmse_std"])
        for seq in sequences
    }
    t2 = pose_table(
        {f"{args.name}: snippet ATE (SfMLearner protocol)": table_rows,
         f"{args.name}: snippet RMSE (true)": rmse_rows},
        sequences,
    )
    t3 = trajectory_table(traj_rows)
    t4 = diagnostics_table({seq: summary["sequences"][seq]["motion"] for seq in sequences})
    chaining = f"Trajectory chaining: {P.CHAINING}."
    (out / "table.md").write_text(t2 + "\n\n" + t3 + "\n\n" + chaining + "\n\n" + t4 + "\n")
    print("KITTI odometry, snippet ATE (SfMLearner protocol), metres, mean ± std")
    print(t2)
    print("\nFull trajectory (chained, Sim(3)-aligned)")
    print(t3)
    print(chaining)
    print("\nPer-frame motion, predicted vs true: least-squares gain (correlation), heading change")
    print(t4)
    print(f"wrote {out / 'metrics.json'}, {out / 'per_snippet.csv'}, {out / 'trajectories'}")
    return 0
