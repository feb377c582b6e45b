"""Turn KITTI raw, KITTI odometry or a folder of video frames into training snippets.

Errors (exit status 2, one line naming the file; nothing already prepared is touched):
  the root/folder is missing or holds no drives, sequences or images; a calibration file
  (calib_cam_to_cam.txt, calib_velo_to_cam.txt, calib_imu_to_velo.txt, calib.txt) is
  missing, malformed, not UTF-8 text or has a focal length that is not positive and
  finite; a --static-frames / --test-scenes list cannot be read; bad --size (WIDTHxHEIGHT;
  portrait for landscape frames means the order is swapped), --intrinsics or --calib;
  --out already prepared at another --size, or the --root / --folder it reads (or inside
  it); a principal point (cx, cy) outside the frames; --val-fraction 1; a --val-sequences
  name that matches no sequence; a camera, sequence or --val-sequences name given twice;
  every sequence skipped; no target left for train.txt.
Warnings, the sequence skipped (listed in summary.json, redone by the next run):
  a corrupt or unreadable frame, a gap in the frame numbering, frames of different sizes
  in one sequence, fewer than 5 frames, a requested odometry sequence that is not there.
Warnings, the sequence prepared without that ground truth:
  missing or partial oxts / pose files / synthetic depth and motion.
Sequences already finished (a .done marker) are skipped; rerun to resume.
--check (kitti-raw, kitti-odometry): a dry run that reads the root, writes nothing, and lists
what is present and missing for training and for evaluation (exit 0 ready, 2 not).
"""

from __future__ import annotations

import argparse
import sys

from egodepth import sizes

EPILOG = "Run `egodepth prepare SOURCE --help` for the options of each source."


def _common(p: argparse.ArgumentParser, check: bool = False) -> None:
    if check:
        p.add_argument(
            "--check", action="store_true",
            help="dry run: read ROOT and print what is present and what is missing for "
                 "training and for evaluation, one line per problem and a summary; writes "
                 "nothing, exit 0 if ready, 2 if not (--out not needed)",
        )
    p.add_argument("--out", required=not check,
                   help="output folder (created; finished sequences kept)")
    p.add_argument("--size", default="416x128",
                   help=f"frame size, {sizes.HELP} (416x128, as synth --size)")
    p.add_argument(
        "--val-fraction", type=float, default=0.1,
        help="probability that a target frame goes to val.txt, in [0, 1) (0.1, fixed seed 8964)",
    )
    p.add_argument(
        "--val-sequences", default="",
        help="comma-separated sequences (or raw drives) held out whole for validation",
    )
    p.add_argument("--seed", type=int, default=8964, help="seed of the val split (8964)")
    p.add_argument("--jobs", type=int, default=1, help="sequences prepared in parallel (1)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from egodepth.cli import HelpFormatter

    parser.formatter_class = HelpFormatter
    parser.epilog = EPILOG
    sub = parser.add_subparsers(dest="source", metavar="SOURCE", parser_class=type(parser))
    sub.required = True
    doc = __doc__.split("\n", 2)[2]

    def add(name: str, help_text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(
            name, help=help_text, description=f"{help_text}.\n\n{doc}",
            formatter_class=HelpFormatter,
        )
        return p

    p = add("kitti-raw", "KITTI raw drives (cameras 02 and 03 as separate sequences)")
    p.add_argument("--root", required=True, help="KITTI raw root: <date>/<date>_drive_NNNN_sync")
    p.add_argument(
        "--static-frames", default="auto",
        help="list of static frames never used as targets: a file, 'shipped' (SfMLearner's), "
             "'none', or 'auto' (default): ROOT/static_frames.txt if there, else the shipped "
             "list for real (not synthetic) drives",
    )
    p.add_argument(
        "--test-scenes", default="auto",
        help="list of drives left out: a file, 'shipped' (the Eigen test scenes), 'none', or "
             "'auto' (default): ROOT/test_scenes_eigen.txt if there (a synthetic world writes "
             "it), else the shipped list for real drives",
    )
    p.add_argument("--cameras", default="2,3", help="cameras to prepare, comma-separated (2,3)")
    _common(p, check=True)

    p = add("kitti-odometry", "KITTI odometry sequences (camera 2 by default)")
    p.add_argument("--root", required=True, help="KITTI odometry root: sequences/NN, poses/NN.txt")
    p.add_argument("--sequences", default="00-08",
                   help="comma-separated sequences or ranges, e.g. 00-08 or 09,10 (00-08)")
    p.add_argument("--cameras", default="2",
                   help="cameras to prepare, comma-separated: 2, 3 or 2,3 (2)")
    p.add_argument(
        "--test-sequences", default="auto",
        help="list of sequences left out even if --sequences names them: a file, 'none', or "
             "'auto' (default): ROOT/test_sequences.txt if there (a synthetic world writes it)",
    )
    _common(p, check=True)

    p = add("images", "a folder of video frames (or of such folders) with known intrinsics")
    p.add_argument("--folder", required=True, help="images in time order by name, or subfolders")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--intrinsics", help="fx,fy,cx,cy of the images as they are on disk")
    g.add_argument("--calib", help="file with a 3x3 K, a 3x4 P, or KITTI P_rect_02 / P2")
    _common(p)


def _list_arg(value: str) -> str | None:
    """'none' -> None; 'auto' / 'shipped' in any case -> the keyword; else a file path."""
    word = value.strip().lower()
    if word == "none":
        return None
    return word if word in ("auto", "shipped") else value


def _cameras(spec: str) -> tuple[int, ...]:
    from egodepth.errors import InputError

    try:
        cams = tuple(int(c) for c in spec.split(",") if c.strip())
    except ValueError:
        cams = ()
    if not cams or any(c not in (2, 3) for c in cams):
        raise InputError(f"--cameras {spec!r}: expected 2, 3 or 2,3")
    if len(set(cams)) != len(cams):  # the same sequence prepared, and listed, twice
        raise InputError(f"--cameras {spec}: names a camera twice (expected 2, 3 or 2,3)")
    return cams


def _names(spec: str, option: str) -> list[str]:
    """A comma-separated list of names; InputError if one is given twice."""
    from egodepth.errors import InputError

    names = [v.strip() for v in spec.split(",") if v.strip()]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InputError(f"{option} {spec}: names {twice[0]} twice")
    return names


def run(args: argparse.Namespace) -> int:
    from egodepth.commands import at_least
    from egodepth.data import prepare
    from egodepth.errors import InputError
    from egodepth.paths import output_dir

    if getattr(args, "check", False):
        return _check(args)
    if args.out is None:
        raise InputError("--out: required (or --check for a dry run that writes nothing)")
    w, h = sizes.parse_size(args.size)
    if not 0.0 <= args.val_fraction < 1.0:
        raise InputError(f"--val-fraction {args.val_fraction}: expected a number in [0, 1) "
                         "(1 would leave train.txt empty)")
    at_least(args, jobs=1)
    output_dir(args.out)  # a bad --out (a file, a read-only parent) before any work
    common = dict(
        size=(h, w),
        val_fraction=args.val_fraction,
        val_sequences=_names(args.val_sequences, "--val-sequences"),
        seed=args.seed,
        jobs=args.jobs,
    )
    if args.source == "kitti-raw":
        summary = prepare.prepare_kitti_raw(
            args.root, args.out, cameras=_cameras(args.cameras),
            static_frames=_list_arg(args.static_frames), test_scenes=_list_arg(args.test_scenes),
            **common,
        )
    elif args.source == "kitti-odometry":
        summary = prepare.prepare_kitti_odometry(
            args.root, args.out, sequences=args.sequences, cameras=_cameras(args.cameras),
            test_sequences=_list_arg(args.test_sequences), **common,
        )
    else:
        K = prepare.read_intrinsics(args.intrinsics, args.calib)
        given = f"--intrinsics {args.intrinsics}" if args.intrinsics else args.calib
        summary = prepare.prepare_images(args.folder, args.out, intrinsics=K,
                                         intrinsics_from=given, **common)

    for note in summary.notes:
        print(f"egodepth prepare: {note}")
    for warning in summary.warnings:
        print(f"egodepth prepare: warning: {warning}", file=sys.stderr)
    for s in summary.skipped:
        print(f"egodepth prepare: warning: skipped {s.name}: {s.reason}", file=sys.stderr)
    done = [s for s in summary.sequences if s.status == "prepared"]
    kept = [s for s in summary.sequences if s.status == "already prepared"]
    print(
        f"{args.out}: {len(done)} sequences prepared, {len(kept)} already prepared, "
        f"{len(summary.skipped)} skipped, {len(summary.excluded)} excluded; "
        f"{summary.train} train / {summary.val} val targets "
        f"({summary.static_targets_excluded} static frames left out); see summary.json"
    )
    return 0


def _check(args: argparse.Namespace) -> int:
    """prepare --check: the report of egodepth.data.kitti_check; exit 0 if ready, else 2."""
    from egodepth.data import kitti_check

    if args.source == "kitti-raw":
        report = kitti_check.check_kitti_raw(
            args.root, cameras=_cameras(args.cameras), test_scenes=_list_arg(args.test_scenes),
        )
    else:
        report = kitti_check.check_kitti_odometry(
            args.root, sequences=args.sequences, cameras=_cameras(args.cameras),
            test_sequences=_list_arg(args.test_sequences),
        )
    for line in report.lines():
        print(line)
    return 0 if report.ok else 2
