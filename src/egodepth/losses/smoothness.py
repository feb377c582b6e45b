"""Edge-aware disparity smoothness (paper eq. smooth): |grad D| . exp(-|grad I|).

First-order form of monodepth2 (get_smooth_loss), applied to disparity as SfMLearner and
monodepth2 do. By default the disparity is divided by its per-image mean first (monodepth2):
monocular depth has a free scale the photometric loss cannot see, so an unnormalised term can
be lowered by shrinking every disparity (pushing depth to infinity) instead of by smoothing.
"""

from __future__ import annotations

from torch import Tensor


def normalize_disparity(disp: Tensor) -> Tensor:
    """disp [B,1,h,w] divided by its per-image mean (monodepth2), so a smoothness term cannot
    be lowered by shrinking every disparity."""
    return disp / (disp.mean((2, 3), keepdim=True) + 1e-7)


def edge_aware_smoothness(disp: Tensor, img: Tensor, *, normalize: bool = True,
                          weight: Tensor | None = None) -> Tensor:
    """disp: [B,1,h,w], img: [B,C,h,w] at the same scale -> scalar.

    mean_p |d_x D| exp(-mean_c |d_x I|) + mean_p |d_y D| exp(-mean_c |d_y I|).
    weight: [B,1,h,w] per pixel (a difference weighs the mean of its two pixels'), or None.
    """
    if disp.dim() != 4 or disp.shape[1] != 1:
        raise ValueError(f"disp: expected [B,1,h,w], got {list(disp.shape)}")
    if img.dim() != 4 or img.shape[0] != disp.shape[0] or img.shape[-2:] != disp.shape[-2:]:
        raise ValueError(
            f"img: expected [{disp.shape[0]},C,{disp.shape[2]},{disp.shape[3]}], "
            f"got {list(img.shape)}"
        )
    if normalize:
        disp = normalize_disparity(disp)
    loss = disp.new_zeros(())
    if disp.shape[-1] > 1:
        dx = (disp[..., :, 1:] - disp[..., :, :-1]).abs()
        ix = (img[..., :, 1:] - img[..., :, :-1]).abs().mean(1, keepdim=True)
        if weight is not None:
            dx = dx * (weight[..., :, 1:] + weight[..., :, :-1]) / 2
        loss = loss + (dx * (-ix).exp()).mean()
    if disp.shape[-2] > 1:
        dy = (disp[..., 1:, :] - disp[..., :-1, :]).abs()
        iy = (img[..., 1:, :] - img[..., :-1, :]).abs().mean(1, keepdim=True)
        if weight is not None:
            dy = dy * (weight[..., 1:, :] + weight[..., :-1, :]) / 2
        loss = loss + (dy * (-iy).exp()).mean()
    return loss


def second_order_smoothness(disp: Tensor) -> Tensor:
    """disp: [B,1,h,w] -> scalar mean |d_xx D| + |d_xy D| + |d_yx D| + |d_yy D|.

    SfmLearner-Pytorch's smooth_loss on the raw disparity: second order lets planes that
    recede (the road, facades) keep their linear disparity ramp for free, where a first-order
    term pulls them towards fronto-parallel; and being unnormalised, it grows with the
    disparity itself, which holds disparities away from DispNet's sigmoid cap.
    """
    if disp.dim() != 4 or disp.shape[1] != 1:
        raise ValueError(f"disp: expected [B,1,h,w], got {list(disp.shape)}")
    loss = disp.new_zeros(())
    dx = disp[..., :, 1:] - disp[..., :, :-1]
    dy = disp[..., 1:, :] - disp[..., :-1, :]
    for d in (dx[..., :, 1:] - dx[..., :, :-1], dx[..., 1:, :] - dx[..., :-1, :],
              dy[..., :, 1:] - dy[..., :, :-1], dy[..., 1:, :] - dy[..., :-1, :]):
        if d.numel():
            loss = loss + d.abs().mean()
    return loss
