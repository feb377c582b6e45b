"""Inverse warp: egodepth's hand-written warp vs kornia's warp_frame_depth.

Prints JSON: median forward+backward time of each at 128x416, batch 4 x 2 sources, and the
ratio, measured in the same run, and the largest difference between their images.
"""

import json
import statistics
import time

import torch
from kornia.geometry.depth import warp_frame_depth

from egodepth.geometry import inverse_warp, pose_vec_to_mat


def timed(fn, repeats=20, warmup=3):
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(b=8, h=128, w=416):
    g = torch.Generator().manual_seed(0)
    img = torch.rand(b, 3, h, w, generator=g)
    depth = (1 + 20 * torch.rand(b, 1, h, w, generator=g)).requires_grad_()
    T = pose_vec_to_mat(0.01 * torch.randn(b, 6, generator=g))
    K = torch.tensor([[0.58 * w, 0, w / 2], [0, 1.92 * h, h / 2], [0, 0, 1]]).expand(b, 3, 3)

    def ours():
        warped, valid = inverse_warp(img, depth, T, K)
        (warped * valid).mean().backward()

    def kornia_():
        warped = warp_frame_depth(img, depth, T, K, normalize_points=False)
        warped.mean().backward()

    with torch.no_grad():
        diff = (inverse_warp(img, depth, T, K)[0] - warp_frame_depth(img, depth, T, K)).abs()
    t_ours, t_kornia = timed(ours), timed(kornia_)
    print(json.dumps({
        "shape": [b, 3, h, w],
        "threads": torch.get_num_threads(),
        "egodepth_ms": round(1e3 * t_ours, 2),
        "kornia_warp_frame_depth_ms": round(1e3 * t_kornia, 2),
        "speedup": round(t_kornia / t_ours, 2),
        "max_abs_diff": float(diff.max()),
    }))


if __name__ == "__main__":
    main()
