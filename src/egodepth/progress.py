"""A progress bar that gives way to the error line when the work under it is refused."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from tqdm import tqdm


@contextlib.contextmanager
def cleared_on_error(bar: tqdm) -> Iterator[tqdm]:
    """Close `bar` when the block ends; if the block raises, erase it first.

    Without this a bar whose loop raises stays on screen until the exception is released,
    after the CLI has printed its one-line error, and is then drawn once more below it.
    Update such a bar by hand: one iterated over is closed (and kept) by its loop's own
    unwinding, before this block sees the error.
    """
    try:
        yield bar
    except BaseException:
        bar.leave = False  # close() then clears the line instead of keeping it
        raise
    finally:
        bar.close()
