"""Reading the small text files users hand us (calibration, split lists, pose files).

`Path.read_text()` raises UnicodeDecodeError on a binary or Latin-1 file, which the CLI
would print as a traceback; here it becomes an InputError naming the file and what it
should have held (DESIGN.md: one line, exit 2).
"""

from __future__ import annotations

from pathlib import Path

from egodepth.errors import InputError


def read_text(path: str | Path, expected: str) -> str:
    """The UTF-8 text of `path`; InputError naming it and `expected` if it is not text.

    expected: what the file should hold, e.g. "a KITTI calibration file".
    """
    path = Path(path)
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(
            f"{path}: not UTF-8 text (byte {exc.start}); expected {expected}"
        ) from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder; expected {expected}") from None
    except FileNotFoundError:
        raise InputError(f"{path}: not found; expected {expected}") from None
    except OSError as exc:  # permission denied, an I/O error
        reason = exc.strerror or type(exc).__name__
        raise InputError(f"{path}: cannot be read ({reason}); expected {expected}") from None
