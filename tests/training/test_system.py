import math

import pytest
import torch
from torch import nn

from egodepth.config import Config
from egodepth.data.batch import Batch
from egodepth.evaluation.derotate import derotated_poses
from egodepth.geometry import pose_vec_to_mat, scale_intrinsics
from egodepth.models import DispOutput, PoseOutput, build_disp_net, build_pose_net
from egodepth.training.system import DepthPoseSystem

H, W = 64, 192
PLANE_Z = 5.0
TRUE_POSES = torch.tensor(
    [  # T_src_from_tgt of (t-1, t+1): [t, euler]
        [-0.25, 0.02, -0.4, 0.005, -0.02, 0.003],
        [0.3, -0.03, 0.5, -0.004, 0.015, -0.002],
    ]
)


def texture(x, y):
    """Smooth RGB texture on the plane, x, y in metres -> [3, ...] in [0, 1]."""
    two_pi = 2 * math.pi
    base = 0.5 + 0.2 * torch.sin(two_pi * x / 2.8) * torch.cos(two_pi * y / 2.0)
    return torch.stack(
        [
            base + 0.15 * torch.sin(two_pi * (x + y) / 3.6),
            base - 0.1 * torch.cos(two_pi * (x - 0.5 * y) / 2.4),
            base + 0.1 * torch.sin(two_pi * y / 1.6),
        ]
    )


def render(K, T_cam_from_tgt, h=H, w=W):
    """Image of the plane z = PLANE_Z (target frame) seen by a camera with pose T_cam_from_tgt,
    by exact ray-plane intersection: [3,h,w]."""
    v, u = torch.meshgrid(
        torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij"
    )
    rays = torch.linalg.inv(K) @ torch.stack([u, v, torch.ones_like(u)]).reshape(3, -1)
    R, t = T_cam_from_tgt[:3, :3], T_cam_from_tgt[:3, 3:]
    d_tgt, c_tgt = R.T @ rays, -R.T @ t  # ray direction and camera centre in the target frame
    lam = (PLANE_Z - c_tgt[2]) / d_tgt[2]
    p = c_tgt + lam * d_tgt
    return texture(p[0], p[1]).reshape(3, h, w).float()


def plane_scene(batch_size=2, scale=1):
    """Target and two sources of the textured plane, rendered at 64x192 / scale."""
    h, w = H // scale, W // scale
    K = torch.tensor([[100.0, 0, 95.5], [0, 100.0, 31.5], [0, 0, 1]], dtype=torch.float64)
    K = scale_intrinsics(K, 1 / scale, 1 / scale)
    T = pose_vec_to_mat(TRUE_POSES.double())
    tgt = render(K, torch.eye(4, dtype=torch.float64), h, w)
    srcs = torch.stack([render(K, T[s], h, w) for s in range(2)])
    return Batch(
        tgt=tgt.expand(batch_size, 3, h, w).clone(),
        srcs=srcs.expand(batch_size, 2, 3, h, w).clone(),
        K=K.float().expand(batch_size, 3, 3).clone(),
    )


class FixedDisp(nn.Module):
    """Stands in for DispNet: a constant disparity (a fronto-parallel plane) at 4 scales."""

    attention = False

    def __init__(self, depth):
        super().__init__()
        self.depth = depth

    def forward(self, img):
        b, _, h, w = img.shape
        sizes = [(h >> k, w >> k) for k in range(4)]
        return DispOutput(disps=[torch.full((b, 1, *s), 1 / self.depth) for s in sizes])


class FixedPose(nn.Module):
    """Stands in for PoseNet: fixed pose vectors (one row per source) and all-ones
    explainability masks."""

    explainability = True

    def __init__(self, pose_vec):
        super().__init__()
        self.pose_vec = pose_vec
        self.num_sources = len(pose_vec)

    def forward(self, tgt, srcs, *, with_masks=True):
        b, _, h, w = tgt.shape
        s = self.num_sources
        masks = [torch.ones(b, s, h >> k, w >> k) for k in range(4)]
        return PoseOutput(pose_vec=self.pose_vec.expand(b, s, 6), exp_masks=masks)


def test_true_depth_and_pose_reconstruct_the_target():
    batch = plane_scene()
    cfg = Config(variant="baseline")
    good = DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(TRUE_POSES), cfg)(batch)
    wrong_pose = TRUE_POSES.clone()
    wrong_pose[:, 0] += 0.2  # 0.2 m lateral error: 4 px at 5 m
    bad = DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(wrong_pose), cfg)(batch)
    bad_depth = DepthPoseSystem(FixedDisp(2.0), FixedPose(TRUE_POSES), cfg)(batch)

    # finest scale: residual is bilinear interpolation of the smooth texture only
    err_good = (good.photo_error.sum() / good.valid.sum()).item()
    err_bad = (bad.photo_error.sum() / bad.valid.sum()).item()
    assert err_good < 0.002
    assert err_bad > 20 * err_good
    # all 4 scales summed: coarser scales see fewer pixels per texture period, so their
    # interpolation residual grows (about 4x per scale), still far below a wrong pose
    assert good.terms["photometric"] < 0.06
    assert bad.terms["photometric"] > 5 * good.terms["photometric"]
    assert bad_depth.terms["photometric"] > 5 * good.terms["photometric"]
    # constant disparity and all-ones masks: those terms vanish exactly
    assert good.terms["smoothness"] == 0 and good.terms["mask_reg"] == 0
    assert torch.isclose(good.total, good.terms["photometric"])
    assert good.warped.shape == (2, 2, 3, H, W) and good.masks.shape == (2, 2, H, W)
    valid_frac = good.valid.mean().item()
    assert 0.6 < valid_frac < 1.0  # the moving cameras lose a border, not the image


def tiny_system(variant, **cfg_overrides):
    cfg = Config(variant=variant)
    cfg.model.width = 0.25
    for k, v in cfg_overrides.items():
        setattr(cfg.loss, k, v)
    torch.manual_seed(0)
    return DepthPoseSystem(build_disp_net(cfg), build_pose_net(cfg), cfg)


@pytest.mark.parametrize(
    "variant,terms",
    [
        ("baseline", {"photometric", "smoothness", "mask_reg"}),
        ("bf", {"photometric", "smoothness", "mask_reg", "bf"}),
        ("attention", {"photometric", "smoothness", "mask_reg"}),
        ("bf_attention", {"photometric", "smoothness", "mask_reg", "bf"}),
    ],
)
def test_terms_and_total_follow_eq_full(variant, terms):
    system = tiny_system(variant)
    out = system(plane_scene(1, scale=2))
    assert set(out.terms) == terms
    lw = system.cfg.loss
    lam = {
        "photometric": 1.0,
        "smoothness": lw.smooth_weight,
        "mask_reg": lw.mask_reg_weight,
        "bf": lw.bf_weight,
    }
    assert torch.isclose(out.total, sum(lam[k] * v for k, v in out.terms.items()))
    assert out.T_src_from_tgt.shape == (1, 2, 4, 4)
    assert out.warped.shape == (1, 2, 3, H // 2, W // 2)
    assert (out.T_tgt_from_src is not None) == ("bf" in terms)
    assert len(out.attention) == (6 if "attention" in variant else 0)
    if "attention" in variant:  # alpha is one map of the target, shared by both sources
        assert torch.equal(out.masks[:, 0], out.masks[:, 1])


def test_backward_poses_input_layout():
    # target slot <- I_s, slot s <- I_t, then the slots reversed, so I_t sits at offset -o_s;
    # read slot S-1-s
    system = tiny_system("bf")
    batch = plane_scene(1, scale=2)
    out = system(batch)
    t, s0, s1 = batch.tgt, batch.srcs[:, 0], batch.srcs[:, 1]
    for k, (target, sources, slot) in enumerate([(s0, [s1, t], 1), (s1, [t, s0], 0)]):
        T = system.pose_net(target, torch.stack(sources, 1)).T_src_from_tgt()[:, slot]
        assert torch.allclose(out.T_tgt_from_src[:, k], T, atol=1e-6)


@pytest.mark.parametrize("variant", ["baseline", "bf_attention"])
def test_gradients_reach_both_networks(variant):
    system = tiny_system(variant)
    batch = plane_scene(1, scale=2)
    system(batch).total.backward()
    for name, p in system.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    if variant == "bf_attention":
        assert any("gates" in n for n, _ in system.named_parameters())


def test_pose_passes_feed_the_loss_the_composed_reading_and_train_through_it():
    system = tiny_system("attention")
    system.cfg.loss.pose_passes = 2
    batch = plane_scene(1, scale=2)
    out = system(batch)
    with torch.no_grad():
        first = system.pose_net(batch.tgt, batch.srcs).pose_vec
        read = derotated_poses(system.pose_net, batch.tgt, batch.srcs, batch.K, first, passes=2)
    assert not torch.allclose(read, first, atol=1e-6)  # the second pass adds something
    torch.testing.assert_close(out.T_src_from_tgt, pose_vec_to_mat(read))
    # the translations stay the first reading's
    torch.testing.assert_close(out.T_src_from_tgt[..., :3, 3].detach(), first[..., :3],
                               atol=1e-12, rtol=1e-4)
    out.total.backward()
    for name, p in system.pose_net.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_upsampled_scales_compare_at_the_input_size():
    """loss.multiscale=upsample: every scale's disparity is warped at the input size, so a
    constant disparity gives each of the 4 scales the finest scale's L_p exactly, where
    downsampled scales see the coarser images' larger interpolation residual."""
    batch = plane_scene()

    def photometric(multiscale, num_scales=4, pose=TRUE_POSES):
        cfg = Config(variant="baseline")
        cfg.loss.multiscale, cfg.loss.num_scales = multiscale, num_scales
        out = DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(pose), cfg)(batch)
        return float(out.terms["photometric"])

    finest = photometric("upsample", num_scales=1)
    assert finest == pytest.approx(photometric("downsample", num_scales=1), rel=1e-6)
    assert photometric("upsample") == pytest.approx(4 * finest, rel=1e-5)
    assert photometric("downsample") > 2 * photometric("upsample")
    wrong_pose = TRUE_POSES.clone()
    wrong_pose[:, 0] += 0.2
    assert photometric("upsample", pose=wrong_pose) > 20 * photometric("upsample")


@pytest.mark.parametrize("variant", ["baseline", "attention"])
def test_upsampled_scales_train_every_scale_and_mask(variant):
    system = tiny_system(variant, multiscale="upsample")
    out = system(plane_scene(1, scale=2))
    out.total.backward()
    assert out.warped.shape[-2:] == (H // 2, W // 2)
    for name, p in system.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("variant", ["baseline", "bf", "attention", "bf_attention"])
def test_adam_steps_lower_the_loss(variant):
    system = tiny_system(variant)
    batch = plane_scene(1, scale=2)
    opt = torch.optim.Adam(system.parameters(), lr=2e-3)
    losses = []
    for _ in range(5):
        out = system(batch)
        opt.zero_grad()
        out.total.backward()
        opt.step()
        losses.append(out.total.item())
    with torch.no_grad():
        final = system(batch).total.item()
    assert final < 0.95 * losses[0], losses


def test_bf16_autocast_keeps_losses_in_float32():
    system = tiny_system("bf_attention")
    batch = plane_scene(1, scale=2)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = system(batch)
    assert out.total.dtype == torch.float32 and torch.isfinite(out.total)
    assert all(d.dtype == torch.float32 for d in out.disps)
    assert out.warped.dtype == torch.float32 and out.T_src_from_tgt.dtype == torch.float32


def test_mismatched_networks_raise():
    cfg = Config(variant="attention")
    cfg.model.width = 0.25
    plain = build_disp_net(Config(variant="baseline"))
    with pytest.raises(ValueError, match="disp_net"):
        DepthPoseSystem(plain, build_pose_net(cfg), cfg)
    system = tiny_system("baseline")
    bad = plane_scene(1, scale=2)
    bad.K = bad.K[:, :2]
    with pytest.raises(ValueError, match="batch.K"):
        system(bad)


def test_min_reprojection_and_automask_in_the_system():
    batch = plane_scene()
    cfg = Config(variant="baseline")
    cfg.loss.min_reprojection = True
    good = DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(TRUE_POSES), cfg)(batch)
    wrong_pose = TRUE_POSES.clone()
    wrong_pose[:, 0] += 0.2
    bad = DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(wrong_pose), cfg)(batch)
    assert bad.terms["photometric"] > 5 * good.terms["photometric"]
    # a camera that does not move: the unwarped sources explain every pixel, nothing is left
    cfg.loss.automask = True
    still = Batch(tgt=batch.tgt, srcs=batch.tgt[:, None].repeat(1, 2, 1, 1, 1), K=batch.K)
    out = DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(wrong_pose), cfg)(still)
    assert out.terms["photometric"] == 0
    # moving camera: the true motion keeps most pixels and beats the unwarped sources
    moving = DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(TRUE_POSES), cfg)(batch)
    assert 0 < moving.terms["photometric"] <= good.terms["photometric"] + 1e-6


def test_min_reprojection_trains_the_pose_of_every_source():
    """5-frame snippets: t-2 and t+2 are 0.3 brighter than the target, so t-1 or t+1 matches
    better at every pixel; t±2's poses must still get a gradient (one minimum over all four
    sources gives them exactly none)."""
    K = torch.tensor([[100.0, 0, 95.5], [0, 100.0, 31.5], [0, 0, 1]], dtype=torch.float64)
    poses = torch.cat([2 * TRUE_POSES[:1], TRUE_POSES, 2 * TRUE_POSES[1:]])  # t-2 .. t+2
    T = pose_vec_to_mat(poses.double())
    srcs = torch.stack([render(K, T[s]) for s in range(4)])
    srcs[[0, 3]] += 0.3
    batch = Batch(tgt=render(K, torch.eye(4, dtype=torch.float64))[None], srcs=srcs[None],
                  K=K.float()[None])
    cfg = Config(variant="baseline")
    cfg.data.snippet_length = 5
    cfg.loss.min_reprojection = True
    pose_vec = poses.clone().requires_grad_()
    out = DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(pose_vec), cfg)(batch)
    out.terms["photometric"].backward()
    assert (pose_vec.grad.abs().sum(1) > 0).all(), pose_vec.grad


def test_automask_needs_min_reprojection():
    cfg = Config(variant="baseline")
    cfg.loss.automask = True
    with pytest.raises(ValueError, match="min_reprojection"):
        DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(TRUE_POSES), cfg)


def test_normalized_depth_reconstructs_with_translations_in_mean_depth_units():
    """loss.normalize_depth: any depth scale warps as depth / mean, so the true pose with its
    translation divided by the mean depth reconstructs the target, whatever the disparity."""
    batch = plane_scene()
    cfg = Config(variant="baseline")
    cfg.loss.normalize_depth = True
    pose = TRUE_POSES.clone()
    pose[:, :3] /= PLANE_Z
    outs = [DepthPoseSystem(FixedDisp(z), FixedPose(pose), cfg)(batch) for z in (PLANE_Z, 0.1)]
    ref = DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(TRUE_POSES), Config(variant="baseline"))
    good = ref(batch).terms["photometric"]
    for out in outs:
        assert out.terms["photometric"] == pytest.approx(float(good), rel=1e-4)


def test_disparity_anchor_is_zero_in_the_sigmoids_middle_and_grows_towards_the_cap():
    batch = plane_scene()
    cfg = Config(variant="baseline")
    cfg.loss.disparity_anchor = 1.0
    pose = FixedPose(TRUE_POSES)
    middle = FixedDisp(1 / 5.01)  # disparity 5.01 = 0.01 + 10 / 2
    middle.alpha, middle.beta = 10.0, 0.01
    near_cap = FixedDisp(1 / 9.9)
    near_cap.alpha, near_cap.beta = 10.0, 0.01
    at_mid = DepthPoseSystem(middle, pose, cfg)(batch)
    at_cap = DepthPoseSystem(near_cap, pose, cfg)(batch)
    assert float(at_mid.terms["disparity_anchor"]) == pytest.approx(0.0, abs=1e-10)
    assert float(at_cap.terms["disparity_anchor"]) == pytest.approx(4 * math.log(9.9 / 5.01) ** 2)
    plain = DepthPoseSystem(middle, pose, Config(variant="baseline"))(batch)
    assert "disparity_anchor" not in plain.terms
    cfg.loss.disparity_anchor_level = 0.25  # zero at 0.01 + 10 / 4 instead
    quarter = FixedDisp(1 / 2.51)
    quarter.alpha, quarter.beta = 10.0, 0.01
    at_quarter = DepthPoseSystem(quarter, pose, cfg)(batch)
    assert float(at_quarter.terms["disparity_anchor"]) == pytest.approx(0.0, abs=1e-10)
    at_mid = DepthPoseSystem(middle, pose, cfg)(batch)
    assert float(at_mid.terms["disparity_anchor"]) == pytest.approx(4 * math.log(5.01 / 2.51) ** 2)


def test_disparity_ceiling_acts_only_near_the_cap_and_scales_the_whole_map():
    """loss.disparity_ceiling: an image whose top pixels are under the ceiling feels nothing;
    one whose top pixels are over it gets (log top - log ceiling)^2 and a gradient that is
    the same at every pixel per unit of log disparity (it scales the map), pointing down."""
    cfg = Config(variant="baseline")
    cfg.loss.disparity_ceiling = 1.0
    cfg.loss.disparity_ceiling_level = 0.5  # 0.01 + 10 / 2 = 5.01
    disp = FixedDisp(1.0)
    disp.alpha, disp.beta = 10.0, 0.01
    system = DepthPoseSystem(disp, FixedPose(TRUE_POSES), cfg)
    ratios = torch.tensor([1.0, 2.0]).repeat(1, 1, 4, 8)  # half the pixels 2x the others
    room = (2.0 * ratios).log().requires_grad_()  # top 4 < 5.01
    over = torch.cat([(2.0 * ratios), (4.0 * ratios)]).log().requires_grad_()  # top 4 and 8
    term = system._disparity_ceiling([room.exp()])
    assert term.item() == 0.0
    assert float(torch.autograd.grad(term, room)[0].abs().max()) == 0.0
    term = system._disparity_ceiling([over.exp()])
    assert term.item() == pytest.approx(math.log(8.0 / 5.01) ** 2 / 2)
    g = torch.autograd.grad(term, over)[0]
    assert float(g[0].abs().max()) == 0.0  # the first image has room
    assert torch.allclose(g[1], g[1].flatten()[0].expand_as(g[1])) and float(g[1, 0, 0, 0]) > 0
    assert "disparity_ceiling" not in DepthPoseSystem(
        disp, FixedPose(TRUE_POSES), Config(variant="baseline"))(plane_scene()).terms


def test_logit_barrier_is_zero_in_the_band_and_the_one_gradient_a_saturated_dispnet_has():
    """loss.logit_barrier: relu(|z| - level)^2 over DispNet's sigmoid inputs. A DispNet whose
    heads sit far past the sigmoid's floor (the collapse of docs/learning.md section 38) gets
    no gradient from the photometric loss; with the barrier it does, and Adam brings its
    logits back towards the band."""
    system = tiny_system("baseline", logit_barrier=1.0)
    z = torch.tensor([[-14.0, -12.0, 0.0, 11.0, 15.0]]).requires_grad_()  # the band: +-12
    term = system._logit_barrier([z])
    assert term.item() == pytest.approx((2.0**2 + 3.0**2) / 5)
    assert torch.autograd.grad(term, z)[0][0].tolist() == pytest.approx([-0.8, 0.0, 0.0, 0.0, 1.2])

    batch = plane_scene(1, scale=2)
    terms = system(batch).terms
    assert "logit_barrier" in terms and terms["logit_barrier"] == 0
    for head in system.disp_net.predict_disp:
        nn.init.constant_(head.bias, -1000.0)
    for barrier, moved in ((0.0, False), (1.0, True)):
        system.cfg.loss.logit_barrier = barrier
        system.zero_grad()
        system(batch).total.backward()
        grad = sum(float(p.grad.abs().sum()) for p in system.disp_net.parameters()
                   if p.grad is not None)
        assert (grad > 0) == moved, barrier
    optim = torch.optim.Adam(system.disp_net.parameters(), lr=1e-3)
    with torch.no_grad():
        before = float(system.disp_net(batch.tgt).logits[0].mean())
    for _ in range(3):
        optim.zero_grad()
        system(batch).total.backward()
        optim.step()
    with torch.no_grad():
        after = float(system.disp_net(batch.tgt).logits[0].mean())
    assert after > before + 3e-3  # at least the heads' biases' 3 x lr


def test_mirror_consistency_is_the_size_of_the_readings_half_difference():
    """The term is the L1 size of PoseNet's mirror_gap (summed over sources and numbers,
    averaged over the batch), enters the total with its weight, and is refused without
    model.pose_mirrored."""
    cfg = Config(variant="attention")
    cfg.model.width, cfg.model.pose_mirrored = 0.25, True
    cfg.model.pose_translation_scale = cfg.model.pose_rotation_scale = 1.0  # a visible gap
    batch = plane_scene(batch_size=2)
    torch.manual_seed(0)
    system = DepthPoseSystem(build_disp_net(cfg), build_pose_net(cfg), cfg)
    torch.manual_seed(1)
    base = system(batch)
    assert "mirror" not in base.terms
    cfg.loss.mirror_consistency = 2.0
    torch.manual_seed(1)
    out = system(batch)
    gap = system.pose_net(batch.tgt, batch.srcs).mirror_gap
    assert torch.isclose(out.terms["mirror"], gap.abs().sum((-1, -2)).mean())
    assert out.terms["mirror"].item() > 1e-4
    assert torch.isclose(out.total, base.total + 2.0 * out.terms["mirror"], atol=1e-6)
    cfg.model.pose_mirrored = False
    with pytest.raises(ValueError, match="pose_mirrored"):
        DepthPoseSystem(build_disp_net(cfg), build_pose_net(cfg), cfg)


class SeenBy(nn.Module):
    """Wraps a stand-in network and keeps the images it was given."""

    def __init__(self, net):
        super().__init__()
        self.net, self.seen = net, []
        self.attention = getattr(net, "attention", False)
        self.explainability = getattr(net, "explainability", False)
        self.num_sources = getattr(net, "num_sources", None)

    def forward(self, *images, **kwargs):
        self.seen.append(images)
        return self.net(*images, **kwargs)

