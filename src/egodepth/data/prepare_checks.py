"""What prepare refuses, each with its one-line InputError: bad arguments, an output folder
prepared at another size, --val-sequences that match nothing, a --size in the other
orientation than the frames, and a run that prepared no sequence.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from PIL import Image

from egodepth.data.kitti_raw import check_principal_point
from egodepth.data.sequences import SequenceResult, _Job
from egodepth.errors import InputError
from egodepth.sizes import check_orientation
from egodepth.textfile import read_text


def _check_size(size: Sequence[int]) -> tuple[int, int]:
    if len(size) != 2 or min(size) < 2:
        raise ValueError(f"size: expected (height, width) >= 2, got {size!r}")
    return int(size[0]), int(size[1])


def _held_out(name: str, v: str) -> bool:
    """Whether sequence `name` is `v` or one of its cameras (`v` a drive or sequence id)."""
    return name == v or name.startswith(v + "_")


def _check_prepared(source: Path, results: list[SequenceResult], excluded: list[dict],
                    warnings: list[str]) -> None:
    """InputError unless some sequence is usable: a run that skipped everything failed,
    whatever it wrote on the way (its half-written sequences are redone by the next run)."""
    if any(r.status != "skipped" for r in results):
        return
    if results:
        first = sorted(results, key=lambda r: r.name)[0]
        raise InputError(
            f"{source}: every sequence was skipped ({len(results)}), nothing to train on; "
            f"first, {first.name}: {first.reason}"
        )
    why = (f"all {len(excluded)} left out as {excluded[0]['reason']}s" if excluded
           else warnings[0] if warnings else "nothing found")
    raise InputError(f"{source}: no sequence to prepare ({why})")


def _prepared_sizes(out: Path) -> list[tuple[Path, tuple[int, int]]]:
    """(file, (H, W)) of what an earlier run wrote to `out`: summary.json, then each .done."""
    found = []
    for path in [out / "summary.json", *sorted(out.glob("*/.done"))]:
        try:
            h, w = json.loads(read_text(path, "JSON"))["size"]
            found.append((path, (int(h), int(w))))
        except (InputError, ValueError, KeyError, TypeError):
            continue  # absent, damaged or from before sizes were recorded: nothing to compare
    return found


def _check_output(out: Path, size: tuple[int, int]) -> None:
    """InputError when `out` holds frames of another size: finished sequences are kept as
    they are, so resuming there would mix sizes under a summary.json naming one."""
    if not out.is_dir():
        return
    for path, (h0, w0) in _prepared_sizes(out):
        if (h0, w0) != size:
            raise InputError(
                f"{out}: already prepared at {w0}x{h0} ({path.relative_to(out)}), asked for "
                f"{size[1]}x{size[0]} (WIDTHxHEIGHT); expected the same --size, another --out "
                "or the folder removed"
            )


def _check_common(out, size, val_fraction, jobs) -> tuple[Path, tuple[int, int]]:
    size = _check_size(size)
    if not 0.0 <= val_fraction <= 1.0:
        raise ValueError(f"val_fraction: expected in [0, 1], got {val_fraction!r}")
    if val_fraction == 1.0:
        raise InputError(
            "--val-fraction 1: every target would go to val.txt and leave train.txt empty "
            "(expected a fraction below 1)"
        )
    if jobs < 1:
        raise ValueError(f"jobs: expected >= 1, got {jobs!r}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder (expected the output folder)")
    _check_output(out, size)
    return out, size


def _check_val_sequences(val_sequences: Sequence[str], names: Sequence[str],
                         excluded: Sequence[str] = ()) -> None:
    """InputError for a --val-sequences entry that matches no sequence (a typo would leave
    the intended validation drive in train.txt) or for entries holding out every one."""
    if names and val_sequences and all(
        any(_held_out(n, v) for v in val_sequences) for n in names
    ):
        raise InputError(f"--val-sequences {','.join(val_sequences)}: holds out every sequence, "
                         "leaving train.txt empty (expected some left for training)")
    for v in val_sequences:
        if any(_held_out(n, v) for n in names):
            continue
        if any(_held_out(n, v) for n in excluded):
            raise InputError(f"--val-sequences {v}: is a test scene, not prepared at all "
                             "(expected a training sequence or drive)")
        known = sorted(set(names))
        shown = ", ".join(known[:4]) + (", ..." if len(known) > 4 else "")
        raise InputError(f"--val-sequences {v}: no such sequence or drive (expected one of "
                         f"{shown or 'none'})")


def _check_orientation(size: tuple[int, int], jobs: list[_Job]) -> None:
    """InputError when --size is portrait for landscape source frames (or the other way):
    the sign of a size given in the other order (see egodepth.sizes)."""
    h, w = size
    for job in jobs:
        try:
            with Image.open(job.images[0]) as img:
                src_w, src_h = img.size
        except (OSError, SyntaxError, ValueError):
            continue  # reported (and the sequence skipped) when it is prepared
        check_orientation(w, h, src_w, src_h, f"frames in {job.images[0].parent}")


def _check_principal_points(jobs: list[_Job]) -> None:
    """kitti_raw.check_principal_point for each sequence's K against its first frame."""
    for job in jobs:
        try:
            with Image.open(job.images[0]) as img:
                size = img.size
        except (OSError, SyntaxError, ValueError):
            continue  # reported (and the sequence skipped) when it is prepared
        check_principal_point(job.K, size, job.K_from or "intrinsics", job.images[0].parent)
