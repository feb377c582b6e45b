"""The progress bar that gives way to an error line (egodepth.progress)."""

from __future__ import annotations

import contextlib
import io

import pytest
from tqdm import tqdm

from egodepth.progress import cleared_on_error


def _shown(text: str) -> list[str]:
    """What a terminal shows: a carriage return overwrites its line."""
    return [s for s in (line.rsplit("\r", 1)[-1] for line in text.split("\n")) if s.strip()]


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
    assert _shown(text) == []


def test_a_finished_block_keeps_its_bar():
    shown = _shown(_run(fail_at=None))
    assert len(shown) == 1 and "3/3" in shown[0]
