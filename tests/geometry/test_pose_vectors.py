import math

import pytest
import torch

from egodepth.geometry import POSE_DIMS, compose, mat_to_pose_vec, pose_vec_to_mat, se3_inverse
from egodepth.geometry.pose import euler_to_matrix

ROTATIONS = sorted(POSE_DIMS)


def random_pose_vecs(rotation, n, generator):
    """Random moderate motions (|angle| < ~0.6 rad), expressed as pose vectors."""
    t = torch.randn(n, 3, generator=generator, dtype=torch.float64)
    angles = (torch.rand(n, 3, generator=generator, dtype=torch.float64) - 0.5) * 1.2
    R = euler_to_matrix(angles)
    T = torch.eye(4, dtype=torch.float64).repeat(n, 1, 1)
    T[:, :3, :3], T[:, :3, 3] = R, t
    return mat_to_pose_vec(T, rotation), T


@pytest.mark.parametrize("rotation", ROTATIONS)
def test_zero_vector_is_identity(rotation):
    T = pose_vec_to_mat(torch.zeros(2, 5, POSE_DIMS[rotation]), rotation)
    assert T.shape == (2, 5, 4, 4)
    torch.testing.assert_close(T, torch.eye(4).expand(2, 5, 4, 4))


@pytest.mark.parametrize("rotation", ROTATIONS)
def test_round_trip_matrix_vector_matrix(rotation):
    g = torch.Generator().manual_seed(0)
    vec, T = random_pose_vecs(rotation, 64, g)
    assert vec.shape == (64, POSE_DIMS[rotation])
    torch.testing.assert_close(pose_vec_to_mat(vec, rotation), T, atol=1e-9, rtol=0)


@pytest.mark.parametrize("rotation", ROTATIONS)
def test_vectors_give_proper_rotations(rotation):
    g = torch.Generator().manual_seed(1)
    vec = torch.randn(32, POSE_DIMS[rotation], generator=g, dtype=torch.float64) * 0.3
    R = pose_vec_to_mat(vec, rotation)[:, :3, :3]
    torch.testing.assert_close(
        R @ R.transpose(1, 2), torch.eye(3, dtype=torch.float64).expand(32, 3, 3)
    )
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(32, dtype=torch.float64))


def test_euler_order_is_rx_ry_rz():
    """SfMLearner's euler2mat: R = Rx(rx) @ Ry(ry) @ Rz(rz), pinned on a hand-built case."""
    a = math.pi / 2
    Rx = euler_to_matrix(torch.tensor([a, 0.0, 0.0], dtype=torch.float64))
    Rz = euler_to_matrix(torch.tensor([0.0, 0.0, a], dtype=torch.float64))
    both = euler_to_matrix(torch.tensor([a, 0.0, a], dtype=torch.float64))
    torch.testing.assert_close(both, Rx @ Rz)
    assert not torch.allclose(both, Rz @ Rx)
    # a positive rz turns the x axis towards +y
    torch.testing.assert_close(
        Rz @ torch.tensor([1.0, 0, 0], dtype=torch.float64),
        torch.tensor([0.0, 1, 0], dtype=torch.float64),
        atol=1e-12,
        rtol=0,
    )


def test_inverse_and_composition():
    g = torch.Generator().manual_seed(2)
    _, T = random_pose_vecs("euler", 16, g)
    eye = torch.eye(4, dtype=torch.float64).expand(16, 4, 4)
    torch.testing.assert_close(compose(T, se3_inverse(T)), eye)
    torch.testing.assert_close(compose(se3_inverse(T), T), eye)
    torch.testing.assert_close(se3_inverse(T), torch.linalg.inv(T))
    _, U = random_pose_vecs("euler", 16, g)
    torch.testing.assert_close(se3_inverse(compose(T, U)), compose(se3_inverse(U), se3_inverse(T)))


def test_bad_shapes_name_the_argument():
    with pytest.raises(ValueError, match="vec"):
        pose_vec_to_mat(torch.zeros(2, 7), "euler")
    with pytest.raises(ValueError, match="rotation"):
        pose_vec_to_mat(torch.zeros(2, 6), "rodrigues")
    with pytest.raises(ValueError, match="T"):
        se3_inverse(torch.zeros(3, 3))


@pytest.mark.parametrize("rotation", ROTATIONS)
def test_mirror_signs_give_the_motion_seen_in_a_mirror(rotation):
    """MIRROR_SIGNS * v is M T(v) M with M = diag(-1, 1, 1): the motion of the image flipped
    left-right, for any raw pose vector (6d's Gram-Schmidt included)."""
    from egodepth.geometry.pose import MIRROR_SIGNS

    g = torch.Generator().manual_seed(3)
    v = torch.randn(16, POSE_DIMS[rotation], generator=g, dtype=torch.float64) * 0.4
    M = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=torch.float64))
    signs = torch.tensor(MIRROR_SIGNS[rotation], dtype=torch.float64)
    torch.testing.assert_close(pose_vec_to_mat(signs * v, rotation),
                               M @ pose_vec_to_mat(v, rotation) @ M)
