"""One bad-input case for the table in tests/test_bad_input.py.

A case's `setup(tmp_path)` builds whatever the command needs (a tiny world, a checkpoint, a
corrupt file) and returns a `Call`: the CLI arguments, the text the one-line error must
contain (normally the offending file's name or the option), and the paths whose contents must
not change (checksummed before and after the call).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Call:
    argv: list[str]
    names: str  # a substring the one-line message must contain (file name or option)
    keep: list[Path] = field(default_factory=list)  # files or folders that must not change


@dataclass
class Case:
    id: str
    setup: Callable[[Path], Call]


def visible_lines(text: str) -> list[str]:
    """The lines a terminal shows: a carriage return (a progress bar's) overwrites its line."""
    shown = (line.rsplit("\r", 1)[-1] for line in text.split("\n"))
    return [line for line in shown if line.strip()]
