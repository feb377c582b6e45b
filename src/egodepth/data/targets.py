"""The end of every prepare run: the targets split into train.txt and val.txt
(SfMLearner's frame-level split) and the summary.json that reports the run.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from egodepth import atomic
from egodepth.data.prepare_checks import _check_prepared, _held_out
from egodepth.data.sequences import SequenceResult, _Job
from egodepth.errors import InputError

SNIPPET_RADIUS = 2  # train.txt lists targets with 2 neighbours each side (5-frame snippets)


@dataclass
class PrepareSummary:
    """The result of a prepare run, also written to `<out>/summary.json`."""

    dataset: str
    out: str
    size: tuple[int, int]
    sequences: list[SequenceResult]
    excluded: list[dict[str, str]]  # {"name", "reason"}: left out on purpose (test scenes)
    train: int = 0
    val: int = 0
    static_targets_excluded: int = 0
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # which split lists were used, and why

    @property
    def prepared(self) -> list[SequenceResult]:
        return [s for s in self.sequences if s.status != "skipped"]

    @property
    def skipped(self) -> list[SequenceResult]:
        return [s for s in self.sequences if s.status == "skipped"]

    def to_dict(self) -> dict:
        return asdict(self)


def _split(
    jobs: list[_Job], results: list[SequenceResult], *, val_fraction: float,
    val_sequences: Sequence[str], seed: int,
) -> tuple[list[str], list[str], int]:
    """(train lines, val lines, static targets left out): SfMLearner's frame-level split."""
    rng = np.random.RandomState(seed)
    train, val = [], []
    static_excluded = 0
    for job, res in sorted(zip(jobs, results, strict=True), key=lambda jr: jr[0].name):
        if res.status == "skipped":
            continue
        whole_val = any(_held_out(job.name, v) for v in val_sequences)
        for t in range(SNIPPET_RADIUS, res.frames - SNIPPET_RADIUS):
            if t in job.static:
                static_excluded += 1
                continue
            # One draw per target whatever the outcome, so holding out a sequence does not
            # reshuffle the split of the others.
            to_val = rng.rand() < val_fraction
            (val if whole_val or to_val else train).append(f"{job.name} {t}")
    return train, val, static_excluded


def _finish(
    dataset: str,
    source: Path,
    out: Path,
    size: tuple[int, int],
    jobs: list[_Job],
    results: list[SequenceResult],
    excluded: list[dict[str, str]],
    warnings: list[str],
    *,
    val_fraction: float,
    val_sequences: Sequence[str],
    seed: int,
    notes: Sequence[str] = (),
) -> PrepareSummary:
    """Targets -> train.txt / val.txt, summary.json; InputError (and none of the three
    written) when nothing was prepared or no target is left to train on."""
    _check_prepared(source, results, excluded, warnings)
    train, val, static_excluded = _split(jobs, results, val_fraction=val_fraction,
                                         val_sequences=val_sequences, seed=seed)
    if not train:
        raise InputError(
            f"{out / 'train.txt'}: would be empty ({len(val)} targets all in val.txt); "
            "expected a smaller --val-fraction or fewer --val-sequences"
        )
    summary = PrepareSummary(
        dataset=dataset,
        out=str(out),
        size=size,
        sequences=results,
        excluded=excluded,
        train=len(train),
        val=len(val),
        static_targets_excluded=static_excluded,
        warnings=warnings + [f"{r.name}: {w}" for r in results for w in r.warnings],
        notes=list(notes),
    )
    atomic.write_text(out / "train.txt", "".join(line + "\n" for line in train))
    atomic.write_text(out / "val.txt", "".join(line + "\n" for line in val))
    atomic.write_text(out / "summary.json", json.dumps(summary.to_dict(), indent=2) + "\n")
    return summary
