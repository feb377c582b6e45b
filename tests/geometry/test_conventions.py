"""Pins the frame convention of egodepth.geometry with a hand-built pose."""

import torch

from egodepth.geometry import inverse_warp, se3_inverse


def test_T_src_from_tgt_maps_target_points_into_source_frame():
    """The source camera is 1 m ahead of the target camera (it drove forward).

    A point 10 m ahead of the target camera is 9 m ahead of the source camera, so
    T_src_from_tgt has translation (0, 0, -1) and the world-pose form is
    T_src_from_tgt = inv(T_world_from_src) @ T_world_from_tgt.
    """
    T_world_from_tgt = torch.eye(4, dtype=torch.float64)
    T_world_from_src = torch.eye(4, dtype=torch.float64)
    T_world_from_src[2, 3] = 1.0
    T_src_from_tgt = se3_inverse(T_world_from_src) @ T_world_from_tgt
    X_tgt = torch.tensor([0.0, 0.0, 10.0, 1.0], dtype=torch.float64)
    torch.testing.assert_close(
        T_src_from_tgt @ X_tgt, torch.tensor([0.0, 0.0, 9.0, 1.0], dtype=torch.float64)
    )


def test_warp_samples_the_source_where_the_point_appears():
    """A bright column at u=40 in the source; the target sees the same wall (depth 10 m) from
    a camera 1 m to the left of the source (x right), so in the target the column appears at
    u = 40 + fx * 1 / 10 = 45 and the warp must bring it there."""
    h, w, fx = 4, 64, 50.0
    K = torch.tensor([[[fx, 0, 31.5], [0, fx, 1.5], [0, 0, 1]]])
    src = torch.zeros(1, 1, h, w)
    src[..., 40] = 1.0
    T_src_from_tgt = torch.eye(4).unsqueeze(0)
    T_src_from_tgt[0, 0, 3] = -1.0  # X_src = X_tgt - 1: the target camera is 1 m left
    warped, _ = inverse_warp(src, torch.full((1, 1, h, w), 10.0), T_src_from_tgt, K)
    assert warped[0, 0, 0].argmax().item() == 45
