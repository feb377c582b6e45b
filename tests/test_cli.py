import subprocess
import sys

import pytest

from egodepth.cli import COMMANDS, main


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "egodepth", *args], capture_output=True, text=True, timeout=120
    )


def test_help_lists_every_subcommand():
    out = run_cli("--help")
    assert out.returncode == 0
    for name in COMMANDS:
        assert name in out.stdout


def test_unknown_subcommand_is_one_line_and_exit_2():
    out = run_cli("frobnicate")
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1
    assert "frobnicate" in out.stderr


def test_bad_argument_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--no-such-flag"])
    assert exc.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_subcommand_has_help(name, capsys):
    with pytest.raises(SystemExit) as exc:
        main([name, "--help"])
    assert exc.value.code == 0
    assert "usage: egodepth" in capsys.readouterr().out


def _options(parser, name="egodepth"):
    """(command, action) for every option of every (sub)command."""
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _options(sub, f"{name} {sub_name}")
        elif action.option_strings and action.dest != "help":
            yield name, action, parser


def test_every_option_help_names_its_default():
    from egodepth.cli import build_parser

    for name, action, parser in _options(build_parser()):
        if action.nargs == 0 or action.default in (None, []):
            continue  # flags, and options whose absence means 'not given'
        text = parser._get_formatter()._expand_help(action)
        shown = action.default if not isinstance(action.default, list) else action.default[0]
        assert "default" in text or f"({shown}" in text, (name, action.option_strings, text)


@pytest.mark.parametrize("argv,dest,expected", [
    (["eval-pose", "--sequences", "09", "10"], "sequences", ["09", "10"]),
    (["eval-pose", "--sequences", "09,10"], "sequences", ["09", "10"]),
    (["eval-pose", "--sequences", "09,", "10"], "sequences", ["09", "10"]),
    (["reproduce", "--seeds", "0,1", "2"], "seeds", [0, 1, 2]),
    (["reproduce", "--variants", "bf,attention"], "variants", ["bf", "attention"]),
])
def test_space_and_comma_separated_lists_read_the_same(argv, dest, expected):
    from egodepth.cli import build_parser

    extra = ["--checkpoint", "c", "--kitti-odometry", "k", "--out", "o"] \
        if argv[0] == "eval-pose" else []
    args = build_parser().parse_args([argv[0], *extra, *argv[1:]])
    assert getattr(args, dest) == expected


def test_a_comma_list_naming_an_entry_twice_is_refused(capsys):
    assert main(["reproduce", "--out", "o", "--seeds", "1,1"]) == 2
    assert "--seeds 1 1: names an entry twice" in capsys.readouterr().err


def test_a_bad_item_in_a_list_is_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--out", "o", "--seeds", "0,x"])
    assert exc.value.code == 2
    assert "--seeds: expected comma- or space-separated values, got '0,x'" in \
        capsys.readouterr().err
