import math

import pytest
import torch

from egodepth.losses import (
    distance_pairs,
    min_reprojection,
    photometric_error,
    photometric_loss,
    reduce_photometric,
)


def test_identical_images_give_zero():
    tgt = torch.rand(2, 3, 16, 24)
    warped = tgt.unsqueeze(1).repeat(1, 2, 1, 1, 1)
    valid = torch.ones(2, 2, 1, 16, 24)
    assert photometric_loss(tgt, warped, valid) == 0
    assert photometric_loss(tgt, warped, valid, ssim_weight=0.85).abs() < 1e-5


def test_known_value_sum_over_sources_mean_over_valid():
    tgt = torch.full((1, 3, 4, 4), 0.5)
    warped = torch.stack([tgt + 0.1, tgt - 0.3], 1)  # source errors 0.1 and 0.3
    valid = torch.ones(1, 2, 1, 4, 4)
    assert torch.isclose(photometric_loss(tgt, warped, valid), torch.tensor(0.4))
    # invalid pixels neither add error nor count: garbage there changes nothing
    valid[:, :, :, :2] = 0
    warped[:, :, :, :2] = 7.0
    assert torch.isclose(photometric_loss(tgt, warped, valid), torch.tensor(0.4))


def test_masks_per_source_and_shared():
    tgt = torch.zeros(1, 3, 4, 4)
    warped = torch.ones(1, 2, 3, 4, 4)
    valid = torch.ones(1, 2, 1, 4, 4)
    per_source = torch.stack([torch.full((1, 4, 4), 0.5), torch.zeros(1, 4, 4)], 1)
    assert torch.isclose(photometric_loss(tgt, warped, valid, per_source), torch.tensor(0.5))
    alpha = torch.full((1, 1, 4, 4), 0.25)  # one map of the target, every source
    assert torch.isclose(photometric_loss(tgt, warped, valid, alpha), torch.tensor(0.5))


def test_ssim_mix():
    torch.manual_seed(0)
    tgt = torch.rand(1, 3, 16, 16)
    warped = torch.rand(1, 1, 3, 16, 16)
    l1 = photometric_error(tgt, warped)
    mix = photometric_error(tgt, warped, ssim_weight=0.85)
    assert mix.shape == (1, 1, 1, 16, 16)
    assert not torch.allclose(l1, mix)
    # a brightness offset is half-invisible to SSIM's structure term: SSIM mix < L1 here
    shifted = (tgt + 0.2).unsqueeze(1)
    assert photometric_error(tgt, shifted, ssim_weight=1.0).mean() < 0.2


def test_all_invalid_source_is_zero_not_nan():
    tgt = torch.rand(1, 3, 4, 4)
    err = photometric_error(tgt, torch.rand(1, 1, 3, 4, 4))
    out = reduce_photometric(err, torch.zeros_like(err))
    assert out == 0 and not math.isnan(out.item())


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="warped"):
        photometric_error(torch.rand(1, 3, 4, 4), torch.rand(1, 3, 4, 4))
    err = torch.rand(1, 2, 1, 4, 4)
    with pytest.raises(ValueError, match="mask"):
        reduce_photometric(err, torch.ones_like(err), torch.ones(1, 3, 1, 4, 4))


def test_min_reprojection_takes_the_best_valid_source():
    error = torch.tensor([0.3, 0.1]).view(1, 2, 1, 1, 1).expand(1, 2, 1, 2, 2).clone()
    valid = torch.ones_like(error)
    valid[0, 1, 0, 0, 0] = 0  # source 1 is occluded / outside at one pixel
    best, keep, index = min_reprojection(error, valid)
    assert torch.allclose(best[0, 0, 0], torch.tensor([[0.3, 0.1], [0.1, 0.1]]))
    assert keep.all() and index[0, 0, 0, 0, 0] == 0 and index[0, 0, 0, 1, 1] == 1
    valid[0, :, 0, 1, 1] = 0  # no source valid: dropped, error 0
    best, keep, _ = min_reprojection(error, valid)
    assert keep[0, 0, 0, 1, 1] == 0 and best[0, 0, 0, 1, 1] == 0
    # the loss is a mean over the pixels kept
    assert torch.isclose(reduce_photometric(best, keep), torch.tensor((0.3 + 0.1 + 0.1) / 3))


def test_automask_drops_pixels_the_unwarped_source_explains():
    error = torch.full((1, 2, 1, 1, 3), 0.2)
    valid = torch.ones_like(error)
    identity = torch.tensor([0.5, 0.1, 0.2]).view(1, 1, 1, 1, 3).repeat(1, 2, 1, 1, 1)
    _, keep, _ = min_reprojection(error, valid, identity)
    assert keep.flatten().tolist() == [1.0, 0.0, 0.0]  # ties are dropped too


def test_distance_pairs_group_the_sources_by_time_distance():
    assert distance_pairs(2) == [[0, 1]]  # t-1, t+1
    assert distance_pairs(4) == [[1, 2], [0, 3]]  # (t-1, t+1), (t-2, t+2)
    with pytest.raises(ValueError, match="even"):
        distance_pairs(3)


def test_min_reprojection_gradient_reaches_only_the_chosen_source():
    error = torch.tensor([0.3, 0.1]).view(1, 2, 1, 1, 1).requires_grad_()
    best, keep, _ = min_reprojection(error, torch.ones(1, 2, 1, 1, 1))
    reduce_photometric(best, keep).backward()
    assert error.grad.flatten().tolist() == [0.0, 1.0]


def test_reduce_photometric_over_all_pixels_counts_out_of_view_as_zero():
    import torch

    from egodepth.losses import reduce_photometric

    error = torch.ones(2, 3, 1, 4, 5)
    valid = torch.ones_like(error)
    valid[:, 0, :, :, :2] = 0  # source 0: 2 of 5 columns out of view
    assert float(reduce_photometric(error, valid)) == pytest.approx(3.0)
    assert float(reduce_photometric(error, valid, over_valid=False)) == pytest.approx(0.6 + 2.0)
