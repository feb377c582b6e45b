"""Train DispNet + PoseNet on a prepared folder (one of the paper's four variants).

  egodepth train --config bf_attention --data PREPARED --out runs/bfa [key=value ...]
  egodepth train --resume runs/bfa [train.max_steps=400000]

--config takes a YAML path or a preset name (baseline, bf, attention, bf_attention,
cpu_small). key=value overrides, anywhere on the line, follow the config's sections, e.g.
optim.lr=1e-4 train.max_steps=5000 data.num_workers=0. Ctrl-C (or SIGTERM) saves
RUN_DIR/last.pt after the step in progress and exits; --resume continues exactly from it.
Many processes or GPUs:
  torchrun --nproc_per_node=N -m egodepth train --config ... --data ... --out ...
each process takes optim.batch_size snippets a step: the effective batch is
batch_size x N (scale optim.lr yourself if you want the paper's per-snippet rate).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from egodepth.config import PRESETS, preset_path  # noqa: F401 (re-exported)
from egodepth.errors import InputError
from egodepth.paths import refuse_output_inside


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="YAML path or preset name (default: bf_attention)")
    parser.add_argument("--data", help="prepared folder from `egodepth prepare` (data.root)")
    parser.add_argument("--out", help="run folder for config.yaml, checkpoints, TensorBoard")
    parser.add_argument(
        "--resume", metavar="RUN_DIR", help="continue RUN_DIR exactly from its last.pt"
    )
    parser.add_argument("--precision", choices=("32", "bf16", "16"),
                        help="train.precision (default: the config's, 32 in every preset)")
    parser.add_argument("--device", help="train.device: auto | cpu | cuda | cuda:N (default: "
                        "the config's, auto in every preset)")
    parser.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    parser.add_argument("overrides", nargs="*", metavar="key=value",
                        help="config overrides, space-separated key=value words")
    _accept_overrides_anywhere(parser)


def _accept_overrides_anywhere(parser: argparse.ArgumentParser) -> None:
    """argparse fills a nargs="*" positional from one run of words only, so in
    `--config X a=1 --out R b=2` it calls b=2 unrecognized. The subcommand's parser hands
    such leftovers back to `egodepth`'s, which refuses them: claim the ones that are not
    options as overrides (in command-line order, so the last of a key still wins)."""
    parse = parser.parse_known_args

    def parse_known_args(args=None, namespace=None):
        namespace, rest = parse(args, namespace)
        namespace.overrides = [*namespace.overrides, *(a for a in rest if not a.startswith("-"))]
        return namespace, [a for a in rest if a.startswith("-")]

    parser.parse_known_args = parse_known_args


def _check_run_folder(out_dir: Path) -> None:
    """--out must be a folder or a path one can create (mkdir would raise FileExistsError)."""
    for p in (out_dir, *out_dir.parents):
        if p.exists():
            if not p.is_dir():
                what = "a file" if p == out_dir else f"inside the file {p}"
                raise InputError(f"--out {out_dir}: {what}, expected a run folder")
            return


def _as_typed(exc: InputError, typed: dict[str, tuple[str, str]]) -> InputError:
    """`exc` with a config key the user set by an option named as that option: the
    `train.device='x'` or `override train.device=x` of the config's checks becomes
    `--device x`, the flag that was typed."""
    text = str(exc)
    for key, (flag, value) in typed.items():
        for prefix in (f"override {key}=", f"{key}="):
            if text.startswith(prefix) and ": " in text:
                return InputError(f"{flag} {value}: {text.split(': ', 1)[1]}")
    return exc


def run(args: argparse.Namespace) -> int:
    from egodepth.config import load_config
    from egodepth.training.trainer import TrainingDiverged, train

    overrides = list(args.overrides)
    if args.data:
        overrides.append(f"data.root={Path(args.data).resolve()}")
    if args.precision:
        overrides.append(f"train.precision={args.precision}")
    if args.device:
        overrides.append(f"train.device={args.device}")
    if args.resume:
        run_dir = Path(args.resume)
        if run_dir.is_file():
            raise InputError(f"--resume {run_dir}: a file; expected the run folder holding "
                             f"it (--resume {run_dir.parent})")
        if not (run_dir / "config.yaml").is_file():
            raise InputError(f"{run_dir / 'config.yaml'}: not found; --resume expects a run folder")
        if args.out and Path(args.out).resolve() != run_dir.resolve():
            raise InputError(f"--out {args.out}: --resume continues in {run_dir} itself")
        config_path = Path(args.config) if args.config else run_dir / "config.yaml"
        if args.config:
            config_path = preset_path(args.config)
        out_dir = run_dir
    else:
        if not args.out:
            raise InputError("--out: a run folder is required (or --resume RUN_DIR)")
        out_dir = Path(args.out)
        _check_run_folder(out_dir)
        if (out_dir / "last.pt").is_file():
            raise InputError(
                f"{out_dir}: already holds a run (last.pt); use --resume {out_dir} or a new --out"
            )
        config_path = preset_path(args.config or "bf_attention")
    typed = {key: (flag, value) for key, flag, value in (
        ("data.root", "--data", args.data), ("train.precision", "--precision", args.precision),
        ("train.device", "--device", args.device)) if value}
    try:
        cfg = load_config(config_path, overrides)
        if not args.resume:  # a run folder inside the prepared data it trains on
            data = {"--data": args.data} if args.data else {"data.root": cfg.data.root}
            refuse_output_inside(out_dir, data)
        result = train(cfg, out_dir, resume=bool(args.resume), progress=not args.no_progress)
    except InputError as exc:
        raise _as_typed(exc, typed) from None
    except TrainingDiverged as exc:
        if os.environ.get("RANK", "0") == "0":
            print(f"egodepth train: error: {exc}", file=sys.stderr)
        return 3
    if os.environ.get("RANK", "0") != "0":
        return 0  # under torchrun, rank 0 speaks for the job
    if result.stopped_by == "interrupt":
        print(
            f"egodepth train: interrupted at step {result.steps}; saved {result.last_checkpoint}"
            f" (continue with --resume {out_dir})",
            file=sys.stderr,
        )
        return 130
    shown = ", ".join(f"{k}={v:.4g}" for k, v in sorted(result.metrics.items()))
    print(
        f"egodepth train: {result.steps} steps in {result.wall_time_s:.0f} s "
        f"({result.stopped_by}); last {result.last_checkpoint}"
        + (f", best {result.best_checkpoint} (on train.select_on={cfg.train.select_on}; a "
           "run folder means last.pt)" if result.best_checkpoint else "")
        + (f"; {shown}" if shown else "")
    )
    return 0
