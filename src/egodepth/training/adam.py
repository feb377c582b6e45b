"""torch.optim.Adam, stepped with its own arithmetic and fewer allocations.

torch's default Adam on a CPU (the single-tensor loop) makes two new parameter-sized tensors
for every parameter at every step (`exp_avg_sq.sqrt()` and its quotient); on cpu_small's 116
tensors (8.5 M numbers) that allocation is a quarter of the optimizer's time. This Adam runs
the same ATen operations in the same order on the same values (lerp_, mul_, addcmul_, sqrt,
div, add, addcdiv_, the bias corrections as Python floats from the float32 step count), with
the quotient written into one scratch buffer reused by every parameter, so the parameters
it gives are the same bits (tests/training/test_adam.py). Its state dict is torch's Adam's,
so checkpoints move between the two.

Its fused kernel (`fused=True`) is faster still (2.8x against 1.4x on cpu_small, 1 thread)
but rounds differently: a few ulps a step that training grows to 1e-3 of a loss within 4 steps,
which moves what the presets learn (docs/speed.md); it is not used.

Only the plain case takes this path (float32 CPU tensors, no amsgrad, maximize, foreach,
fused, capturable, differentiable or decoupled weight decay); anything else is torch's step.
"""

from __future__ import annotations

import torch
from torch.optim.optimizer import _get_scalar_dtype


class Adam(torch.optim.Adam):
    """torch.optim.Adam whose step reuses one scratch buffer (the same numbers)."""

    def __init__(self, params, **kwargs) -> None:
        super().__init__(params, **kwargs)
        self._scratch: torch.Tensor | None = None

    def _plain(self, group: dict) -> bool:
        return not (group["amsgrad"] or group["maximize"] or group["foreach"]
                    or group["fused"] or group["capturable"] or group["differentiable"]
                    or group.get("decoupled_weight_decay", False)
                    or isinstance(group["lr"], torch.Tensor)
                    or any(isinstance(b, torch.Tensor) for b in group["betas"])
                    or any(p.grad is not None and (p.device.type != "cpu"
                                                   or p.dtype != torch.float32
                                                   or p.grad.is_sparse)
                           for p in group["params"]))

    def step(self, closure=None):
        if not all(self._plain(g) for g in self.param_groups):
            return super().step(closure)
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        with torch.no_grad():
            for group in self.param_groups:
                self._step_group(group)
        return loss

    def _buffer(self, p: torch.Tensor) -> torch.Tensor:
        n = p.numel()
        if self._scratch is None or self._scratch.numel() < n:
            self._scratch = torch.empty(n, dtype=p.dtype)
        return self._scratch[:n].view(p.shape)

    def _step_group(self, group: dict) -> None:
        """torch.optim.adam._single_tensor_adam for one group, the plain case."""
        beta1, beta2 = group["betas"]
        lr, eps, weight_decay = group["lr"], group["eps"], group["weight_decay"]
        for p in group["params"]:
            if p.grad is None:
                continue
            state = self.state[p]
            if len(state) == 0:  # as Adam._init_group: the step count on the CPU
                state["step"] = torch.tensor(0.0, dtype=_get_scalar_dtype())
                state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            grad, exp_avg, exp_avg_sq, step_t = (p.grad, state["exp_avg"], state["exp_avg_sq"],
                                                 state["step"])
            step_t += 1
            if weight_decay != 0:
                grad = grad.add(p, alpha=weight_decay)
            exp_avg.lerp_(grad, 1 - beta1)
            exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
            step = step_t.item()
            bias_correction1 = 1 - beta1**step
            bias_correction2 = 1 - beta2**step
            step_size = lr / bias_correction1
            bias_correction2_sqrt = bias_correction2**0.5
            denom = torch.sqrt(exp_avg_sq, out=self._buffer(p))
            denom.div_(bias_correction2_sqrt).add_(eps)
            p.addcdiv_(exp_avg, denom, value=-step_size)
