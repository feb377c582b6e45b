import pytest
import torch

from egodepth.geometry import (
    backproject,
    crop_intrinsics,
    inverse_warp,
    pose_vec_to_mat,
    project,
    rotate_views,
    scale_intrinsics,
)


def kitti_like_K(b=1, w=64.0, h=20.0, dtype=torch.float32):
    K = torch.tensor(
        [[0.58 * w, 0, w / 2 - 0.5], [0, 1.92 * h, h / 2 - 0.5], [0, 0, 1]], dtype=dtype
    )
    return K.expand(b, 3, 3).clone()


def translation(tx=0.0, ty=0.0, tz=0.0, b=1, dtype=torch.float32):
    T = torch.eye(4, dtype=dtype).repeat(b, 1, 1)
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = tx, ty, tz
    return T


def test_identity_pose_warps_image_onto_itself():
    g = torch.Generator().manual_seed(0)
    img = torch.rand(2, 3, 20, 64, generator=g)
    depth = 1 + 10 * torch.rand(2, 1, 20, 64, generator=g)
    warped, valid = inverse_warp(img, depth, translation(b=2), kitti_like_K(2))
    assert valid.all()
    torch.testing.assert_close(warped, img, atol=1e-5, rtol=0)


def test_lateral_translation_over_plane_shifts_by_analytic_disparity():
    """Fronto-parallel plane at depth Z; the source camera sits tx to the right of the target
    (X_src = X_tgt - tx, so T_src_from_tgt has translation -tx). A target pixel u lands at
    u - fx * tx / Z in the source."""
    h, w, Z, tx = 8, 64, 10.0, 0.5
    K = kitti_like_K(1, w, h)
    fx = K[0, 0, 0].item()
    shift = fx * tx / Z  # pixels
    cols = torch.arange(w, dtype=torch.float32)
    src = (cols * 0.1).sin().expand(
        1, 1, h, w
    ).contiguous() + 2.0  # smooth, so bilinear is near exact
    warped, valid = inverse_warp(src, torch.full((1, 1, h, w), Z), translation(-tx), K)
    expected = ((cols - shift) * 0.1).sin() + 2.0
    inside = cols - shift >= 0
    assert torch.equal(valid[0, 0, 0].bool(), inside)
    torch.testing.assert_close(warped[0, 0, 0][inside], expected[inside], atol=2e-3, rtol=0)


def test_forward_motion_keeps_principal_point_fixed():
    """Moving along the optical axis: the pixel at the principal point does not move."""
    h, w = 21, 65
    K = kitti_like_K(1, w, h)
    K[0, 0, 2], K[0, 1, 2] = 32.0, 10.0
    points = backproject(torch.full((1, 1, h, w), 5.0), K)
    T = translation(tz=-1.0)
    uv, _ = project(T[:, :3, :3] @ points + T[:, :3, 3:4], K)
    centre = 10 * w + 32
    torch.testing.assert_close(uv[0, :, centre], torch.tensor([32.0, 10.0]))


def test_backproject_then_project_round_trips_pixels():
    K = kitti_like_K(2)
    depth = 1 + torch.rand(2, 1, 20, 64)
    uv, z = project(backproject(depth, K), K)
    v, u = torch.meshgrid(torch.arange(20.0), torch.arange(64.0), indexing="ij")
    torch.testing.assert_close(uv[0, 0], u.reshape(-1), atol=1e-4, rtol=0)
    torch.testing.assert_close(uv[1, 1], v.reshape(-1), atol=1e-4, rtol=0)
    torch.testing.assert_close(z, depth.reshape(2, 1, -1))


def test_points_behind_the_camera_are_invalid():
    depth = torch.full((1, 1, 20, 64), 2.0)
    _, valid = inverse_warp(torch.rand(1, 3, 20, 64), depth, translation(tz=-5.0), kitti_like_K())
    assert not valid.any()


def test_warp_gradcheck_float64():
    g = torch.Generator().manual_seed(3)
    img = torch.rand(1, 1, 5, 7, generator=g, dtype=torch.float64, requires_grad=True)
    depth = (2 + torch.rand(1, 1, 5, 7, generator=g, dtype=torch.float64)).requires_grad_()
    vec = (0.01 * torch.randn(1, 6, generator=g, dtype=torch.float64)).requires_grad_()
    K = kitti_like_K(1, 7.0, 5.0, dtype=torch.float64)

    def f(img, depth, vec):
        return inverse_warp(img, depth, pose_vec_to_mat(vec), K)[0]

    assert torch.autograd.gradcheck(f, (img, depth, vec), eps=1e-6, atol=1e-5)


def test_intrinsics_scale_and_crop_keep_rays():
    """The ray through a scene point must not change under resize or crop."""
    K = kitti_like_K(1, 1242.0, 375.0, dtype=torch.float64)
    X = torch.tensor([[[1.3], [-0.4], [7.0]]], dtype=torch.float64)
    uv, _ = project(X, K)
    sx, sy = 416 / 1242, 128 / 375
    uv_s, _ = project(X, scale_intrinsics(K, sx, sy))
    # pixel centres at integers: u' + 0.5 = (u + 0.5) * s
    torch.testing.assert_close(uv_s[0, 0], (uv[0, 0] + 0.5) * sx - 0.5)
    torch.testing.assert_close(uv_s[0, 1], (uv[0, 1] + 0.5) * sy - 0.5)
    uv_c, _ = project(X, crop_intrinsics(K, 10, 20))
    torch.testing.assert_close(uv_c[0], uv[0] - torch.tensor([[10.0], [20.0]], dtype=torch.float64))


def test_shape_errors_name_the_argument():
    img, depth, K = torch.rand(1, 3, 8, 8), torch.ones(1, 1, 8, 8), kitti_like_K()
    with pytest.raises(ValueError, match="tgt_depth"):
        inverse_warp(img, torch.ones(1, 8, 8), translation(), K)
    with pytest.raises(ValueError, match="T_src_from_tgt"):
        inverse_warp(img, depth, torch.eye(4), K)
    with pytest.raises(ValueError, match="K"):
        inverse_warp(img, depth, translation(), torch.eye(3))


def _ramp(h=20, w=64):
    """An image linear in u and v: bilinear sampling reproduces it exactly inside."""
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32),
                          torch.arange(w, dtype=torch.float32), indexing="ij")
    return torch.stack([0.01 * u, 0.02 * v, 0.01 * u + 0.005 * v])[None]


def test_rotated_view_is_the_homography_of_the_turned_camera():
    K = kitti_like_K()
    R = pose_vec_to_mat(torch.tensor([[0.0, 0, 0, 0.01, 0.03, -0.02]]))[:, :3, :3]
    img = _ramp()
    turned = rotate_views(img, R, K)
    # where each new pixel's ray came from in the old camera: X_old = R^T X_new
    h, w = img.shape[-2:]
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32),
                          torch.arange(w, dtype=torch.float32), indexing="ij")
    rays = torch.linalg.inv(K[0]) @ torch.stack([u, v, torch.ones_like(u)]).reshape(3, -1)
    old = K[0] @ (R[0].T @ rays)
    uo, vo = (old[0] / old[2]).reshape(h, w), (old[1] / old[2]).reshape(h, w)
    inside = (uo > 0) & (uo < w - 1) & (vo > 0) & (vo < h - 1)
    assert inside.float().mean() > 0.6
    expected = torch.stack([0.01 * uo, 0.02 * vo, 0.01 * uo + 0.005 * vo])
    torch.testing.assert_close(turned[0][:, inside], expected[:, inside], atol=1e-4, rtol=0)
    # turning back recovers the view where both warps stayed inside
    back = rotate_views(turned, R.transpose(-1, -2), K)
    assert (back - img)[..., 4:-4, 6:-6].abs().max() < 1e-4
    torch.testing.assert_close(rotate_views(img, torch.eye(3)[None], K), img)
    with pytest.raises(ValueError, match="R: expected"):
        rotate_views(img, R[0], K)
