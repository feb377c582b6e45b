"""What the training loss itself says the motion is, given the TRUE depth: a ceiling for PoseNet.

  .venv/bin/python studies/learning/pose_oracle.py KITTI_ODOMETRY [--sequence 03]
      [--start truth|cv] [--mask static|none] [--depth true|CHECKPOINT] [--steps 300]
      [--lr 1e-3] [--preset cpu_small] [key=value ...]

KITTI_ODOMETRY is a synthetic world's odometry folder (`egodepth synth`: its sequences carry
egodepth_gt/ with dense depth, moving-object masks and camera 2's poses). For every 5-frame
snippet of the sequence the four poses T_src_from_tgt are moved freely (6 numbers each, the
preset's rotation parametrization) by Adam on that snippet's own photometric loss, the
training loss of the preset (`DepthPoseSystem.photometric`: its scales, its L1/SSIM mix, its
valid-pixel rule) with the true depth of the target in place of DispNet's and, by default,
the true moving objects masked out. The start is the true motion (`--start truth`: the loss's
optimum nearest the answer) or straight ahead at the snippet's true mean speed (`--start cv`:
whether gradient descent finds it from where a network knows nothing). The result is scored
as eval-pose scores a network (SfMLearner's snippet ATE against poses/NN.txt, the chained
drive's heading, the per-frame yaw correlation), beside constant velocity and the truth.
Images and depth come at the preset's data.height x data.width (overridable).

Why: a PoseNet trained by this loss converges towards the loss's optimum on the frames it
sees; on a held-out drive it does well to come near it. If the optimum with perfect depth and
perfect masks does not reach a target (issue #11: 0.7x constant velocity, yaw correlation
0.95), no depth or network change inside this loss will, at this image size; what is left is
the image itself (resampling, the size of a pixel, occlusions). `--depth CHECKPOINT` puts a
trained DispNet's depth in (scaled to the true median of each image, so the translations keep
metric units): the gap between the two rows is what the network's depth costs the loss.
docs/learning.md, section 30.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from egodepth.checkpoint import load_models
from egodepth.config import load_config, preset_path
from egodepth.data.dataset import load_depth, load_mask
from egodepth.data.kitti_odometry import image_paths, read_odometry_calib, read_poses
from egodepth.evaluation import pose as P
from egodepth.evaluation._net import load_image
from egodepth.evaluation.motion import motion_diagnostics
from egodepth.geometry import mat_to_pose_vec, pose_vec_to_mat, scale_intrinsics
from egodepth.models import build_disp_net, build_pose_net
from egodepth.training.system import DepthPoseSystem

SKY_DEPTH = 1000.0  # metres, where the ground truth has none (the sky): far, not infinite

OFFSETS = (-2, -1, 1, 2)


def load_sequence(root: Path, seq: str, height: int, width: int) -> dict:
    """Images, intrinsics, true depth / moving masks of every frame, camera 2's poses."""
    paths = image_paths(root, seq, 2)
    gt_dir = root / "sequences" / seq / "egodepth_gt"
    images = torch.from_numpy(np.stack([load_image(p, height, width) for p in paths]))
    depth = torch.stack([load_depth(gt_dir / "depth_2" / f"{i:06d}.npy") for i in
                         range(len(paths))])
    moving = torch.stack([load_mask(gt_dir / "motion_2" / f"{i:06d}.png") for i in
                          range(len(paths))])
    h0, w0 = depth.shape[-2:]
    depth = F.interpolate(depth, (height, width), mode="nearest")
    moving = F.interpolate(moving, (height, width), mode="nearest")
    depth = torch.where(depth > 0, depth, torch.full_like(depth, SKY_DEPTH))
    P2 = read_odometry_calib(root / "sequences" / seq / "calib.txt")["P2"]
    K = scale_intrinsics(torch.from_numpy(P2[:, :3]).float(), width / w0, height / h0)
    return {"images": images, "depth": depth, "static": 1.0 - moving, "K": K,
            "cam2": read_poses(gt_dir / "poses_2.txt"),
            "cam0": read_poses(root / "poses" / f"{seq}.txt")}


def network_depth(checkpoint: str, data: dict) -> torch.Tensor:
    """A trained DispNet's depth of every frame, scaled to the true median of its image."""
    disp_net = load_models(checkpoint)[0]
    with torch.no_grad():
        depth = 1.0 / disp_net(data["images"]).disps[0].float()
    true = data["depth"].flatten(1).median(1).values
    return depth * (true / depth.flatten(1).median(1).values)[:, None, None, None]


def disparities(depth: torch.Tensor, scales: int) -> list[torch.Tensor]:
    """Disparity at DispNet's output sizes, finest first (depth in metres)."""
    H, W = depth.shape[-2:]
    return [F.interpolate(1.0 / depth, (H >> k, W >> k), mode="area") for k in range(scales)]


def true_motion(cam2: np.ndarray, middles: list[int]) -> torch.Tensor:
    """[M,4,4,4] T_src_from_tgt = inv(G_src) G_tgt of camera 2, sources in OFFSETS order."""
    return torch.from_numpy(np.stack([[np.linalg.solve(cam2[t + o], cam2[t]) for o in OFFSETS]
                                      for t in middles])).float()


def start_vectors(T_true: torch.Tensor, start: str, rotation: str) -> torch.Tensor:
    """The pose vectors Adam starts from: the truth, or straight ahead at the true mean speed."""
    vec = mat_to_pose_vec(T_true, rotation).clone()
    if start == "cv":
        speed = T_true[..., :3, 3].norm(dim=-1).sum(-1) / sum(abs(o) for o in OFFSETS)
        vec.zero_()
        vec[..., 2] = -speed[:, None] * torch.tensor(OFFSETS, dtype=vec.dtype)  # z forward
    return vec


def optimise(system, data: dict, depth: torch.Tensor, middles: list[int], start: torch.Tensor,
             *, steps: int, lr: float, mask: str, batch: int = 32) -> torch.Tensor:
    """Every snippet's four pose vectors after `steps` Adam steps on its own L_p (rate lr,
    cosine to lr/100: the last steps settle on the optimum rather than jitter about it)."""
    rotation = system.cfg.model.rotation
    out = []
    for i in range(0, len(middles), batch):
        mids = middles[i:i + batch]
        tgt = data["images"][mids]
        srcs = torch.stack([data["images"][[t + o for o in OFFSETS]] for t in mids])
        K = data["K"].expand(len(mids), 3, 3)
        disps = disparities(depth[mids], system.cfg.loss.num_scales)
        masks = None
        if mask == "static":
            static = data["static"][mids]
            masks = [F.interpolate(static, d.shape[-2:], mode="nearest")[:, None] for d in disps]
        free = start[i:i + batch].clone().requires_grad_(True)
        opt = torch.optim.Adam([free], lr=lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(steps, 1), eta_min=lr / 100)
        for _ in range(steps):
            opt.zero_grad(set_to_none=True)
            loss, _, _ = system.photometric(tgt, srcs, K, disps, pose_vec_to_mat(free, rotation),
                                            masks, per_snippet=True)
            loss.backward()
            opt.step()
            sched.step()
        out.append(pose_vec_to_mat(free.detach(), rotation))
    return torch.cat(out)


def score(T: torch.Tensor, middles: list[int], data: dict, seq: str) -> dict:
    """eval-pose's figures of predicted T_src_from_tgt [M,4,4,4] (cam 0's poses as truth)."""
    gt = data["cam0"]
    middle = {t: {o: T[j, s].double().numpy() for s, o in enumerate(OFFSETS)}
              for j, t in enumerate(middles)}
    snippets = P.snippets_from_middle_poses(middle, len(gt))
    ate = P.evaluate_snippets(gt, snippets, seq).ate_mean
    gt0 = np.linalg.inv(gt[0])[None] @ gt
    motion = motion_diagnostics(P.trajectory_from_snippets(snippets, len(gt)), gt0)
    axes = motion["axes"]
    return {"snippet_ate": ate, "heading_deg": motion["heading_deg"]["predicted"],
            "true_heading_deg": motion["heading_deg"]["true"],
            **{f"{a}_corr": axes[a]["correlation"] for a in ("tx", "ty", "tz", "yaw")}}


def constant_velocity_ate(gt: np.ndarray, seq: str) -> float:
    snippet = np.repeat(np.eye(4)[None], P.SNIPPET_LENGTH, 0)
    snippet[:, 2, 3] = np.arange(P.SNIPPET_LENGTH)
    return P.evaluate_snippets(gt, {s: snippet for s in P.snippet_starts(len(gt))}, seq).ate_mean


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("odometry")
    ap.add_argument("--sequence", default="03")
    ap.add_argument("--preset", default="cpu_small")
    ap.add_argument("--start", choices=("truth", "cv"), default="truth")
    ap.add_argument("--mask", choices=("static", "none"), default="static",
                    help="static: the true moving objects left out of L_p")
    ap.add_argument("--depth", default="true", help="true, or a checkpoint (its DispNet)")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--json", help="write the rows here")
    ap.add_argument("overrides", nargs="*", metavar="key=value",
                    help="config overrides (the loss's settings; data.height, data.width)")
    a = ap.parse_intermixed_args()
    # metric depth in, so the translations are metres: no per-image normalisation
    cfg = load_config(preset_path(a.preset), ["loss.normalize_depth=false", *a.overrides])
    torch.manual_seed(0)
    system = DepthPoseSystem(build_disp_net(cfg), build_pose_net(cfg), cfg).eval()
    data = load_sequence(Path(a.odometry), a.sequence, cfg.data.height, cfg.data.width)
    depth = data["depth"] if a.depth == "true" else network_depth(a.depth, data)
    n = len(data["images"])
    middles = list(range(2, n - 2))
    T_true = true_motion(data["cam2"], middles)
    start = start_vectors(T_true, a.start, cfg.model.rotation)
    T_opt = optimise(system, data, depth, middles, start, steps=a.steps, lr=a.lr, mask=a.mask)
    cv = constant_velocity_ate(data["cam0"], a.sequence)
    rows = {"truth (camera 2)": score(T_true, middles, data, a.sequence),
            f"start ({a.start})": score(pose_vec_to_mat(start, cfg.model.rotation), middles,
                                        data, a.sequence),
            f"loss optimum ({a.steps} steps)": score(T_opt, middles, data, a.sequence)}
    print(f"sequence {a.sequence}, {cfg.data.height}x{cfg.data.width}, depth {a.depth}, "
          f"mask {a.mask}; constant velocity snippet ATE {cv:.4f}")
    print("| reading | snippet ATE | x constant velocity | heading | yaw corr "
          "| tx / ty / tz corr |")
    print("|---|---|---|---|---|---|")
    for name, r in rows.items():
        print(f"| {name} | {r['snippet_ate']:.4f} | {r['snippet_ate'] / cv:.2f}x | "
              f"{r['heading_deg']:.1f}° of {r['true_heading_deg']:.1f}° | {r['yaw_corr']:.3f} | "
              f"{r['tx_corr']:.2f} / {r['ty_corr']:.2f} / {r['tz_corr']:.2f} |")
    if a.json:
        Path(a.json).write_text(json.dumps({"constant_velocity": cv, "rows": rows,
                                            "args": vars(a)}, indent=1))


if __name__ == "__main__":
    main()
