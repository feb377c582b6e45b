"""The `egodepth` command: one entry point, subcommands that call library functions.

Each subcommand lives in `egodepth.commands.<name>` and provides `add_arguments(parser)`
and `run(args) -> int`. Command modules import their heavy dependencies lazily, so
`egodepth --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys

from egodepth import __version__
from egodepth.errors import InputError, exception_detail
from egodepth.paths import removed_if_empty_on_failure

# name on the command line -> (module in egodepth.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("synth", "render a synthetic driving world in the KITTI raw/odometry layouts"),
    "prepare": ("prepare", "turn KITTI raw / odometry / an image folder into training snippets"),
    "train": ("train", "train DispNet + PoseNet (baseline, bf, attention, bf_attention)"),
    "eval-depth": ("eval_depth", "KITTI Eigen split depth metrics (paper Table 1)"),
    "eval-pose": ("eval_pose", "KITTI odometry snippet ATE and full-trajectory metrics (Table 2)"),
    "infer": ("infer", "depth, attention maps and trajectory for images, a folder or a video"),
    "export": ("export", "export DispNet and PoseNet to ONNX"),
    "demo": ("demo", "the whole chain on a small synthetic world, on a CPU "
             "(about 21 min on 2 cores, AMD EPYC, measured)"),
    "reproduce": ("reproduce", "the paper's four-variant ablation on a synthetic benchmark"),
}


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions as written, and every option's help naming its default: `(default: X)`
    is added where the help does not already say it (as `default ...` or `(X`), as
    argparse.ArgumentDefaultsHelpFormatter would, without saying it twice."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (action.nargs == 0 or default is None or default is argparse.SUPPRESS
                or default == [] or not action.option_strings or "%(default)" in text
                or "default" in text.lower()):
            return text
        shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) else str(default)
        if f"({shown}" in text:
            return text
        return f"{text} (default: {shown.replace('%', '%%')})".lstrip()


class _Parser(argparse.ArgumentParser):
    """argparse prints usage + error and exits 2; we keep it to the one-line error."""

    def error(self, message: str) -> None:  # noqa: D401
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="egodepth",
        description="Self-supervised depth and ego-motion from monocular video (egodepth).",
    )
    parser.add_argument("--version", action="version", version=f"egodepth {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, (module_name, help_text) in COMMANDS.items():
        module = importlib.import_module(f"egodepth.commands.{module_name}")
        p = sub.add_parser(
            name, help=help_text, description=module.__doc__, formatter_class=HelpFormatter,
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def _subparser(parser: argparse.ArgumentParser, command: str) -> argparse.ArgumentParser:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[command]
    raise KeyError(command)


# options that seed a random stream: numpy's streams take no negative seed, and its legacy
# RandomState (prepare's val split) none from 2**32 on
_SEEDS = ("seed", "seeds", "world_seed")
SEED_LIMIT = 2**32


def _option_problem(action: argparse.Action, value) -> str | None:
    """What is wrong with one parsed option value, or None: every number finite, every seed
    >= 0, no list option naming an entry twice (these hold for every command, so they are
    checked here, before a command has written anything)."""
    values = value if isinstance(value, (list, tuple)) else [value]
    for v in values:
        if isinstance(v, float) and not math.isfinite(v):
            return "expected a finite number"
        if action.dest in _SEEDS and isinstance(v, int) and not 0 <= v < SEED_LIMIT:
            return "expected a seed in 0..2**32-1"
    if isinstance(value, list) and len({repr(v) for v in value}) != len(value):
        return "names an entry twice"
    return None


def check_options(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """InputError for the first option of `args` that breaks `_option_problem`'s rules,
    named as typed (`--max-depth nan: expected a finite number`)."""
    for action in parser._actions:
        value = getattr(args, action.dest, None)
        if isinstance(action, argparse._SubParsersAction) and value in action.choices:
            check_options(action.choices[value], args)  # `prepare kitti-raw`'s own options
            continue
        if not action.option_strings or value is None or value == action.default:
            continue
        problem = _option_problem(action, value)
        if problem:
            shown = " ".join(map(str, value)) if isinstance(value, list) else value
            raise InputError(f"{action.option_strings[-1]} {shown}: {problem}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_options(_subparser(parser, args.command), args)
        with removed_if_empty_on_failure():
            return int(args._run(args) or 0)
    except InputError as exc:
        print(f"egodepth {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"egodepth {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # permission denied, a read-only or full disk: the system said no
        print(f"egodepth {args.command}: error: {os_error_line(exc)}", file=sys.stderr)
        return 2


def os_error_line(exc: OSError) -> str:
    """One line for an OSError that reached the CLI: the file it names and the system's
    reason (`/data/calib.txt: Permission denied`), without the traceback."""
    reason = exc.strerror or exception_detail(exc)
    names = [str(f) for f in (exc.filename, exc.filename2) if f is not None]
    return f"{' -> '.join(names)}: {reason}" if names else reason


if __name__ == "__main__":
    raise SystemExit(main())
