"""Depth on the KITTI Eigen split (paper Table 1), by the SfMLearner / monodepth2 protocol.

Ground truth: velodyne points projected into image 02, nearest point per pixel, depth =
velodyne x (--gt-depth velo-x, SfMLearner and monodepth2, the default) or projected camera
z (proj-z, SfmLearner-Pytorch). Garg crop, 1e-3 < gt < --max-depth, per-image median
scaling, clip to [1e-3, max-depth]; metrics averaged over images. Writes metrics.json,
per_frame.csv, table.md and figures/ to --out; GT maps are cached in --cache. Synthetic
worlds add dense-GT rows: all, static and moving pixels, and pace pixels (vehicles moving
with the camera) where the world has pace masks; for moving and pace, beyond_2x (the
fraction predicted beyond twice the true depth, the hole detector).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

WORLD_FILES = "test_files_eigen.txt"  # a KITTI raw root's own list (egodepth synth writes it)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="checkpoint file, or a run folder (its last.pt)")
    src.add_argument(
        "--predictions", help="FILE.npy: depths [N,H,W] in the order of the file list"
    )
    parser.add_argument("--kitti-raw", required=True, help="KITTI raw root (DATE/DRIVE/...)")
    parser.add_argument(
        "--files", help="test file list (default: the root's own test_files_eigen.txt, which a "
        "synthetic world carries, else the 697 Eigen test files shipped with egodepth)"
    )
    parser.add_argument("--gt-depth", choices=("velo-x", "proj-z"), default="velo-x",
                        help="GT depth of a velodyne point: its x (SfMLearner, monodepth2) or "
                        "its projected camera z (SfmLearner-Pytorch)")
    parser.add_argument("--max-depth", type=float, default=80.0,
                        help="cap in metres on GT and prediction (the protocol's 80)")
    parser.add_argument(
        "--scaling", choices=("median", "none", "camera-height"), default="median",
        help="median: per image by the GT's median (the protocol, default); camera-height: "
        "metric, by the road plane fitted in the predicted depth (no GT), scored beside "
        "median scaling with each image's scale error; none: as predicted")
    parser.add_argument(
        "--camera-height", default="auto", metavar="METRES",
        help="for --scaling camera-height: the camera's height above the road (default "
        "auto: a synthetic world's own, 1.659 m, else KITTI's 1.65 m)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--cache", help="GT cache folder (default: OUT/gt_cache)")
    parser.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    parser.add_argument("--batch-size", type=int, default=8, help="frames per forward pass")
    parser.add_argument("--figures", type=int, default=4, help="sample frames to draw")
    parser.add_argument("--name", default="egodepth", help="method name in the table")


def run(args) -> int:
    import numpy as np

    from egodepth.commands import at_least
    from egodepth.errors import InputError
    from egodepth.evaluation import depth as D
    from egodepth.evaluation.report import depth_table, json_safe
    from egodepth.evaluation.scale import camera_height_arg
    from egodepth.paths import output_dir, refuse_output_inside

    root = Path(args.kitti_raw)
    if not root.is_dir():
        raise InputError(f"{root}: KITTI raw folder not found")
    if args.max_depth <= D.MIN_DEPTH:
        raise InputError(f"--max-depth {args.max_depth}: expected > {D.MIN_DEPTH}")
    at_least(args, batch_size=1, figures=0)
    camera_height = camera_height_arg(args.camera_height, root) \
        if args.scaling == "camera-height" else None
    files = args.files
    if files is None and (root / WORLD_FILES).is_file():
        # a synthetic world's own list: its drive names collide with real KITTI's, so the
        # shipped list would name frames it does not have
        files = root / WORLD_FILES
    print(f"eval-depth: test files from {files or 'the shipped Eigen list (697 frames)'}")
    frames = D.load_file_list(files)
    if not frames:
        raise InputError(f"{files}: the file list is empty")
    refuse_output_inside(args.out, {"--kitti-raw": root})
    if args.cache:
        refuse_output_inside(args.cache, {"--kitti-raw": root}, "--cache")
    out = output_dir(args.out)
    cache = output_dir(args.cache, "--cache") if args.cache else out / "gt_cache"

    alphas: list = []
    at_cap: list[float] = []  # per frame, checkpoints only
    at_floor: list[float] = []
    moving: list = []
    samples: list = []
    if args.predictions:
        predictions = _load_predictions(Path(args.predictions), len(frames))
        cfg = None
    else:
        from egodepth.checkpoint import checkpoint_record, resolve_checkpoint
        from egodepth.evaluation._net import predict_depths
        from egodepth.inference import load_networks, resolve_device

        device = resolve_device(args.device)
        args.checkpoint = resolve_checkpoint(args.checkpoint)  # a run folder: its last.pt
        disp_net, _, cfg = load_networks(args.checkpoint, device)
        scored = checkpoint_record(args.checkpoint)
        print(f"eval-depth: scoring {args.checkpoint} (step {scored['step']})")
        paths = [f.image_path(root) for f in frames]
        for p in paths:
            if not p.is_file():
                raise InputError(f"{p}: image not found")

        from egodepth.evaluation.motion import cap_fraction, floor_fraction

        cap = disp_net.alpha + disp_net.beta  # DispNet's largest disparity
        floor = disp_net.floor_level()

        def generate():
            it = predict_depths(
                disp_net, paths, cfg.data.height, cfg.data.width, device, args.batch_size,
                attention=True,
            )
            for i, (depth, alpha) in enumerate(it):
                at_cap.append(cap_fraction(1.0 / depth, cap))
                at_floor.append(floor_fraction(1.0 / depth, floor))
                dense = D.read_dense_gt(root, frames[i])
                if alpha is not None and dense is not None:
                    alphas.append(alpha)
                    moving.append(dense[1])
                if i < args.figures:
                    samples.append((i, 1.0 / depth, alpha))
                yield depth

        predictions = generate()

    result = D.evaluate_eigen(
        root, frames, predictions, gt_mode=args.gt_depth, max_depth=args.max_depth,
        scaling=args.scaling, cache_dir=cache,
        source=args.predictions or f"the depth of {args.checkpoint}",
        camera_height=camera_height[0] if camera_height else None,
    )
    summary = result.to_dict()
    per_frame = summary.pop("per_frame")
    if camera_height is None:
        del summary["median_scaled"], summary["scale"]
    else:
        summary["protocol"]["camera_height_from"] = camera_height[1]
    summary["source"] = str(args.predictions or args.checkpoint)
    if args.checkpoint:
        summary["checkpoint"] = scored  # the file scored: its path, step, last or best
    summary["files"] = str(files) if files else "shipped: egodepth/splits/test_files_eigen.txt"
    if cfg is not None:
        summary["variant"] = getattr(cfg, "variant", None)
    if at_cap:
        # collapse detectors: a disparity at either end of the sigmoid has no gradient left
        summary["disparity_at_cap"] = float(np.mean(at_cap))
        summary["disparity_at_floor"] = float(np.mean(at_floor))
    if alphas:
        from egodepth.evaluation.attention import attention_motion_auc

        summary["attention_motion"] = attention_motion_auc(alphas, moving)

    (out / "metrics.json").write_text(json.dumps(json_safe(summary), indent=2) + "\n")
    keys = list(dict.fromkeys(k for row in per_frame for k in row))
    with open(out / "per_frame.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(per_frame)

    rows = {f"{args.name} ({args.gt_depth}, cap {args.max_depth:g} m)": result.mean}
    if camera_height is not None:
        rows = {f"{args.name} ({args.gt_depth}, cap {args.max_depth:g} m), metric: camera "
                f"height {camera_height[0]:.3g} m": result.mean,
                f"{args.name} ({args.gt_depth}, cap {args.max_depth:g} m), median-scaled":
                result.median_scaled}
    for part, m in result.dense.items():
        rows[f"{args.name} dense GT, {part} pixels"] = m
    table = depth_table(rows)
    holes = [f"{part} {100 * result.dense[part]['beyond_2x']:.1f} %"
             for part in ("moving", "pace") if "beyond_2x" in result.dense.get(part, {})]
    if holes:  # the hole detector: cars the photometric loss explained as far away
        table += (f"\n\nPixels predicted beyond {D.HOLE_FACTOR:g}x their true depth (holes): "
                  + ", ".join(holes) + ".")
    if camera_height is not None:
        sc = result.scale
        table += (f"\n\nScale from the camera height ({camera_height[1]}): road plane found in "
                  f"{sc['road_plane_frames']} of {sc['frames']} frames; scale error per image "
                  f"(ratio / the median-scaling ratio - 1): median {100 * sc['error_median']:+.1f} "
                  f"%, mean |error| {100 * sc['error_mean_abs']:.1f} %; metric AbsRel "
                  f"{result.mean['abs_rel']:.3f} = "
                  f"{result.mean['abs_rel'] / result.median_scaled['abs_rel']:.2f}x the "
                  f"median-scaled {result.median_scaled['abs_rel']:.3f}.")
    (out / "table.md").write_text(table + "\n")
    print(f"KITTI Eigen split, {len(frames)} frames; protocol: {result.protocol['name']}, "
          f"GT {args.gt_depth}, scaling {args.scaling}")
    print(table)
    if "attention_motion" in summary:
        a = summary["attention_motion"]
        print(f"attention vs moving objects: AUC(1 - alpha) = {a['auc']:.3f}, mean alpha "
              f"moving {a['mean_alpha_moving']:.3f} / static {a['mean_alpha_static']:.3f}")
    if "disparity_at_cap" in summary:
        print(f"disparity at the cap / floor (collapse detectors): "
              f"{100 * summary['disparity_at_cap']:.2f} / "
              f"{100 * summary['disparity_at_floor']:.2f} % of pixels")
    if samples:
        _figures(out / "figures", root, frames, samples)
    print(f"wrote {out / 'metrics.json'}, {out / 'per_frame.csv'}")
    return 0


def _load_predictions(path: Path, n_frames: int):
    """--predictions as a memory-mapped [n_frames,H,W] array, or InputError naming the file."""
    import numpy as np

    from egodepth.errors import InputError

    if not path.is_file():
        raise InputError(f"{path}: predictions file not found")
    try:
        preds = np.load(path, mmap_mode="r")
    except (ValueError, OSError, EOFError) as exc:  # pickled, truncated, not numpy at all
        # numpy reads a file without the .npy header as a pickle, and says so
        reason = "no .npy header" if "pickle" in str(exc) else str(exc)
        raise InputError(f"{path}: not a readable .npy array ({reason})") from None
    if not isinstance(preds, np.ndarray):  # np.load opens a zip whatever the file is named
        preds.close()
        raise InputError(f"{path}: an .npz archive; expected a .npy array of depths [N,H,W]")
    if preds.dtype.kind not in "fiu" or preds.ndim != 3 or len(preds) != n_frames:
        raise InputError(
            f"{path}: expected depths [{n_frames},H,W] (one per listed frame), "
            f"got {preds.dtype} {list(preds.shape)}"
        )
    # Checked here, map by map, so a bad map is refused before any progress bar or output.
    for i, depth in enumerate(preds):
        if not (np.isfinite(depth).all() and (depth > 0).all()):
            raise InputError(f"{path}[{i}]: expected a positive finite depth map (frame {i} of "
                             "the file list)")
    return preds


def _figures(fig_dir: Path, root: Path, frames, samples) -> None:
    import numpy as np

    from egodepth.evaluation._net import load_image
    from egodepth.visualize import attention_figure, colorize, save_png

    images, alphas, disps = [], [], []
    for i, disp, alpha in samples:
        h, w = disp.shape
        img = load_image(frames[i].image_path(root), h, w).transpose(1, 2, 0)
        save_png(fig_dir / f"disp_{i:04d}.png", np.concatenate(
            [(img * 255 + 0.5).astype(np.uint8), colorize(disp)], axis=0))
        images.append(img)
        disps.append(disp)
        alphas.append(alpha)
    if all(a is not None for a in alphas):
        attention_figure(fig_dir / "attention.png", images, alphas, disps)
