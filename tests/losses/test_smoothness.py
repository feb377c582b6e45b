import pytest
import torch

from egodepth.losses import edge_aware_smoothness


def test_constant_disparity_is_smooth():
    img = torch.rand(2, 3, 8, 12)
    assert edge_aware_smoothness(torch.full((2, 1, 8, 12), 3.0), img) == 0


def test_known_value_of_a_ramp_on_a_flat_image():
    # d = 1 + 0.1 x over 5 columns: |d_x d| = 0.1 everywhere, mean d = 1.2, no y gradient
    disp = (1 + 0.1 * torch.arange(5.0)).expand(1, 1, 3, 5)
    img = torch.full((1, 3, 3, 5), 0.3)
    assert torch.isclose(edge_aware_smoothness(disp, img, normalize=False), torch.tensor(0.1))
    assert torch.isclose(edge_aware_smoothness(disp, img), torch.tensor(0.1 / 1.2))


def test_image_edges_discount_disparity_edges():
    disp = torch.ones(1, 1, 6, 6)
    disp[..., 3:] = 2.0
    flat = torch.zeros(1, 3, 6, 6)
    edged = flat.clone()
    edged[..., 3:] = 1.0  # image edge where the disparity jumps
    a, b = edge_aware_smoothness(disp, flat), edge_aware_smoothness(disp, edged)
    assert torch.isclose(b, a * torch.exp(torch.tensor(-1.0)))


def test_scale_invariant_when_normalised():
    disp = torch.rand(1, 1, 8, 8) + 0.1
    img = torch.rand(1, 3, 8, 8)
    assert torch.isclose(edge_aware_smoothness(disp, img), edge_aware_smoothness(5 * disp, img))


def test_second_order_smoothness_is_zero_on_planes_and_positive_on_a_crease():
    import torch

    from egodepth.losses import second_order_smoothness

    ys, xs = torch.meshgrid(torch.arange(8.0), torch.arange(12.0), indexing="ij")
    plane = (0.3 * ys + 0.1 * xs + 2.0)[None, None]
    assert float(second_order_smoothness(plane)) == pytest.approx(0.0, abs=1e-6)
    crease = (plane - 0.5 * (xs - 6).abs()[None, None]).requires_grad_()
    loss = second_order_smoothness(crease)
    assert loss.item() > 0
    loss.backward()
    assert crease.grad.abs().sum() > 0
    # unnormalised: it grows with the disparity's scale (holds disparities off the cap)
    assert float(second_order_smoothness(2 * crease.detach())) == pytest.approx(2 * loss.item())
