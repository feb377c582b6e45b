import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from egodepth.evaluation import pose as P


def random_trajectory(n, seed=0, step=1.0):
    """T_world_from_cam [n,4,4]: a car-like drive, forward along z with gentle turns."""
    rng = np.random.default_rng(seed)
    poses = [np.eye(4)]
    for _ in range(n - 1):
        d = np.eye(4)
        d[:3, :3] = Rotation.from_euler("xyz", rng.normal(0, [0.01, 0.03, 0.01])).as_matrix()
        d[:3, 3] = [rng.normal(0, 0.02), rng.normal(0, 0.01), step]
        poses.append(poses[-1] @ d)
    return np.stack(poses)


def middle_from_gt(G, offsets):
    """What a perfect PoseNet predicts: T_src_from_tgt = inv(G_src) @ G_tgt."""
    n = len(G)
    h = max(abs(o) for o in offsets)
    return {
        t: {o: np.linalg.inv(G[t + o]) @ G[t] for o in offsets}
        for t in range(h, n - h)
    }


def test_snippet_count():
    assert len(P.snippet_starts(1591)) == 1587  # sequence 09
    assert len(P.snippet_starts(1201)) == 1197  # sequence 10
    assert len(P.snippet_starts(4)) == 0


@pytest.mark.parametrize("offsets", [(-2, -1, 1, 2), (-1, 1)])
def test_gt_predictions_give_zero_ate(offsets):
    G = random_trajectory(30)
    snippets = P.snippets_from_middle_poses(middle_from_gt(G, offsets), len(G))
    assert sorted(snippets) == list(range(26))
    for s, S in snippets.items():
        np.testing.assert_allclose(S, P.gt_snippet(G, s), atol=1e-9)
    res = P.evaluate_snippets(G, snippets)
    assert res.n_snippets == 26 and res.ate_mean < 1e-9 and res.rmse_mean < 1e-9


def test_snippet_ate_is_sfmlearner_formula_and_scale_invariant():
    rng = np.random.default_rng(3)
    gt = np.concatenate([[[0, 0, 0]], rng.normal(size=(4, 3))])
    assert P.compute_snippet_ate(gt, gt * 0.01) == pytest.approx((0.0, 0.0), abs=1e-12)
    pred = np.concatenate([[[0, 0, 0]], rng.normal(size=(4, 3))])
    s = np.sum(gt * pred) / np.sum(pred**2)
    sq = np.sum((s * pred - gt) ** 2)
    ate, rmse = P.compute_snippet_ate(gt, pred)
    assert ate == pytest.approx(np.sqrt(sq) / 5)
    assert rmse == pytest.approx(np.sqrt(sq / 4))
    assert P.compute_snippet_ate(gt, pred * 7.0)[0] == pytest.approx(ate)


def test_population_std():
    G = random_trajectory(12, seed=1)
    noisy = {s: P.gt_snippet(G, s).copy() for s in P.snippet_starts(12)}
    for s in noisy:
        noisy[s][2, :3, 3] += 0.1 * (s + 1)
    res = P.evaluate_snippets(G, noisy)
    ates = np.array([r["ate"] for r in res.per_snippet])
    assert res.ate_std == pytest.approx(np.std(ates)) and np.std(ates) > 0


def test_snippet_files_round_trip_exactly(tmp_path):
    G = random_trajectory(10, seed=2)
    snippets = {s: P.gt_snippet(G, s) for s in P.snippet_starts(10)}
    times = np.arange(10) * 0.1
    P.write_snippets(tmp_path, snippets, times)
    assert sorted(f.name for f in tmp_path.iterdir())[0] == "000000.txt"
    first = (tmp_path / "000003.txt").read_text().splitlines()
    assert len(first) == 5 and float(first[0].split()[0]) == times[3]
    back = P.read_snippets(tmp_path)
    for s in snippets:
        # translations exact, rotations through the quaternion to float64 rounding
        np.testing.assert_array_equal(back[s][:, :3, 3], snippets[s][:, :3, 3])
        np.testing.assert_allclose(back[s], snippets[s], rtol=0, atol=1e-15)
    assert P.evaluate_snippets(G, back).ate_mean < 1e-12


def test_full_trajectory_chaining_from_network_and_snippets():
    G = random_trajectory(25, seed=4)
    expected = np.linalg.inv(G[0])[None] @ G
    for offsets in ((-1, 1), (-2, -1, 1, 2)):
        snippets = P.snippets_from_middle_poses(middle_from_gt(G, offsets), len(G))
        np.testing.assert_allclose(P.trajectory_from_snippets(snippets, len(G)), expected,
                                   atol=1e-9)
    snippets = {s: P.gt_snippet(G, s) for s in P.snippet_starts(25)}
    np.testing.assert_allclose(P.trajectory_from_snippets(snippets, 25), expected, atol=1e-9)


def test_each_pair_comes_from_the_snippet_centred_on_it():
    """Snippets that disagree with each other: the pair (t, t+1) must be read from the
    snippet whose middle is t (the network's own prediction), clamped at the ends."""
    n = 12
    snippets = {s: random_trajectory(5, seed=20 + s) for s in P.snippet_starts(n)}
    rel = P.relative_from_snippets(snippets, n)
    for t in range(n - 1):
        first = min(max(t - 2, 0), n - 5)
        S = snippets[first]
        np.testing.assert_allclose(rel[t], np.linalg.inv(S[t - first]) @ S[t - first + 1])
    # interior pairs are the middle -> next frame of their snippet
    np.testing.assert_allclose(rel[5], np.linalg.inv(snippets[3][2]) @ snippets[3][3])


def test_trajectory_ate_zero_and_scale_invariant():
    G = random_trajectory(60, seed=5)
    res, aligned = P.evaluate_trajectory(G, G)
    assert res.ate_rmse < 1e-9 and res.rpe_trans_rmse < 1e-9
    scaled = G.copy()
    scaled[:, :3, 3] *= 0.05
    res, aligned = P.evaluate_trajectory(G, scaled)
    assert res.ate_rmse < 1e-6 and res.sim3_scale == pytest.approx(20.0)
    np.testing.assert_allclose(aligned[:, :3, 3], G[:, :3, 3], atol=1e-6)


def test_zero_motion_collapses_to_the_gt_centroid():
    """Umeyama is degenerate for a path with no extent; the Sim(3) fit is scale 0."""
    G = random_trajectory(30, seed=6)
    still = np.repeat(np.eye(4)[None], 30, 0)
    res, aligned = P.evaluate_trajectory(G, still)
    assert res.sim3_scale == 0.0
    np.testing.assert_allclose(aligned[:, :3, 3], np.repeat(G[:, :3, 3].mean(0)[None], 30, 0))
    centred = G[:, :3, 3] - G[:, :3, 3].mean(0)
    assert res.ate_rmse == pytest.approx(np.sqrt((centred**2).sum(1).mean()))


def test_straight_prediction_of_a_straight_path_aligns_exactly():
    """evo rejects collinear predictions; their Sim(3) fit is still exact for a straight GT."""
    G = np.repeat(np.eye(4)[None], 20, 0)
    G[:, :3, 3] = np.outer(np.arange(20), [0.3, 0.0, 1.0])  # straight, not along z
    line = np.repeat(np.eye(4)[None], 20, 0)
    line[:, 2, 3] = 0.1 * np.arange(20)
    res, aligned = P.evaluate_trajectory(G, line)
    assert res.ate_rmse < 1e-9
    assert res.sim3_scale == pytest.approx(np.hypot(0.3, 1.0) / 0.1)
    np.testing.assert_allclose(aligned[:, :3, 3], G[:, :3, 3], atol=1e-9)


def test_known_drift_gives_expected_kitti_errors():
    n = 1000  # straight 999 m along z, 1 m per frame
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, 2, 3] = np.arange(n)
    pred = gt.copy()
    pred[:, 2, 3] *= 1.01  # 1 % too long everywhere
    e = P.kitti_odometry_errors(gt, pred)
    # the devkit's segment ends at the first frame *beyond* L m (here L + 1 m away) but
    # divides by L: each segment's error is 1 % * (L + 1) / L
    segs = [L for L in P.KITTI_LENGTHS for f in range(0, n, 10) if f + L < n - 1]
    assert e["n_segments"] == len(segs)
    factor = np.mean([(L + 1) / L for L in segs])
    assert e["t_err"] == pytest.approx(1.0 * factor) and e["r_err"] == pytest.approx(0.0, abs=1e-9)
    # rotation drift: heading turns 0.001 rad per metre -> r_err = 0.001 rad/m
    rot = gt.copy()
    for i in range(n):
        rot[i, :3, :3] = Rotation.from_euler("y", 0.001 * i).as_matrix()
    e = P.kitti_odometry_errors(gt, rot)
    assert e["r_err"] == pytest.approx(0.001 * 180 / np.pi * 100 * factor, rel=1e-6)


def test_trajectory_files_read_by_evo(tmp_path):
    from evo.tools import file_interface

    G = random_trajectory(15, seed=6)
    kitti, tum = P.write_trajectory(tmp_path / "09_pred", G, np.arange(15) * 0.1)
    back = np.stack(file_interface.read_kitti_poses_file(str(kitti)).poses_se3)
    np.testing.assert_allclose(back, G, atol=1e-6)
    t = file_interface.read_tum_trajectory_file(str(tum))
    np.testing.assert_allclose(t.positions_xyz, G[:, :3, 3], atol=1e-6)
