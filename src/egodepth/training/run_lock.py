"""One training at a time in a run folder.

Two `egodepth train` into one --out both ran to exit 0, leaving one run's config.yaml beside
the other's checkpoints and two event files. The main process holds an exclusive lock on
RUN/.lock while it trains; the operating system drops it when the process ends, kill -9
included, so a stale file never blocks a later run.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from egodepth.errors import InputError

LOCK_NAME = ".lock"


@contextlib.contextmanager
def run_folder_lock(out_dir: Path) -> Iterator[None]:
    """Hold RUN/.lock for the block; InputError naming the folder if another process does.
    Without fcntl (Windows) the block runs unlocked."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - POSIX everywhere this project runs
        yield
        return
    from egodepth.paths import output_dir

    out_dir = output_dir(out_dir)  # a failed run's new, empty folder is removed again
    path = out_dir / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            raise InputError(f"{out_dir}: another egodepth train is writing this run folder "
                             f"(pid {holder}); wait for it to end or use another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        try:
            yield
        finally:
            path.unlink(missing_ok=True)  # before the unlock: a waiting run makes a new one
    finally:
        os.close(fd)
