"""The progress bar that gives way to an error line (egodepth.progress)."""

from __future__ import annotations

import contextlib
import io

import pytest
from bad_input.case import visible_lines
from tqdm import tqdm

from egodepth.progress import cleared_on_error


def _run(fail_at: int | None) -> str:
    out = io.StringIO()
    with pytest.raises(ValueError) if fail_at is not None else contextlib.nullcontext():
        with cleared_on_error(tqdm(total=3, file=out, mininterval=0)) as bar:
            for i in range(3):
                if i == fail_at:
                    raise ValueError("frame refused")
                bar.update()
    return out.getvalue()


def test_a_refused_block_leaves_nothing_on_screen():
    text = _run(fail_at=2)
    assert "2/3" in text  # the bar was drawn while it ran
    assert visible_lines(text) == []


def test_a_finished_block_keeps_its_bar():
    shown = visible_lines(_run(fail_at=None))
    assert len(shown) == 1 and "3/3" in shown[0]
