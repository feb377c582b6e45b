"""Readers for the KITTI raw layout (calibration, velodyne, oxts, timestamps, images)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from egodepth.errors import InputError


def read_calib_file(path: str | Path) -> dict[str, np.ndarray | str]:
    """Parse a KITTI calibration text file: `KEY: v1 v2 ...` lines.

    Numeric values become float64 arrays (flat); non-numeric ones (calib_time) stay str.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: calibration file not found")
    out: dict[str, np.ndarray | str] = {}
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        key, sep, value = line.partition(":")
        if not sep:
            raise InputError(f"{path}:{lineno}: expected 'KEY: values', got {line[:40]!r}")
        try:
            out[key.strip()] = np.array([float(x) for x in value.split()], dtype=np.float64)
        except ValueError:
            out[key.strip()] = value.strip()
    return out
