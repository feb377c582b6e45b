"""KITTI split lists shipped with the package (plain data, copied from SfMLearner).

- test_scenes_eigen.txt: the 28 raw drives (`DATE_drive_NNNN`) of the Eigen test split,
  left out of training.
- static_frames.txt: `DATE DATE_drive_NNNN_sync NNNNNNNNNN`, frames where the car is
  (nearly) still; never used as training targets (SfMLearner drops them for cameras 02
  and 03 alike).
- test_files_eigen.txt: the 697 Eigen test images, `DATE/DRIVE/image_02/data/N.png`.

monodepth2's eigen_zhou lists are deliberately not shipped (non-commercial licence);
`egodepth prepare` makes its own seeded frame-level split instead.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from egodepth.errors import InputError
from egodepth.textfile import read_text

NAMES = ("test_scenes_eigen.txt", "static_frames.txt", "test_files_eigen.txt")


def split_path(name: str) -> Path:
    """Path of a shipped list, e.g. split_path("test_files_eigen.txt")."""
    if name not in NAMES:
        raise ValueError(f"name: expected one of {NAMES}, got {name!r}")
    return Path(str(resources.files(__name__).joinpath(name)))


def _lines(path: str | Path) -> list[str]:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: split list not found")
    text = read_text(path, "a split list (one entry a line)")
    return [line.strip() for line in text.splitlines() if line.strip()]


def read_test_scenes(path: str | Path | None = None) -> set[str]:
    """Drive names `DATE_drive_NNNN` (no `_sync`); the shipped Eigen list by default.

    A line may also carry the `_sync` suffix; it is stripped.
    """
    out = set()
    for line in _lines(path or split_path("test_scenes_eigen.txt")):
        out.add(line.split()[0].removesuffix("_sync"))
    return out


def read_static_frames(path: str | Path | None = None) -> set[tuple[str, int]]:
    """(drive `DATE_drive_NNNN_sync`, frame id) pairs; the shipped SfMLearner list by default.

    Lines are `DATE DRIVE FRAME` (SfMLearner) or `DRIVE FRAME`.
    """
    path = path or split_path("static_frames.txt")
    out = set()
    for lineno, line in enumerate(_lines(path), 1):
        parts = line.split()
        try:
            drive, frame = parts[-2], int(parts[-1])
        except (IndexError, ValueError):
            raise InputError(
                f"{path}:{lineno}: expected 'DATE DRIVE FRAME', got {line[:60]!r}"
            ) from None
        if not drive.endswith("_sync"):
            drive += "_sync"
        out.add((drive, frame))
    return out


def read_test_files(path: str | Path | None = None) -> list[str]:
    """Eigen test image paths relative to the KITTI raw root, in the list's order."""
    return _lines(path or split_path("test_files_eigen.txt"))
