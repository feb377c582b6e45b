"""The output folder a command writes into."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

from egodepth.errors import InputError

# Folders output_dir created inside `removed_if_empty_on_failure`, innermost last; None outside.
_created: list[Path] | None = None


def output_dir(path: str | Path, option: str = "--out") -> Path:
    """Create `path` (and its parents) as an output folder, or raise InputError naming it.

    Called before any work, so an --out that is an existing file (or under one, or not
    writable) is one line and exit 2 instead of a FileExistsError traceback,
    and the file is left as it was.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{option} {path}: exists and is not a folder")
    missing = [p for p in (path, *path.parents) if not p.exists()]
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a parent is a file, no permission, read-only file system
        reason = exc.strerror or type(exc).__name__
        raise InputError(f"{option} {path}: cannot create the folder ({reason})") from None
    if _created is not None:
        _created.extend(reversed(missing))  # outermost first, so undone innermost first
    return path


@contextlib.contextmanager
def removed_if_empty_on_failure() -> Iterator[None]:
    """Undo the folders output_dir creates in this block if the block raises and they are
    still empty.

    A command checks its --out before its inputs (so a bad --out costs nothing), which
    means a refused input would otherwise leave a new, empty --out behind. Only empty
    folders this block created are removed (os.rmdir refuses anything else), so whatever
    a failed command did write stays where it is.
    """
    global _created
    outer, _created = _created, []
    try:
        yield
    except BaseException:
        for folder in reversed(_created):
            with contextlib.suppress(OSError):  # not empty, or already gone
                folder.rmdir()
        raise
    finally:
        _created = outer
