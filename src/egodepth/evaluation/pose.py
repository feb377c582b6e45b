"""Ego-motion on KITTI odometry (paper Table 2) by SfMLearner's protocol, plus full trajectories.

Snippets (SfMLearner `test_kitti_pose.py`): every frame t with t-2 >= 0 and t+2 < N is the
middle of the 5-frame snippet t-2..t+2, so a sequence of N frames has N-4 snippets (1587
for 09, 1197 for 10). Poses of a snippet are expressed in its first frame: the pose of
frame k is T_first_from_k. Ground truth: inv(G_first) @ G_k, G = T_world_from_cam from
`poses/NN.txt`.

From the network: PoseNet predicts T_src_from_tgt = T_k_from_mid for each source k around
the middle frame, hence

    T_first_from_k = T_first_from_mid @ T_mid_from_k = T_first_from_mid @ inv(T_k_from_mid),

exactly SfMLearner's `dump_pose_seq_TUM` (first_pose @ inv(this_pose), target = identity).
A model trained on 3-frame snippets predicts only T_{t-1 from t} and T_{t+1 from t}; the
outer poses of the 5-frame snippet are chained from the neighbours' predictions:
T_{t-2 from t} = T_{t-2 from t-1} @ T_{t-1 from t}, T_{t+2 from t} = T_{t+2 from t+1} @
T_{t+1 from t} (see `snippets_from_middle_poses`).

Snippet ATE (SfMLearner `kitti_eval/pose_evaluation_utils.compute_ate`): translations
only, first frames made to coincide, scale = sum(gt * pred) / sum(pred^2), ATE =
sqrt(sum ||scale * pred - gt||^2) / n with n = 5 frames (the identity first frame
included), mean and population std over snippets. That value is reported as "snippet ATE
(SfMLearner protocol)"; beside it the true RMSE, sqrt(mean ||.||^2) over the n-1 frames
that are not the identity by construction.

Full trajectory: relative poses of consecutive frames, each taken from the snippet centred
on its first frame (`relative_from_snippets`), chained into T_world_from_cam with the first
frame as world (chaining only from the snippets makes a checkpoint run and a re-scoring of
its snippet files agree); Sim(3) (Umeyama, scale corrected) alignment, ATE and RPE with
evo; KITTI's t_err (%) and r_err (deg/100 m) over 100..800 m subsequences. evo has no KITTI
segment metric, so `kitti_odometry_errors` is the devkit's `calcSequenceErrors` by hand
(first frames every 10, lengths 100..800 m of GT path length).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from egodepth.errors import InputError

SNIPPET_LENGTH = 5
KITTI_LENGTHS = (100, 200, 300, 400, 500, 600, 700, 800)
KITTI_STEP = 10


def snippet_starts(n_frames: int, snippet_length: int = SNIPPET_LENGTH) -> list[int]:
    """First frames of all snippets of a sequence of n_frames: 0 .. n - snippet_length."""
    if snippet_length < 2:
        raise ValueError(f"snippet_length: expected >= 2, got {snippet_length}")
    return list(range(max(n_frames - snippet_length + 1, 0)))


def gt_snippet(poses: np.ndarray, first: int, length: int = SNIPPET_LENGTH) -> np.ndarray:
    """poses [N,4,4] T_world_from_cam -> [length,4,4] T_first_from_k = inv(G_first) @ G_k."""
    G = np.asarray(poses, dtype=np.float64)[first : first + length]
    if len(G) != length:
        raise ValueError(f"first: snippet {first}..{first + length - 1} runs past the poses")
    return np.linalg.inv(G[0])[None] @ G


def compute_snippet_ate(gt_xyz: np.ndarray, pred_xyz: np.ndarray) -> tuple[float, float]:
    """(SfMLearner snippet ATE, true RMSE) of one snippet. gt_xyz, pred_xyz: [n,3].

    ATE = sqrt(sum ||s*pred - gt||^2) / n, s = sum(gt*pred)/sum(pred^2) after making the
    first positions coincide (SfMLearner's compute_ate, verbatim). RMSE = sqrt(sum/(n-1)):
    the first frame is the identity in both and carries no error.
    """
    gt = np.asarray(gt_xyz, dtype=np.float64)
    pred = np.asarray(pred_xyz, dtype=np.float64)
    if gt.ndim != 2 or gt.shape[1] != 3 or gt.shape != pred.shape:
        raise ValueError(f"gt_xyz, pred_xyz: expected two [n,3], got {gt.shape}, {pred.shape}")
    pred = pred + (gt[0] - pred[0])[None]
    denom = np.sum(pred**2)
    scale = np.sum(gt * pred) / denom if denom > 0 else 0.0
    sq = np.sum((pred * scale - gt) ** 2)
    n = gt.shape[0]
    return float(np.sqrt(sq) / n), float(np.sqrt(sq / max(n - 1, 1)))


def snippets_from_middle_poses(
    middle: Mapping[int, Mapping[int, np.ndarray]],
    n_frames: int,
    length: int = SNIPPET_LENGTH,
) -> dict[int, np.ndarray]:
    """Network predictions -> snippets in SfMLearner's convention.

    middle: frame t -> {offset o: T_{t+o from t} [4,4]} as PoseNet predicts them
    (T_src_from_tgt), with o in {-1, +1} (3-frame model) or {-2, -1, +1, +2} (5-frame).
    Returns first frame -> [length,4,4] T_first_from_k. Offsets the model lacks are
    chained from neighbouring middles: T_{t+2 from t} = T_{t+2 from t+1} @ T_{t+1 from t}.
    """
    half = length // 2
    out: dict[int, np.ndarray] = {}
    for first in snippet_starts(n_frames, length):
        mid = first + half
        rel = {0: np.eye(4)}  # offset -> T_{mid+o from mid}
        for o in range(1, half + 1):
            for sgn in (-1, 1):
                rel[sgn * o] = _chain(middle, mid, sgn * o)
        T_first_from_mid = rel[-half]
        out[first] = np.stack(
            [T_first_from_mid @ np.linalg.inv(rel[k - half]) for k in range(length)]
        )
    return out


def _chain(middle: Mapping[int, Mapping[int, np.ndarray]], t: int, o: int) -> np.ndarray:
    """T_{t+o from t}: the direct prediction if there is one, else chained one step at a time."""
    preds = middle.get(t)
    if preds is not None and o in preds:
        return np.asarray(preds[o], dtype=np.float64)
    step = 1 if o > 0 else -1
    if o == step:
        raise ValueError(f"middle: no prediction T_{{{t + o} from {t}}}")
    # T_{t+o from t} = T_{t+o from t+step} @ T_{t+step from t}
    return _chain(middle, t + step, o - step) @ _chain(middle, t, step)


# How the full trajectory is chained, for metrics.json and table.md.
CHAINING = (
    "pair (t, t+1) from the 5-frame snippet centred on t (the first/last snippet at the "
    "ends), i.e. PoseNet's own target -> next source pose; the same for --checkpoint and "
    "--predictions"
)


def relative_from_snippets(
    snippets: Mapping[int, np.ndarray], n_frames: int, length: int = SNIPPET_LENGTH
) -> np.ndarray:
    """Consecutive relative poses [n_frames-1,4,4] T_{t from t+1} from snippets.

    snippets: first frame -> [length,4,4] T_first_from_k. The pair (t, t+1) comes from the
    snippet centred on t (clamped to the first and last snippet at the ends, as in
    `inference.chain_snippet_poses`): its middle frame is PoseNet's target, so the pair is
    the network's own prediction rather than a product through a third frame. The snippets
    are all a checkpoint run writes, so chaining only from them makes re-scoring those files
    with --predictions give the same trajectory.
    """
    if n_frames < length:
        raise ValueError(f"n_frames: expected >= {length}, got {n_frames}")
    rel = np.zeros((n_frames - 1, 4, 4))
    for t in range(n_frames - 1):
        first = min(max(t - length // 2, 0), n_frames - length)
        if first not in snippets:
            raise ValueError(f"snippets: no snippet starting at frame {first}")
        P = np.asarray(snippets[first], dtype=np.float64)
        i = t - first
        rel[t] = np.linalg.inv(P[i]) @ P[i + 1]
    return rel


def chain_relative(rel: np.ndarray) -> np.ndarray:
    """rel [N-1,4,4] T_{t from t+1} -> [N,4,4] T_world_from_t with frame 0 as world."""
    out = [np.eye(4)]
    for T in rel:
        out.append(out[-1] @ T)
    return np.stack(out)


def trajectory_from_snippets(snippets: Mapping[int, np.ndarray], n_frames: int) -> np.ndarray:
    """[n_frames,4,4] T_world_from_t, frame 0 = identity, chained as CHAINING says."""
    return chain_relative(relative_from_snippets(snippets, n_frames))


@dataclass
class SnippetResult:
    """Snippet ATE of a sequence (SfMLearner protocol) and the true RMSE beside it."""

    sequence: str
    n_snippets: int
    ate_mean: float
    ate_std: float  # population std (np.std), as SfMLearner's eval_pose.py
    rmse_mean: float
    rmse_std: float
    per_snippet: list[dict] = field(default_factory=list)


def evaluate_snippets(
    gt_poses: np.ndarray, pred_snippets: Mapping[int, np.ndarray], sequence: str = ""
) -> SnippetResult:
    """gt_poses: [N,4,4] T_world_from_cam; pred_snippets: first -> [5,4,4] T_first_from_k
    (or [5,3] positions). Every snippet of the sequence must be predicted."""
    n = len(gt_poses)
    starts = snippet_starts(n)
    missing = [s for s in starts if s not in pred_snippets]
    if missing:
        raise InputError(
            f"predictions for sequence {sequence}: {len(missing)} of {len(starts)} snippets "
            f"missing (first: {missing[0]:06d})"
        )
    extra = sorted(set(pred_snippets) - set(starts))
    if extra:  # a snippet past the sequence's end indexed past its poses (a traceback)
        raise InputError(
            f"predictions for sequence {sequence}: snippet {extra[0]:06d} starts past the "
            f"last of its {n} frames' {len(starts)} snippets (expected {starts[0]:06d} to "
            f"{starts[-1]:06d})"
        )
    rows = []
    for s in starts:
        P = np.asarray(pred_snippets[s], dtype=np.float64)
        pred_xyz = P[:, :3, 3] if P.ndim == 3 else P
        gt_xyz = gt_snippet(gt_poses, s)[:, :3, 3]
        ate, rmse = compute_snippet_ate(gt_xyz, pred_xyz)
        rows.append({"first_frame": s, "ate": ate, "rmse": rmse})
    ates = np.array([r["ate"] for r in rows])
    rmses = np.array([r["rmse"] for r in rows])
    return SnippetResult(
        sequence, len(rows), float(ates.mean()), float(ates.std()), float(rmses.mean()),
        float(rmses.std()), rows,
    )


def write_snippets(out_dir: str | Path, snippets: Mapping[int, np.ndarray], times: np.ndarray):
    """SfMLearner's files: `%06d.txt` per snippet (its first frame), lines
    `timestamp tx ty tz qx qy qz qw` of T_first_from_k, times from times.txt.

    Numbers are written in Python's shortest round-trip form (repr), not SfMLearner's %f:
    6 decimals moved the re-scored full trajectory (ATE 0.685 -> 1.068 on seq 00, #12).
    """
    from scipy.spatial.transform import Rotation

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for first, P in snippets.items():
        q = Rotation.from_matrix(P[:, :3, :3]).as_quat()  # x, y, z, w
        lines = [
            " ".join(repr(float(v)) for v in (times[first + k], *P[k, :3, 3], *q[k]))
            for k in range(len(P))
        ]
        (out_dir / f"{first:06d}.txt").write_text("\n".join(lines) + "\n")


def read_snippets(pred_dir: str | Path, length: int = SNIPPET_LENGTH) -> dict[int, np.ndarray]:
    """A folder of SfMLearner snippet files -> first frame -> [length,4,4] T_first_from_k."""
    pred_dir = Path(pred_dir)
    if not pred_dir.is_dir():
        raise InputError(f"{pred_dir}: predictions folder not found")
    out = {
        int(f.stem): read_snippet_file(f, length)
        for f in sorted(pred_dir.glob("*.txt")) if f.stem.isdigit()
    }
    if not out:
        raise InputError(f"{pred_dir}: no %06d.txt snippet files")
    return out


def read_snippet_file(path: Path, length: int = SNIPPET_LENGTH) -> np.ndarray:
    """One snippet file -> [length,4,4] T_first_from_k; InputError naming the file unless it
    holds exactly `length` lines of 8 finite numbers with a non-zero quaternion (a NaN
    used to come out as an ATE of "nan ± nan" with exit 0, #12)."""
    from scipy.spatial.transform import Rotation

    expected = f"expected {length} lines 'timestamp tx ty tz qx qy qz qw'"
    try:
        rows = [line.split() for line in path.read_text().splitlines() if line.strip()]
        data = np.array(rows, dtype=np.float64)
    except (UnicodeDecodeError, ValueError):  # binary, words, ragged lines
        raise InputError(f"{path}: {expected}") from None
    except OSError as exc:  # a folder of that name, no permission
        raise InputError(f"{path}: not a readable snippet file ({exc.strerror}); "
                         f"{expected}") from None
    if data.ndim != 2 or data.shape[1] != 8:
        raise InputError(f"{path}: {expected}")
    if len(data) != length:
        raise InputError(f"{path}: {expected}, got {len(data)}")
    bad = np.flatnonzero(~np.isfinite(data).all(axis=1))
    if bad.size:
        raise InputError(f"{path}:{bad[0] + 1}: non-finite number; {expected} of finite values")
    # SfMLearner's files carry 6 decimals, so a norm below 1e-6 is a zero quaternion
    bad = np.flatnonzero(np.linalg.norm(data[:, 4:8], axis=1) < 1e-6)
    if bad.size:
        raise InputError(f"{path}:{bad[0] + 1}: zero quaternion; expected a rotation")
    P = np.tile(np.eye(4), (length, 1, 1))
    P[:, :3, :3] = Rotation.from_quat(data[:, 4:8]).as_matrix()
    P[:, :3, 3] = data[:, 1:4]
    return P


def check_gt_poses(poses: np.ndarray, path: Path) -> None:
    """InputError naming the pose file if a GT pose is not finite (evo raised on NaN)."""
    bad = np.flatnonzero(~np.isfinite(poses).all(axis=(1, 2)))
    if bad.size:
        raise InputError(
            f"{path}: pose {bad[0]} (0-based) is not finite; expected 12 finite numbers a line"
        )


def kitti_odometry_errors(
    gt: np.ndarray, pred: np.ndarray, lengths=KITTI_LENGTHS, step: int = KITTI_STEP
) -> dict[str, float]:
    """KITTI devkit `calcSequenceErrors`: t_err (%) and r_err (deg/100 m).

    gt, pred: [N,4,4] T_world_from_cam (pred already aligned/scaled as wanted). For every
    first frame (every `step`) and length L: last = first frame whose GT path distance
    exceeds dist[first] + L; error = inv(inv(P_f) P_l) @ (inv(G_f) G_l); t_err =
    ||t(error)|| / L, r_err = angle(error) / L; both averaged over all segments.
    """
    gt = np.asarray(gt, dtype=np.float64)
    pred = np.asarray(pred, dtype=np.float64)
    if gt.ndim != 3 or gt.shape[1:] != (4, 4) or gt.shape != pred.shape:
        raise ValueError(f"gt, pred: expected two [N,4,4], got {gt.shape}, {pred.shape}")
    steps = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)
    dist = np.concatenate([[0.0], np.cumsum(steps)])
    t_errs, r_errs = [], []
    for first in range(0, len(gt), step):
        for L in lengths:
            beyond = np.nonzero(dist[first:] > dist[first] + L)[0]
            if beyond.size == 0:
                continue
            last = first + int(beyond[0])
            d_gt = np.linalg.inv(gt[first]) @ gt[last]
            d_pred = np.linalg.inv(pred[first]) @ pred[last]
            err = np.linalg.inv(d_pred) @ d_gt
            d = 0.5 * (np.trace(err[:3, :3]) - 1.0)
            r_errs.append(np.arccos(np.clip(d, -1.0, 1.0)) / L)
            t_errs.append(np.linalg.norm(err[:3, 3]) / L)
    if not t_errs:
        return {"t_err": float("nan"), "r_err": float("nan"), "n_segments": 0}
    return {
        "t_err": float(np.mean(t_errs) * 100.0),
        "r_err": float(np.mean(r_errs) * 180.0 / np.pi * 100.0),
        "n_segments": len(t_errs),
    }


def to_evo(poses: np.ndarray, times: np.ndarray | None = None):
    """[N,4,4] -> evo PoseTrajectory3D (times default to frame indices)."""
    from evo.core.trajectory import PoseTrajectory3D

    poses = np.asarray(poses, dtype=np.float64)
    t = np.arange(len(poses), dtype=np.float64) if times is None else np.asarray(times, float)
    return PoseTrajectory3D(poses_se3=list(poses), timestamps=t)


@dataclass
class TrajectoryResult:
    """Full-trajectory metrics of one sequence after Sim(3) alignment to the GT."""

    sequence: str
    n_frames: int
    sim3_scale: float
    ate_rmse: float  # m, evo APE translation part
    ate_mean: float
    rpe_trans_rmse: float  # m per frame, evo RPE (delta 1 frame)
    rpe_rot_rmse: float  # deg per frame
    t_err: float  # %, KITTI 100..800 m
    r_err: float  # deg / 100 m
    n_segments: int


def evaluate_trajectory(
    gt: np.ndarray, pred: np.ndarray, times: np.ndarray | None = None, sequence: str = "",
    fixed_scale: float | None = None,
) -> tuple[TrajectoryResult, np.ndarray]:
    """Sim(3)-align pred [N,4,4] to gt [N,4,4] with evo (Umeyama, correct_scale=True) and
    score it. Returns the result and the aligned prediction [N,4,4]. With `fixed_scale`
    (a metric scale known without the GT, e.g. from the camera height) the translations
    are multiplied by it and the alignment is SE(3): the scale's error stays in the score.

    evo refuses predictions whose positions are collinear (a straight constant-velocity
    path) or all equal (zero motion): its Umeyama checks the covariance rank. Their
    least-squares Sim(3) fit still exists (a straight path has the same residual under every
    rotation about its own axis; a single point fits with scale 0 at the GT centroid), so
    `_umeyama_degenerate` computes it and we score that.
    """
    import copy

    from evo.core import metrics
    from evo.core.geometry import GeometryException

    gt = np.asarray(gt, dtype=np.float64)
    pred = np.asarray(pred, dtype=np.float64)
    if gt.shape != pred.shape or gt.ndim != 3:
        raise ValueError(f"gt, pred: expected two [N,4,4], got {gt.shape}, {pred.shape}")
    if fixed_scale is not None:
        pred = pred.copy()
        pred[:, :3, 3] *= fixed_scale
    ref, est = to_evo(gt, times), to_evo(pred, times)
    est_aligned = copy.deepcopy(est)
    try:
        _, _, scale = est_aligned.align(ref, correct_scale=fixed_scale is None)
    except GeometryException:
        R, t, scale = _umeyama_degenerate(pred[:, :3, 3], gt[:, :3, 3])
        if fixed_scale is not None:  # the rotation of the fit, the translation for s = 1
            scale, t = 1.0, gt[:, :3, 3].mean(0) - R @ pred[:, :3, 3].mean(0)
        aligned_np = pred.copy()
        aligned_np[:, :3, :3] = R @ pred[:, :3, :3]
        aligned_np[:, :3, 3] = scale * pred[:, :3, 3] @ R.T + t
        est_aligned = to_evo(aligned_np, times)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est_aligned))
    rpe_t = metrics.RPE(metrics.PoseRelation.translation_part, 1.0, metrics.Unit.frames)
    rpe_t.process_data((ref, est_aligned))
    rpe_r = metrics.RPE(metrics.PoseRelation.rotation_angle_deg, 1.0, metrics.Unit.frames)
    rpe_r.process_data((ref, est_aligned))
    aligned = np.stack(est_aligned.poses_se3)
    kitti = kitti_odometry_errors(gt, aligned)
    st = metrics.StatisticsType
    res = TrajectoryResult(
        sequence=sequence,
        n_frames=len(gt),
        sim3_scale=float(scale if fixed_scale is None else fixed_scale),
        ate_rmse=float(ape.get_statistic(st.rmse)),
        ate_mean=float(ape.get_statistic(st.mean)),
        rpe_trans_rmse=float(rpe_t.get_statistic(st.rmse)),
        rpe_rot_rmse=float(rpe_r.get_statistic(st.rmse)),
        t_err=kitti["t_err"],
        r_err=kitti["r_err"],
        n_segments=int(kitti["n_segments"]),
    )
    return res, aligned


def _umeyama_degenerate(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity (R [3,3], t [3], s) with y ~ s R x + t for points x, y [N,3]:
    Umeyama (1991) without a rank check. For rank-deficient x any rotation the SVD gives
    fits equally well; for x with no spread s = 0 and t is the centroid of y."""
    mx, my = x.mean(0), y.mean(0)
    xc, yc = x - mx, y - my
    var_x = (xc**2).sum() / len(x)
    if var_x < 1e-18:
        return np.eye(3), my, 0.0
    U, D, Vt = np.linalg.svd(yc.T @ xc / len(x))
    E = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        E[2, 2] = -1
    R = U @ E @ Vt
    s = float(np.trace(np.diag(D) @ E) / var_x)
    return R, my - s * R @ mx, s


def write_trajectory(path_stem: str | Path, poses: np.ndarray, times: np.ndarray | None = None):
    """Write `<stem>.kitti.txt` (KITTI, 12 numbers a line) and `<stem>.tum.txt` (TUM) via evo."""
    from evo.tools import file_interface

    path_stem = Path(path_stem)
    path_stem.parent.mkdir(parents=True, exist_ok=True)
    traj = to_evo(poses, times)
    kitti = path_stem.with_name(path_stem.name + ".kitti.txt")
    tum = path_stem.with_name(path_stem.name + ".tum.txt")
    file_interface.write_kitti_poses_file(str(kitti), traj)
    file_interface.write_tum_trajectory_file(str(tum), traj)
    return kitti, tum


def result_dict(obj) -> dict:
    return asdict(obj)
