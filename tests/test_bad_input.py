"""Every bad input the CLI is known to meet: exit code 2, one line naming the file or option,
nothing already written changed (issue #12), and no new empty folder left behind. The cases
live in tests/bad_input/cases_*.py, one table per group of commands; add a row there, not a
test here."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from bad_input import cases_data, cases_eval, cases_train
from bad_input.case import visible_lines

from egodepth.cli import main

CASES = [*cases_data.CASES, *cases_train.CASES, *cases_eval.CASES]


def _checksums(paths: list[Path]) -> dict[str, str]:
    out = {}
    for root in paths:
        files = sorted(p for p in Path(root).rglob("*") if p.is_file()) if Path(root).is_dir() \
            else [Path(root)]
        for f in files:
            out[str(f)] = hashlib.sha256(f.read_bytes()).hexdigest() if f.exists() else "absent"
    return out


def _folders(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if p.is_dir()}


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_exits_2_with_one_line(case, tmp_path, capsys, one_thread):
    call = case.setup(tmp_path)
    before = _checksums(call.keep)
    folders = _folders(tmp_path)
    capsys.readouterr()
    rc = main(call.argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, f"exit code {rc}, stderr: {err}"
    lines = visible_lines(err)
    assert len(lines) == 1, f"expected one line, got:\n{err}"
    assert call.names in lines[0], f"{call.names!r} not named in: {lines[0]}"
    assert "Traceback" not in err
    assert _checksums(call.keep) == before, "a file that was already written changed"
    left = [str(p) for p in _folders(tmp_path) - folders if not any(p.iterdir())]
    assert not left, f"the refused command left empty folders: {left}"
