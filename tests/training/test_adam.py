import copy

import pytest
import torch

from egodepth.training.adam import Adam


def _params(seed: int = 0) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    shapes = [(37, 5, 3, 3), (37,), (1000,), (8, 64)]  # odd sizes: vector loops' tails too
    return [torch.randn(s, generator=g).requires_grad_() for s in shapes]


def _train(opt_cls, params, steps: int, **kwargs) -> torch.optim.Optimizer:
    opt = opt_cls(params, **kwargs)
    g = torch.Generator().manual_seed(1)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min(1.0, (s + 1) / 3))
    for _ in range(steps):
        for p in params:
            p.grad = torch.randn(p.shape, generator=g) * 3
        params[1].grad = None if len(opt.state) == 0 else params[1].grad  # a late parameter
        opt.step()
        sched.step()
    return opt


@pytest.mark.parametrize("kwargs", [
    {"lr": 5e-4},
    {"lr": 1e-3, "betas": (0.8, 0.99), "weight_decay": 1e-2, "eps": 1e-6},
    {"lr": 1e-3, "amsgrad": True},  # not the plain case: torch's own step
])
def test_same_bits_as_torch_adam(kwargs):
    ours, theirs = _params(), _params()
    a = _train(Adam, ours, 12, **kwargs)
    b = _train(torch.optim.Adam, theirs, 12, **kwargs)
    for p, q in zip(ours, theirs, strict=True):
        assert torch.equal(p, q)
    for sa, sb in zip(a.state.values(), b.state.values(), strict=True):
        assert sa.keys() == sb.keys()
        for k in sa:
            assert torch.equal(sa[k], sb[k]), k


def test_state_dict_moves_between_torch_adam_and_ours():
    ours, theirs = _params(), _params()
    b = _train(torch.optim.Adam, theirs, 5, lr=1e-3)
    with torch.no_grad():
        for p, q in zip(ours, theirs, strict=True):
            p.copy_(q)
    a = Adam(ours, lr=1e-3)
    a.load_state_dict(copy.deepcopy(b.state_dict()))  # load_state_dict shares tensors
    g = torch.Generator().manual_seed(2)
    for _ in range(4):
        for p, q in zip(ours, theirs, strict=True):
            q.grad = torch.randn(q.shape, generator=g)
            p.grad = q.grad.clone()
        a.step()
        b.step()
    for p, q in zip(ours, theirs, strict=True):
        assert torch.equal(p, q)
    restored = torch.optim.Adam(_params(), lr=1e-3)
    restored.load_state_dict(a.state_dict())  # and back
    assert restored.state_dict()["state"].keys() == a.state_dict()["state"].keys()
