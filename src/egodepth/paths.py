"""The output folder a command writes into."""

from __future__ import annotations

from pathlib import Path

from egodepth.errors import InputError


def output_dir(path: str | Path, option: str = "--out") -> Path:
    """Create `path` (and its parents) as an output folder, or raise InputError naming it.

    Called before any work, so an --out that is an existing file (or under one, or not
    writable) is one line and exit 2 instead of a FileExistsError traceback (issue #12),
    and the file is left as it was.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{option} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a parent is a file, no permission, read-only file system
        reason = exc.strerror or type(exc).__name__
        raise InputError(f"{option} {path}: cannot create the folder ({reason})") from None
    return path
