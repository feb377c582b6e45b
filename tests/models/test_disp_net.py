import math

import pytest
import torch

from egodepth.config import Config
from egodepth.models import DispNet, build_disp_net


def n_params(m):
    return sum(p.numel() for p in m.parameters())


def ceil_sizes(h, w, n):
    sizes = []
    for _ in range(n):
        h, w = math.ceil(h / 2), math.ceil(w / 2)
        sizes.append((h, w))
    return sizes


@pytest.mark.parametrize("hw", [(128, 416), (100, 300)])
def test_shapes_and_ranges(hw):
    torch.manual_seed(0)
    net = DispNet(width=0.25, attention=True)
    h, w = hw
    out = net(torch.rand(1, 3, h, w))
    expected = [(h, w), *ceil_sizes(h, w, 3)]
    assert [tuple(d.shape) for d in out.disps] == [(1, 1, *s) for s in expected]
    for d in out.disps:
        assert d.min() >= 0.01 and d.max() <= 10.01
    assert [tuple(a.shape) for a in out.attention] == [(1, 1, *s) for s in ceil_sizes(h, w, 6)]
    for a in out.attention:
        assert a.min() >= 0 and a.max() <= 1
    masks = out.alpha_at_disp_scales()
    assert [m.shape for m in masks] == [d.shape for d in out.disps]
    # 1/2, 1/4, 1/8 masks are the gates' own alphas; full res is the 1/2 alpha upsampled.
    assert torch.equal(masks[1], out.attention[0])
    assert torch.equal(masks[3], out.attention[2])
    assert torch.allclose(out.depths[0], 1 / out.disps[0])


def test_no_attention_gives_no_maps():
    net = DispNet(width=0.25)
    out = net(torch.rand(1, 3, 96, 320))
    assert out.attention == [] and out.alpha_at_disp_scales() == []
    assert net.gates is None


def test_gates_change_the_skips():
    """Forcing alpha = 1 everywhere makes the gated net equal the ungated one with the same
    weights: the gates act on the skip connections and nowhere else."""
    torch.manual_seed(0)
    gated = DispNet(width=0.25, attention=True)
    plain = DispNet(width=0.25)
    plain.load_state_dict({k: v for k, v in gated.state_dict().items() if "gates" not in k})
    img = torch.rand(1, 3, 64, 192)
    assert not torch.allclose(gated(img).disps[0], plain(img).disps[0])
    with torch.no_grad():
        for g in gated.gates:
            g.W_a.weight.zero_()
            g.W_a.bias.fill_(100.0)  # sigmoid(100) == 1 in float32
    assert torch.allclose(gated(img).disps[0], plain(img).disps[0])


def test_parameter_counts():
    plain = DispNet(width=1.0)
    gated = DispNet(width=1.0, attention=True)
    # Exactly SfmLearner-Pytorch's DispNetS layer list (same convs, channels, kernels, biases).
    assert n_params(plain) == 31_596_900
    overhead = (n_params(gated) - n_params(plain)) / n_params(plain)
    assert 0.005 < overhead < 0.10
    # the width multiplier scales the convs quadratically
    assert n_params(DispNet(width=0.25)) < n_params(plain) / 10


def test_builder_maps_config():
    cfg = Config(variant="attention")
    cfg.model.width = 0.25
    net = build_disp_net(cfg)
    assert net.attention and net.width == 0.25
    assert not build_disp_net(Config(variant="bf")).attention


def test_bad_input_raises():
    with pytest.raises(ValueError, match="img"):
        DispNet(width=0.25)(torch.rand(1, 1, 32, 32))
    with pytest.raises(ValueError, match="width"):
        DispNet(width=0)
