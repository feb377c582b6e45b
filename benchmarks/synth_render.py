"""Synthetic-world render speed: camera frames/s at 416x128, velodyne scan time, and the
wall time of a whole world (drives x frames, written to disk; both cameras as synth writes
by default, or camera 2 only with --mono). Prints JSON.

    python benchmarks/synth_render.py [--frames 30] [--world-drives 4 --world-frames 200]
                                      [--mono]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np
import torch

from egodepth.synth import render as R
from egodepth.synth import synthesize
from egodepth.synth import trajectory as tr
from egodepth.synth.calib import kitti_rig
from egodepth.synth.world import build_world


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--size", default="416x128")
    ap.add_argument("--world-drives", type=int, default=4)
    ap.add_argument("--world-frames", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--mono", action="store_true", help="world with camera 2 only")
    a = ap.parse_args()
    w, h = (int(x) for x in a.size.split("x"))
    torch.set_num_threads(a.threads)
    rng = np.random.default_rng(0)
    T = tr.procedural_trajectory(a.frames + 1, rng)
    world = build_world(T, rng)
    rig = kitti_rig((w, h))
    Tc = T @ np.linalg.inv(rig.T_cam_from_imu(2))
    Tv = T @ np.linalg.inv(rig.T_velo_from_imu)
    R.render_camera(world, 0, Tc[0], rig.K, (w, h))  # warm-up
    t0 = time.perf_counter()
    for f in range(1, a.frames + 1):
        R.render_camera(world, f, Tc[f], rig.K, (w, h))
    cam = (time.perf_counter() - t0) / a.frames
    n_velo = max(3, a.frames // 10)
    t0 = time.perf_counter()
    npts = 0
    for f in range(1, n_velo + 1):
        npts += len(R.render_velodyne(world, f, Tv[f]))
    velo = (time.perf_counter() - t0) / n_velo
    result = {
        "size": [w, h],
        "threads": a.threads,
        "camera_ms_per_frame": round(cam * 1000, 1),
        "camera_frames_per_s": round(1 / cam, 1),
        "velodyne_ms_per_scan_0.08deg": round(velo * 1000, 1),
        "velodyne_points_per_scan": npts // n_velo,
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
    if a.world_drives > 0:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            synthesize(os.path.join(tmp, "w"), layout="raw", drives=a.world_drives,
                       frames=a.world_frames, size=(w, h), seed=0, threads=a.threads,
                       stereo=not a.mono)
            result["world_cameras"] = 1 if a.mono else 2
            result[f"world_{a.world_drives}x{a.world_frames}_s"] = round(
                time.perf_counter() - t0, 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
