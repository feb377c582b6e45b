import numpy as np
import pytest

from egodepth.evaluation import depth as D


def test_metrics_hand_computed():
    gt = np.array([1.0, 2.0, 4.0, 10.0])
    pred = np.array([1.0, 2.5, 3.0, 20.0])
    m = D.compute_depth_metrics(gt, pred)
    assert m["abs_rel"] == pytest.approx((0 + 0.5 / 2 + 1 / 4 + 10 / 10) / 4)
    assert m["sq_rel"] == pytest.approx((0 + 0.25 / 2 + 1 / 4 + 100 / 10) / 4)
    assert m["rmse"] == pytest.approx(np.sqrt((0 + 0.25 + 1 + 100) / 4))
    logs = [0, np.log(2 / 2.5), np.log(4 / 3), np.log(10 / 20)]
    assert m["rmse_log"] == pytest.approx(np.sqrt(np.mean(np.square(logs))))
    # ratios 1, 1.25, 1.333, 2: 1.25 is not < 1.25
    assert m["a1"] == pytest.approx(0.25)
    assert m["a2"] == pytest.approx(0.75)
    assert m["a3"] == pytest.approx(0.75)


def test_perfect_prediction():
    gt = np.random.default_rng(0).uniform(1, 80, 500)
    m = D.compute_depth_metrics(gt, gt.copy())
    for k in ("abs_rel", "sq_rel", "rmse", "rmse_log"):
        assert m[k] == 0.0
    assert m["a1"] == m["a2"] == m["a3"] == 1.0


def test_garg_crop_published_indices():
    assert D.garg_crop(375, 1242) == (153, 371, 44, 1197)


def test_mask_bounds_and_max_depth():
    gt = np.full((375, 1242), 50.0)
    gt[200, 100] = 1e-3  # not > 1e-3
    assert D.eval_mask(gt).sum() == (371 - 153) * (1197 - 44) - 1
    assert D.eval_mask(gt, max_depth=50.0).sum() == 0


def test_median_scaling_is_scale_invariant():
    rng = np.random.default_rng(1)
    gt = np.zeros((375, 1242))
    rows, cols = rng.integers(160, 370, 3000), rng.integers(50, 1190, 3000)
    gt[rows, cols] = rng.uniform(2, 70, 3000)
    pred = rng.uniform(0.5, 2.0, (128, 416))
    a = D.evaluate_depth_image(gt, pred).metrics
    b = D.evaluate_depth_image(gt, pred * 37.0).metrics
    for k in a:
        assert a[k] == pytest.approx(b[k], rel=1e-9)
    c = D.evaluate_depth_image(gt, pred, scaling="none").metrics
    d = D.evaluate_depth_image(gt, pred * 37.0, scaling="none").metrics
    assert c["abs_rel"] != pytest.approx(d["abs_rel"])


def test_clip_after_scaling():
    gt = np.full((40, 40), 10.0)
    pred = np.full((40, 40), 1.0)
    pred[20, 20] = 1000.0  # after scaling x10 -> 10000, clipped to 80
    g, p, ratio = D.scale_and_clip(gt, pred, D.eval_mask(gt), 80.0, "median")
    assert ratio == pytest.approx(10.0) and p.max() == 80.0


def test_resize_bilinear_matches_cv2_hand_computed():
    # cv2.resize(INTER_LINEAR): src = (dst + 0.5) * in/out - 0.5, clamped to the border.
    x = np.array([[0.0, 1.0], [2.0, 3.0]])
    w = np.array([0.0, 0.25, 0.75, 1.0])
    expected = 2.0 * w[:, None] + w[None, :]
    np.testing.assert_allclose(D.resize_bilinear(x, 4, 4), expected, atol=1e-12)
    # downsampling by 2 averages pairs (src = 0.5, 2.5)
    y = np.arange(4.0)[None].repeat(2, 0)
    np.testing.assert_allclose(D.resize_bilinear(y, 2, 2), [[0.5, 2.5], [0.5, 2.5]])
    # 3 -> 5 columns: src = (d + .5) * .6 - .5 = -.2(->0), .4, 1.0, 1.6, 2.2(->2)
    z = np.array([[0.0, 10.0, 40.0]])
    np.testing.assert_allclose(D.resize_bilinear(z, 1, 5), [[0, 4, 10, 28, 40]], atol=1e-12)


def _synthetic_scan(H=24, W=40, offset=0.27):
    """A slanted plane seen by a camera; velodyne axes x fwd, y left, z up; the camera
    sits `offset` m in front of the scanner, so proj-z = velo-x - offset."""
    K = np.array([[30.0, 0, W / 2], [0, 30.0, H / 2], [0, 0, 1]])
    P = np.concatenate([K, np.zeros((3, 1))], 1)
    T = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, -offset], [0, 0, 0, 1.0]])
    rows, cols = np.mgrid[0:H:2, 0:W:3]
    # one point per chosen pixel, projecting exactly to u = col + 1, v = row + 1
    u, v = cols.ravel() + 1.0, rows.ravel() + 1.0
    zc = 5.0 + 0.2 * rows.ravel()  # camera depth of the plane along each ray
    rays = np.linalg.inv(K) @ np.stack([u, v, np.ones_like(u)])
    cam = rays * zc
    velo = np.linalg.inv(T) @ np.concatenate([cam, np.ones((1, cam.shape[1]))])
    dense_cam_z = np.zeros((H, W))
    dense_cam_z[rows.ravel(), cols.ravel()] = zc
    far = np.linalg.inv(T) @ np.append(cam[:, 0] * 3.0, 1.0)  # same ray, 3x farther
    return velo[:3].T, P @ T, dense_cam_z, (rows.ravel(), cols.ravel()), offset, far[None, :3]


def test_velodyne_gt_equals_dense_depth_at_hit_pixels():
    velo, P, dense, (r, c), off, far = _synthetic_scan()
    H, W = dense.shape
    # points behind the scanner and a farther duplicate of pixel (0,0) must be ignored;
    # a point projecting outside the image too
    behind = velo[:5] * np.array([-1.0, 1, 1])
    outside = np.array([[10.0, -50.0, 0.0]])
    scan = np.concatenate([far, velo, behind, outside])
    gz = D.velodyne_depth_map(scan, P, (H, W), mode="proj-z")
    np.testing.assert_allclose(gz[r, c], dense[r, c], rtol=1e-6)
    assert np.count_nonzero(gz) == len(r)
    gx = D.velodyne_depth_map(scan, P, (H, W), mode="velo-x")
    np.testing.assert_allclose(gx[r, c], dense[r, c] + off, rtol=1e-6)


def test_velodyne_rounding_is_numpy_half_to_even():
    P = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]])
    # with this P, (u, v) = (x/z, y/z); velo-x = x. u = 2.5 rounds to 2 -> col 1.
    pts = np.array([[2.5, 3.5, 1.0]])
    g = D.velodyne_depth_map(pts, P, (6, 6), mode="proj-z")
    assert g[3, 1] == 1.0 and np.count_nonzero(g) == 1


def test_file_list_formats():
    frames = D.parse_file_list([
        "2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png",
        "2011_09_26/2011_09_26_drive_0002_sync 70 l",
    ])
    assert [f.frame for f in frames] == [69, 70]
    assert frames[0].drive == "2011_09_26_drive_0002_sync"
    from egodepth.errors import InputError

    with pytest.raises(InputError, match="list:1"):
        D.parse_file_list(["garbage"], "list")
