"""Validation during training and what it logs: the self-supervised terms on the val split,
depth and pose errors where it has ground truth, collapse diagnostics, TensorBoard images,
and best.pt when the metric that train.select_on names improves (`SELECT_METRICS`). The
depth metrics are eval-depth's (`evaluation.depth`), cap, crop and scaling included.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import torch
from torch import Tensor

from egodepth.training.distributed import all_gather_objects
from egodepth.training.loading import _batches
from egodepth.training.precision import autocast
from egodepth.training.rng import get_rng_state, set_rng_state

# train.select_on -> the validation metric that chooses best.pt (lower is better):
# the photometric loss needs no labels; AbsRel is model selection with ground-truth depth.
SELECT_METRICS = {"photometric": "val/photometric", "abs_rel": "val/abs_rel"}


def _median_scaled_depth_metrics(gt: Tensor, disp: Tensor) -> list[dict[str, float]]:
    """Per-image depth metrics of 1/disp against gt by eval-depth's own code
    (`evaluation.depth.evaluate_depth_image` with eval-depth's defaults: Garg crop,
    1e-3 < gt < 80 m, median scaling, prediction clipped to [1e-3, 80]), so a validation
    curve reads as the number eval-depth prints for the same frames and ground truth.

    gt: [B,1,H,W] metres, 0 where unknown. disp: [B,1,h,w] (the prediction is resized
    to gt's size as eval-depth resizes it). Images without a valid pixel are left out.
    """
    from egodepth.evaluation.depth import evaluate_depth_image

    pred = 1.0 / disp.double().clamp_min(1e-6)
    rows = []
    for g, p in zip(gt[:, 0].double().cpu().numpy(), pred[:, 0].cpu().numpy(), strict=True):
        try:
            rows.append(evaluate_depth_image(g, p).metrics)
        except ValueError:  # no ground truth inside the crop and the depth range
            continue
    return rows


def _pose_errors(gt_T: Tensor, pred_T: Tensor) -> dict[str, Tensor]:
    """Per-snippet pose errors: translation RMSE after the least-squares scale (monocular
    poses have no scale, SfMLearner's alignment) and mean rotation angle in degrees.

    gt_T, pred_T: [B,S,4,4] T_src_from_tgt. Returns tensors of shape [B].
    """
    t_gt, t_pr = gt_T[..., :3, 3], pred_T[..., :3, 3]
    scale = (t_gt * t_pr).sum((1, 2)) / (t_pr**2).sum((1, 2)).clamp_min(1e-12)
    trans = ((scale[:, None, None] * t_pr - t_gt) ** 2).sum(-1).mean(-1).sqrt()
    R = gt_T[..., :3, :3].transpose(-1, -2) @ pred_T[..., :3, :3]
    # atan2(sin, cos) keeps small angles that acos(trace) rounds to 0
    cos = (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    skew = torch.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1
    )
    rot = torch.rad2deg(torch.atan2(skew.norm(dim=-1) / 2, cos)).mean(-1)
    return {"pose_trans_rmse": trans, "pose_rot_deg": rot}


def _colorize(x: Tensor) -> np.ndarray:
    """[H,W] -> uint8 [H,W,3] with the package's colormap."""
    from egodepth.visualize import colorize

    return colorize(x.detach().float().cpu().numpy())


class Validation:
    """Validation and image logs for `trainer._Trainer` (a mixin): they run its system on
    val_ds, write to its writer and save best.pt through `Checkpointing.save`."""

    def _log_images(self, out, batch) -> None:
        w, s = self.writer, self.step
        w.add_image("images/target", batch.tgt[0].clamp(0, 1), s)
        w.add_image("images/disp", _colorize(out.disps[0][0, 0]), s, dataformats="HWC")
        n_src = out.warped.shape[1]
        w.add_image(
            "images/warped_sources",
            torch.cat(list(out.warped[0].detach().float().clamp(0, 1)), dim=1),
            s,
        )
        err = torch.cat([out.photo_error[0, k, 0] for k in range(n_src)], dim=0)
        w.add_image("images/photo_error", _colorize(err), s, dataformats="HWC")
        if out.masks is not None:
            m = torch.cat(list(out.masks[0].detach().float().clamp(0, 1)), dim=0)
            tag = "images/attention" if self.cfg.uses_attention else "images/explainability"
            w.add_image(tag, m[None], s)


    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        from torch.utils.data import DataLoader

        from egodepth.data.batch import collate
        from egodepth.evaluation.motion import (
            axis_gains,
            cap_fraction,
            floor_fraction,
            motion_vectors,
        )

        system = self.system
        system.eval()
        loader = DataLoader(
            self.val_ds,
            batch_size=self.cfg.optim.batch_size,
            shuffle=False,
            collate_fn=collate,
            num_workers=self.cfg.data.num_workers,
            generator=torch.Generator().manual_seed(self.cfg.train.seed),
        )
        sums: dict[str, float] = defaultdict(float)
        n_batches = 0
        depth_rows: list[dict[str, float]] = []
        pose_rows: dict[str, list[Tensor]] = defaultdict(list)
        motions: dict[str, list[np.ndarray]] = defaultdict(list)  # pred / gt motion vectors
        at_cap: list[float] = []
        at_floor: list[float] = []
        cap = system.disp_net.alpha + system.disp_net.beta
        floor = system.disp_net.floor_level()
        for i, batch in enumerate(_batches(loader)):
            if i >= self.cfg.train.val_batches:
                break
            batch = batch.to(self.device)
            with autocast(self.device, self.dtype):
                out = system(batch)
            sums["total"] += float(out.total)
            for k, v in out.terms.items():
                sums[k] += float(v)
            n_batches += 1
            disp = out.disps[0].float().cpu().numpy()
            at_cap.append(cap_fraction(disp, cap))
            at_floor.append(floor_fraction(disp, floor))
            if batch.gt_depth is not None:
                depth_rows += _median_scaled_depth_metrics(
                    batch.gt_depth.float(), out.disps[0].float()
                )
            if batch.gt_T_src_from_tgt is not None:
                for k, v in _pose_errors(
                    batch.gt_T_src_from_tgt.double(), out.T_src_from_tgt.double()
                ).items():
                    pose_rows[k].append(v)
                for key, T in (("pred", out.T_src_from_tgt), ("gt", batch.gt_T_src_from_tgt)):
                    motions[key].append(motion_vectors(T.double().flatten(0, 1).cpu().numpy()))
        system.train()
        metrics = {f"val/{k}": v / max(n_batches, 1) for k, v in sums.items()}
        if depth_rows:
            for k in depth_rows[0]:
                metrics[f"val/{k}"] = float(np.mean([r[k] for r in depth_rows]))
        for k, vs in pose_rows.items():
            metrics[f"val/{k}"] = float(torch.cat(vs).mean())
        # collapse and turning diagnostics (evaluation.motion), to see a failure early
        metrics["val/disp_at_cap"] = float(np.mean(at_cap)) if at_cap else math.nan
        metrics["val/disp_at_floor"] = float(np.mean(at_floor)) if at_floor else math.nan
        if motions:
            gains, _ = axis_gains(np.concatenate(motions["pred"]), np.concatenate(motions["gt"]))
            for axis, g in gains["axes"].items():
                metrics[f"val/gain_{axis}"] = g["gain"]
                metrics[f"val/corr_{axis}"] = g["correlation"]
        return metrics

    def _validate_and_checkpoint(self) -> None:
        self.validated_at = self.step
        name = SELECT_METRICS[self.cfg.train.select_on]
        if self.best_metric_name != name:  # a fresh run, or a resume with another select_on
            if self.best_metric_name and self.info.is_main:
                print(f"train.select_on={self.cfg.train.select_on}: best.pt is chosen on "
                      f"{name} from now on, no longer on {self.best_metric_name}")
            self.best_metric_name, self.best_metric = name, math.inf
        if self.val_ds is None:
            return
        if self.info.is_main:
            rng = get_rng_state()
            self.metrics = self.validate()
            set_rng_state(rng)  # validation must not shift the training streams (exact resume)
            for k, v in self.metrics.items():
                self.writer.add_scalar(k, v, self.step)
        improved = self.info.is_main and self.metrics.get(self.best_metric_name, math.inf) < (
            self.best_metric
        )
        improved = bool(all_gather_objects(improved, self.info)[0])
        if improved:
            if self.info.is_main:
                self.best_metric = self.metrics[self.best_metric_name]
            self.save(self.best_path)

