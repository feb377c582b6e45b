import pytest
import torch

from egodepth.geometry import pose_vec_to_mat, se3_inverse
from egodepth.losses import backward_forward_loss, mask_regularizer


def test_exact_inverses_give_zero():
    torch.manual_seed(0)
    T = pose_vec_to_mat(0.3 * torch.randn(3, 2, 6))
    assert backward_forward_loss(T, se3_inverse(T)) < 1e-6


def test_known_value():
    fwd = torch.eye(4).expand(2, 2, 4, 4).clone()
    fwd[:, 0, 0, 3] = 0.5  # source 0: translation 0.5 m that the backward pose does not undo
    bwd = torch.eye(4).expand(2, 2, 4, 4)
    # sum over the 16 entries and the sources, mean over the batch
    assert torch.isclose(backward_forward_loss(fwd, bwd), torch.tensor(0.5))
    assert backward_forward_loss(fwd, fwd) > 0


def test_shape_mismatch_raises():
    with pytest.raises(ValueError, match="T_tgt_from_src"):
        backward_forward_loss(torch.eye(4).expand(1, 2, 4, 4), torch.eye(4).expand(1, 3, 4, 4))


def test_mask_regularizer():
    assert mask_regularizer(torch.ones(2, 2, 4, 4)) == 0
    half = torch.full((1, 2, 4, 4), 0.5)
    assert torch.isclose(mask_regularizer(half), torch.log(torch.tensor(2.0)))
    assert torch.isfinite(mask_regularizer(torch.zeros(1, 1, 2, 2)))
