"""Where a run trained: one JSON line per process start in the run folder's environment.jsonl.

Training is chaotic in floating point: the same config and seed on another CPU (another
SIMD path in the kernels) or another thread count is another run from its first rounding
on, and at the budgets of docs/learning.md the final AbsRel of such twins differs by up to
0.05. Results that are compared must come from one machine, so each run records which.
"""

from __future__ import annotations

import json
import platform
from pathlib import Path

import torch

import egodepth


def cpu_model() -> str:
    """The CPU's marketing name (Linux: /proc/cpuinfo), else what `platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def describe(device: torch.device) -> dict:
    """The software and hardware that decide a run's floating-point path."""
    env = {
        "egodepth": egodepth.__version__,
        "torch": torch.__version__,
        "python": platform.python_version(),
        "cpu": cpu_model(),
        "threads": torch.get_num_threads(),
        "device": str(device),
    }
    if device.type == "cuda":
        env["gpu"] = torch.cuda.get_device_name(device)
        env["cuda"] = torch.version.cuda
    return env


def record(run_dir: Path, device: torch.device, step: int, world_size: int) -> None:
    """Append this process start (fresh at step 0, or a resume) to run_dir/environment.jsonl."""
    line = {"step": step, "world_size": world_size, **describe(device)}
    with open(Path(run_dir) / "environment.jsonl", "a") as f:
        f.write(json.dumps(line) + "\n")


def last(run_dir: Path) -> dict | None:
    """The latest start's record, or None for a run folder written before this existed."""
    path = Path(run_dir) / "environment.jsonl"
    if not path.is_file():
        return None
    lines = [s for s in path.read_text().splitlines() if s.strip()]
    return json.loads(lines[-1]) if lines else None
