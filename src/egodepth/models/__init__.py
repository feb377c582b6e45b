"""The networks: DispNet (optionally with attention gates) and PoseNet (optionally with ExpNet).

`build_disp_net(cfg)` and `build_pose_net(cfg)` map a Config to the plain keyword arguments
of the constructors; the variant decides gates (attention, bf_attention) vs ExpNet
(baseline, bf).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from egodepth.models.attention_gate import AttentionGate
from egodepth.models.disp_net import DispNet, DispOutput
from egodepth.models.pose_net import PoseNet, PoseOutput

if TYPE_CHECKING:
    from egodepth.config import Config


def build_disp_net(cfg: Config) -> DispNet:
    return DispNet(width=cfg.model.width, attention=cfg.uses_attention)


def build_pose_net(cfg: Config) -> PoseNet:
    return PoseNet(
        num_sources=cfg.data.snippet_length - 1,
        explainability=cfg.uses_explainability,
        width=cfg.model.width,
        rotation=cfg.model.rotation,
        translation_scale=cfg.model.pose_translation_scale,
        rotation_scale=cfg.model.pose_rotation_scale,
        mirrored=cfg.model.pose_mirrored,
        input_norm=cfg.model.pose_input_norm,
        contrast_window=cfg.model.pose_contrast_window,
    )


__all__ = [
    "AttentionGate",
    "DispNet",
    "DispOutput",
    "PoseNet",
    "PoseOutput",
    "build_disp_net",
    "build_pose_net",
]
