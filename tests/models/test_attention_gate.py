import torch
import torch.nn.functional as F

from egodepth.models import AttentionGate


def test_alpha_in_unit_interval_and_gates_x():
    torch.manual_seed(0)
    gate = AttentionGate(skip_channels=8, gate_channels=16)
    x, g = torch.randn(2, 8, 12, 20) * 10, torch.randn(2, 16, 6, 10) * 10
    x_hat, alpha = gate(x, g)
    assert alpha.shape == (2, 1, 12, 20)
    assert alpha.min() >= 0 and alpha.max() <= 1
    assert torch.allclose(x_hat, alpha * x)


def test_matches_the_equation():
    """alpha = sigmoid(W_a relu(W_x x + up(W_g g) + b) + b_a), W_* as 1x1 convs."""
    torch.manual_seed(1)
    gate = AttentionGate(skip_channels=4, gate_channels=6, inter_channels=3)
    x, g = torch.randn(1, 4, 8, 8), torch.randn(1, 6, 4, 4)
    g_up = F.interpolate(g, size=(8, 8), mode="bilinear", align_corners=False)

    def lin(conv, t):  # per-pixel W^T t + b
        w = conv.weight[:, :, 0, 0]
        return torch.einsum("oc,bchw->bohw", w, t) + conv.bias.view(1, -1, 1, 1)

    q = lin(gate.W_a, torch.relu(lin(gate.W_x, x) + lin(gate.W_g, g_up)))
    _, alpha = gate(x, g)
    assert torch.allclose(alpha, torch.sigmoid(q), atol=1e-6)


def test_constant_alpha_from_bias():
    gate = AttentionGate(skip_channels=4, gate_channels=4)
    with torch.no_grad():
        gate.W_a.weight.zero_()
        gate.W_a.bias.fill_(0.0)
    x = torch.randn(1, 4, 5, 7)
    x_hat, alpha = gate(x, torch.randn(1, 4, 3, 4))
    assert torch.allclose(alpha, torch.full_like(alpha, 0.5))
    assert torch.allclose(x_hat, 0.5 * x)
