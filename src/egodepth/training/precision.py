"""The autocast precision of the networks (train.precision); losses stay in float32."""

from __future__ import annotations

import contextlib

import torch

from egodepth.errors import InputError


def autocast_dtype(precision: str, device: torch.device) -> torch.dtype | None:
    """None for fp32; the networks' dtype under autocast otherwise (losses stay fp32)."""
    if precision == "32":
        return None
    if precision == "bf16":
        return torch.bfloat16
    if precision == "16":
        if device.type != "cuda":
            raise InputError("train.precision=16: float16 training needs CUDA; use bf16 on CPU")
        return torch.float16
    raise InputError(f"train.precision={precision!r}: expected 32, bf16 or 16")


def autocast(device: torch.device, dtype: torch.dtype | None):
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=dtype)
