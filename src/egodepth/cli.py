"""The `egodepth` command: one entry point, subcommands that call library functions.

Each subcommand lives in `egodepth.commands.<name>` and provides `add_arguments(parser)`
and `run(args) -> int`. Command modules import their heavy dependencies lazily, so
`egodepth --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from egodepth import __version__
from egodepth.errors import InputError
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
    "demo": ("demo", "the whole chain on a small synthetic world, on a CPU, in minutes"),
    "reproduce": ("reproduce", "the paper's four-variant ablation on a synthetic benchmark"),
}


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
            name, help=help_text, description=module.__doc__,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with removed_if_empty_on_failure():
            return int(args._run(args) or 0)
    except InputError as exc:
        print(f"egodepth {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"egodepth {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
