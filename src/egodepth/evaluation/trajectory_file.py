"""Anyone's full trajectory for `eval-pose --predictions`: KITTI odometry trajectory files,
as ORB-SLAM, DF-VO and kitti-odom-eval write them (12 numbers a line: the 3x4 row-major
T_world_from_cam of each frame, one line a frame), one file per sequence: DIR/NN.txt, or a
single FILE for a single sequence.

Scored by the protocols a checkpoint is scored by (`evaluation.pose`): the trajectory as
given, with frame 0 as world, for t_err / r_err, ATE and RPE; and the 5-frame snippets of
its relative poses, T_first_from_k = inv(T_first) @ T_k = rel_first @ ... @ rel_{k-1}, for
the snippet ATE. A folder may mix trajectory files and SfMLearner snippet folders (DIR/NN/).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from egodepth.errors import InputError
from egodepth.evaluation.pose import SNIPPET_LENGTH, gt_snippet, snippet_starts

# metrics.json's "chaining" for a sequence scored from a trajectory file
TRAJECTORY_CHAINING = ("none: the KITTI trajectory file as given, frame 0 made the world; "
                       "its snippets are inv(T_first) @ T_k of its poses")
# how far R^T R may be from I: files written with 6 decimals are ~1e-6 off
_ROTATION_TOLERANCE = 1e-2


def trajectory_file(predictions: str | Path, sequence: str, n_sequences: int) -> Path | None:
    """The KITTI trajectory file that --predictions gives for `sequence`: the file itself
    (one sequence only), or DIR/NN.txt; None where it gives SfMLearner snippet files."""
    predictions = Path(predictions)
    if predictions.is_file():
        if n_sequences != 1:
            raise InputError(
                f"{predictions}: one trajectory file scores one sequence, not {n_sequences}; "
                "pass a folder of NN.txt files (one KITTI trajectory a sequence) or one "
                "--sequences"
            )
        return predictions
    path = predictions / f"{sequence}.txt"
    return path if path.is_file() else None


def read_trajectory(path: str | Path, n_frames: int) -> np.ndarray:
    """A KITTI trajectory file -> [n_frames,4,4] T_world_from_cam; InputError naming the
    file (and line) unless it holds one finite rigid pose a frame of the sequence."""
    from egodepth.data.kitti_odometry import read_poses

    path = Path(path)
    poses = read_poses(path)
    if len(poses) != n_frames:
        raise InputError(
            f"{path}: {len(poses)} poses for a sequence of {n_frames} frames; expected a KITTI "
            "trajectory with one pose line (12 numbers, 3x4 row-major T_world_from_cam) a frame"
        )
    bad = np.flatnonzero(~np.isfinite(poses).all(axis=(1, 2)))
    if bad.size:
        raise InputError(f"{path}:{bad[0] + 1}: non-finite number; expected 12 finite numbers")
    R = poses[:, :3, :3]
    off = np.abs(R.transpose(0, 2, 1) @ R - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero((off > _ROTATION_TOLERANCE) | (np.linalg.det(R) < 0))
    if bad.size:
        raise InputError(f"{path}:{bad[0] + 1}: the left 3x3 is not a rotation; expected a "
                         "3x4 row-major [R|t] camera-to-world pose")
    return poses


def snippets_from_trajectory(
    poses: np.ndarray, length: int = SNIPPET_LENGTH
) -> dict[int, np.ndarray]:
    """poses [N,4,4] T_world_from_cam -> first frame -> [length,4,4] T_first_from_k, every
    snippet of the sequence (the snippets a checkpoint's PoseNet would be scored on)."""
    return {s: gt_snippet(poses, s, length) for s in snippet_starts(len(poses), length)}


def given_trajectory(predictions: str | Path, sequence: str, n_sequences: int,
                     n_frames: int) -> np.ndarray | None:
    """[n_frames,4,4] of the KITTI trajectory file --predictions gives for `sequence`, frame 0
    made the world (identity); None where it gives SfMLearner snippet files."""
    path = trajectory_file(predictions, sequence, n_sequences)
    if path is None:
        return None
    poses = read_trajectory(path, n_frames)
    return np.linalg.inv(poses[0])[None] @ poses


def predictions_protocol(predictions: str | Path, sequences: list[str],
                         snippet_chaining: str) -> tuple[str, dict[str, str]]:
    """(the chaining metrics.json states, sequence -> what was read for it)."""
    read, kinds = {}, set()
    for seq in sequences:
        path = trajectory_file(predictions, seq, len(sequences))
        kinds.add(path is not None)
        read[seq] = (f"KITTI trajectory file {path}" if path is not None
                     else "SfMLearner snippet files")
    if kinds == {True}:
        return TRAJECTORY_CHAINING, read
    if kinds == {False}:
        return snippet_chaining, read
    return f"snippet files: {snippet_chaining}; trajectory files: {TRAJECTORY_CHAINING}", read
