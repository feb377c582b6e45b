"""Test-time pose refinement (evaluation.refine): it finds a turn PoseNet under-read, keeps
the translations it is told to keep, and refines each snippet as if it were alone."""

from __future__ import annotations

import json
import math

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from egodepth.cli import main
from egodepth.config import load_config
from egodepth.data import transforms
from egodepth.data.batch import Batch
from egodepth.evaluation.refine import refine_poses
from egodepth.geometry import mat_to_pose_vec, pose_vec_to_mat
from egodepth.models import build_pose_net
from egodepth.models.disp_net import DispOutput
from egodepth.models.pose_net import PoseOutput
from egodepth.training.system import DepthPoseSystem

H, W = 32, 96
K = torch.tensor([[48.0, 0.0, 47.5], [0.0, 48.0, 15.5], [0.0, 0.0, 1.0]])
YAW = 4  # ry in an euler pose vector


class KnownDepth(nn.Module):
    """DispNet's stand-in: the disparity of a wall at 10 m at DispNet's 4 scales."""

    attention = False
    alpha, beta = 10.0, 0.01

    def forward(self, img):
        disp = img.new_full((img.shape[0], 1, H, W), 0.1)
        return DispOutput(disps=[F.avg_pool2d(disp, 2**k) if k else disp for k in range(4)])


def _system() -> DepthPoseSystem:
    cfg = load_config(None, ["variant=baseline", "data.snippet_length=5", "model.width=0.25",
                             "loss.normalize_depth=true"])
    return DepthPoseSystem(KnownDepth(), build_pose_net(cfg), cfg)


def _turning_snippet(seed: int, rate_deg: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(tgt [3,H,W], srcs [4,3,H,W], true T_src_from_tgt [4,4,4]): a smooth random texture
    seen by a camera turning rate_deg a frame about its own centre (a pure rotation, so
    the depth does not matter)."""
    g = torch.Generator().manual_seed(seed)
    tex = F.interpolate(torch.rand(1, 3, H // 4, W // 4, generator=g), size=(H, W),
                        mode="bicubic", align_corners=False).clamp(0, 1)[0]
    angles = [math.radians(rate_deg) * o for o in (-2, -1, 1, 2)]
    images, poses = transforms.rotate_sources(tex.expand(5, 3, H, W), K, angles,
                                              poses=torch.eye(4).expand(4, 4, 4))
    return images[0], images[1:], poses


def _batch(snippets) -> tuple[Batch, torch.Tensor]:
    tgt = torch.stack([s[0] for s in snippets])
    srcs = torch.stack([s[1] for s in snippets])
    true = mat_to_pose_vec(torch.stack([s[2] for s in snippets]), "euler")
    return Batch(tgt=tgt, srcs=srcs, K=K.expand(len(snippets), 3, 3)), true


def _under_read(true: torch.Tensor, gain: float = 0.5, t=(0.0, 0.0, 0.0)) -> PoseOutput:
    """PoseNet's stand-in answer: the true pose with its yaw at `gain`, translations t."""
    vec = true.clone()
    vec[..., YAW] *= gain
    vec[..., :3] = torch.tensor(t)
    return PoseOutput(pose_vec=vec, exp_masks=None)


def test_refinement_finds_the_turn_posenet_under_read():
    batch, true = _batch([_turning_snippet(0, 1.5)])
    system = _system()
    start = _under_read(true)
    refined = refine_poses(system, batch.tgt, batch.srcs, batch.K, start, steps=150, lr=1e-3)
    before = (start.pose_vec[..., YAW] - true[..., YAW]).abs().max()
    after = (refined[..., YAW] - true[..., YAW]).abs().max()
    assert before > math.radians(1.0)
    assert after < 0.1 * before, (math.degrees(before), math.degrees(after))
    assert torch.equal(refined[..., :3], start.pose_vec[..., :3])  # translations kept


def test_refinement_lowers_the_loss_and_moves_translations_only_when_asked():
    batch, true = _batch([_turning_snippet(1, 1.0)])
    system = _system()
    start = _under_read(true, t=(0.01, 0.0, 0.02))

    def loss(vec):
        disps = [d for d in system.disp_net(batch.tgt).disps]
        return float(system.photometric(batch.tgt, batch.srcs, batch.K, disps,
                                        pose_vec_to_mat(vec, "euler"), None)[0])

    rot = refine_poses(system, batch.tgt, batch.srcs, batch.K, start, steps=40)
    pose = refine_poses(system, batch.tgt, batch.srcs, batch.K, start, steps=40, what="pose")
    assert loss(rot) < loss(start.pose_vec) and loss(pose) < loss(start.pose_vec)
    assert torch.equal(rot[..., :3], start.pose_vec[..., :3])
    assert not torch.equal(pose[..., :3], start.pose_vec[..., :3])
    assert torch.equal(refine_poses(system, batch.tgt, batch.srcs, batch.K, start, steps=0),
                       start.pose_vec)
    with pytest.raises(ValueError, match="what"):
        refine_poses(system, batch.tgt, batch.srcs, batch.K, start, steps=1, what="depth")


def test_each_snippet_is_refined_as_if_it_were_alone():
    a, b = _turning_snippet(2, 1.5), _turning_snippet(3, -0.8)
    system = _system()
    both, true = _batch([a, b])
    start = _under_read(true, gain=0.3, t=(0.0, 0.0, 0.01))
    together = refine_poses(system, both.tgt, both.srcs, both.K, start, steps=20)
    for i, snippet in enumerate((a, b)):
        one, _ = _batch([snippet])
        alone = refine_poses(system, one.tgt, one.srcs, one.K,
                             PoseOutput(pose_vec=start.pose_vec[i:i + 1], exp_masks=None),
                             steps=20)
        torch.testing.assert_close(together[i:i + 1], alone, atol=1e-6, rtol=0)


def test_per_snippet_photometric_is_the_sum_of_the_snippets_own_losses():
    a, b = _turning_snippet(4, 1.0), _turning_snippet(5, 2.0)
    system = _system()
    both, true = _batch([a, b])
    T = pose_vec_to_mat(_under_read(true, t=(0.0, 0.0, 0.02)).pose_vec, "euler")
    disps = system.disp_net(both.tgt).disps

    def photometric(sl, per_snippet):
        return system.photometric(both.tgt[sl], both.srcs[sl], both.K[sl],
                                  [d[sl] for d in disps], T[sl], None,
                                  per_snippet=per_snippet)[0]

    alone = photometric(slice(0, 1), False) + photometric(slice(1, 2), False)
    torch.testing.assert_close(photometric(slice(None), True), alone)
    pooled = photometric(slice(None), False)
    assert not torch.allclose(pooled, alone)  # training's batch mean is another number


def test_eval_pose_refines_only_when_asked(kitti_odometry, tmp_path, make_checkpoint):
    ckpt = make_checkpoint(tmp_path / "m.pt", 5)
    root, _ = kitti_odometry
    common = ["--checkpoint", str(ckpt), "--kitti-odometry", str(root), "--sequences", "09",
              "--device", "cpu"]
    assert main(["eval-pose", *common, "--out", str(tmp_path / "raw")]) == 0
    assert main(["eval-pose", *common, "--out", str(tmp_path / "ref"),
                 "--refine-steps", "3"]) == 0
    raw, ref = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("raw", "ref"))
    assert "raw output" in raw["protocol"]["refinement"]
    assert "rotations refined" in ref["protocol"]["refinement"]
    assert (raw["protocol"]["refine_steps"], ref["protocol"]["refine_steps"]) == (0, 3)
    assert "3 Adam steps" in (tmp_path / "ref" / "table.md").read_text()
    yaw = [m["sequences"]["09"]["motion"]["axes"]["yaw"]["gain"] for m in (raw, ref)]
    assert yaw[0] != yaw[1]
    assert main(["eval-pose", *common, "--out", str(tmp_path / "read"),
                 "--pose-passes", "3"]) == 0
    read = json.loads((tmp_path / "read" / "metrics.json").read_text())
    assert "read 3 times" in read["protocol"]["refinement"]
    assert (raw["protocol"]["pose_passes"], read["protocol"]["pose_passes"]) == (1, 3)
    assert read["sequences"]["09"]["motion"]["axes"]["yaw"]["gain"] != yaw[0]


def test_eval_pose_reads_a_checkpoint_in_its_own_passes(kitti_odometry, tmp_path,
                                                        make_checkpoint):
    one = make_checkpoint(tmp_path / "one.pt", 5)
    two = make_checkpoint(tmp_path / "two.pt", 5, "bf_attention", "model.pose_passes=2")
    root, _ = kitti_odometry
    common = ["--kitti-odometry", str(root), "--sequences", "09", "--device", "cpu"]

    def protocol(ckpt, out, *extra):
        assert main(["eval-pose", "--checkpoint", str(ckpt), *common, "--out",
                     str(tmp_path / out), *extra]) == 0
        return json.loads((tmp_path / out / "metrics.json").read_text())["protocol"]

    default, asked = protocol(two, "default"), protocol(two, "asked", "--pose-passes", "2")
    assert (default["pose_passes"], default["model_pose_passes"]) == (2, 2)
    assert "as the model reads it" in default["refinement"]
    assert default["refinement"] == asked["refinement"]  # asked or not, the same reading
    single = protocol(two, "single", "--pose-passes", "1")
    assert single["pose_passes"] == 1 and "the paper's protocol" in single["refinement"]
    assert protocol(one, "plain")["pose_passes"] == 1
    same = [json.loads((tmp_path / d / "metrics.json").read_text())["sequences"]["09"]["snippet"]
            for d in ("default", "asked", "single")]
    assert same[0] == same[1] and same[0] != same[2]
    assert "translations from the first reading" in default["refinement"]


def test_circular_refinement_keeps_the_sideways_step_tied_to_the_turn():
    from egodepth.geometry import circular_sideways

    batch, true = _batch([_turning_snippet(4, 1.5)])
    system = _system()
    start = _under_read(true, t=(0.03, 0.0, 0.05))  # a sideways step of the wrong size
    refined = refine_poses(system, batch.tgt, batch.srcs, batch.K, start, steps=40,
                           sideways="circular")
    torch.testing.assert_close(refined, circular_sideways(refined, "euler"))
    assert (refined[..., 0] - start.pose_vec[..., 0]).abs().min() > 0.01
    torch.testing.assert_close(refined[..., 1:3], start.pose_vec[..., 1:3])
    free = refine_poses(system, batch.tgt, batch.srcs, batch.K, start, steps=40)
    assert not torch.allclose(free[..., 3:], refined[..., 3:])
