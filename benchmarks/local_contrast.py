"""The window mean of `models.pose_net.local_contrast`: running sums against the two
avg_pool2d passes it replaced, forward and backward on a cpu_small batch's PoseNet input
(4 snippets x 5 frames, plain and mirrored: 40 frames of 64x208), median of 7 after 2 warm-up
calls, at the 9- and 25-pixel windows (`model.pose_contrast_window`). Prints JSON: ms a call
and the largest difference of the two means. docs/learning.md section 24.

    .venv/bin/python benchmarks/local_contrast.py [--threads 1]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch
import torch.nn.functional as F

from egodepth.models.pose_net import _window_mean


def pooled_mean(t: torch.Tensor, window: int) -> torch.Tensor:
    """The previous implementation: a row pass and a column pass of avg_pool2d."""
    h = window // 2
    t = F.avg_pool2d(t, (1, window), stride=1, padding=(0, h), count_include_pad=False)
    return F.avg_pool2d(t, (window, 1), stride=1, padding=(h, 0), count_include_pad=False)


def running_mean(t: torch.Tensor, window: int) -> torch.Tensor:
    return _window_mean(_window_mean(t, window, -1), window, -2)


def _ms(f, x: torch.Tensor, window: int) -> float:
    times = []
    for _ in range(9):
        t0 = time.perf_counter()
        f(x, window).sum().backward()
        times.append(time.perf_counter() - t0)
    return 1000 * statistics.median(times[2:])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    x = torch.rand(2 * 4, 15, 64, 208, requires_grad=True)
    out = {"threads": a.threads}
    for window in (9, 25):
        pooled, running = _ms(pooled_mean, x, window), _ms(running_mean, x, window)
        with torch.no_grad():
            diff = float((pooled_mean(x, window) - running_mean(x, window)).abs().max())
        out[f"window {window}"] = {"avg_pool2d_ms": round(pooled, 1),
                                   "running_sums_ms": round(running, 1),
                                   "speedup": round(pooled / running, 2), "max_diff": diff}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
