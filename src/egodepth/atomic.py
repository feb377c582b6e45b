"""Atomic file writes: a temporary file in the same folder, then os.replace.

A reader never sees half a file, and a killed writer leaves the old file whole. The temporary
name is unique per call, not `.name.tmp`: two processes that prepare or render into the same
folder at once (two training runs started side by side on one prepared world) would
otherwise write into one temporary file, and the second rename would find it gone.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path


def write_bytes(path: str | Path, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "xb") as f:  # "x": never into another writer's file
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str) -> None:
    write_bytes(path, text.encode())
