import math

import pytest
import torch
from torch import nn

from egodepth.config import Config
from egodepth.data.batch import Batch
from egodepth.evaluation.derotate import derotated_poses
from egodepth.geometry import hidden_in_source, inverse_warp, pose_vec_to_mat, scale_intrinsics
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


@pytest.mark.parametrize(
    "mode, layouts",
    [
        # swap: target slot <- I_s, slot s <- I_t, the others in place; read slot s
        ("swap", lambda t, s0, s1: [(s0, [t, s1], 0), (s1, [s0, t], 1)]),
        # mirror: then the slots reversed, so I_t sits at offset -o_s; read slot S-1-s
        ("mirror", lambda t, s0, s1: [(s0, [s1, t], 1), (s1, [t, s0], 0)]),
    ],
)
def test_backward_poses_input_layout(mode, layouts):
    system = tiny_system("bf", bf_input=mode)
    batch = plane_scene(1, scale=2)
    out = system(batch)
    t, s0, s1 = batch.tgt, batch.srcs[:, 0], batch.srcs[:, 1]
    for k, (target, sources, slot) in enumerate(layouts(t, s0, s1)):
        T = system.pose_net(target, torch.stack(sources, 1)).T_src_from_tgt()[:, slot]
        assert torch.allclose(out.T_tgt_from_src[:, k], T, atol=1e-6)


def test_backward_poses_default_to_mirror_and_differ_from_swap():
    system = tiny_system("bf")
    assert system.cfg.loss.bf_input == "mirror"
    batch = plane_scene(1, scale=2)
    mirrored = system(batch).T_tgt_from_src
    system.cfg.loss.bf_input = "swap"
    assert not torch.allclose(system(batch).T_tgt_from_src, mirrored, atol=1e-6)


@pytest.mark.parametrize("variant", ["baseline", "bf_attention"])
def test_gradients_reach_both_networks(variant):
    system = tiny_system(variant)
    batch = plane_scene(1, scale=2)
    system(batch).total.backward()
    for name, p in system.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    if variant == "bf_attention":
        assert any("gates" in n for n, _ in system.named_parameters())


@pytest.mark.parametrize("translation", ["first", "last"])
def test_pose_passes_feed_the_loss_the_composed_reading_and_train_through_it(translation):
    system = tiny_system("attention")
    system.cfg.loss.pose_passes = 2
    system.cfg.model.pose_pass_translation = translation
    batch = plane_scene(1, scale=2)
    out = system(batch)
    with torch.no_grad():
        first = system.pose_net(batch.tgt, batch.srcs).pose_vec
        read, other = (derotated_poses(system.pose_net, batch.tgt, batch.srcs, batch.K, first,
                                       passes=2, translation=t)
                       for t in (translation, {"first": "last", "last": "first"}[translation]))
    assert not torch.allclose(read, first, atol=1e-6)  # the second pass adds something
    torch.testing.assert_close(out.T_src_from_tgt, pose_vec_to_mat(read))
    # the untrained translations are ~1e-5: told apart at a tolerance below their difference
    t_out = out.T_src_from_tgt[..., :3, 3].detach()
    torch.testing.assert_close(t_out, read[..., :3], atol=1e-12, rtol=1e-4)
    assert not torch.allclose(t_out, other[..., :3], atol=1e-12, rtol=1e-4)
    out.total.backward()
    for name, p in system.pose_net.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_lateral_term_is_the_sideways_share_and_pulls_only_sideways():
    batch = plane_scene()
    cfg = Config(variant="baseline")
    cfg.loss.lateral_weight = 2.0
    pose = TRUE_POSES.clone().requires_grad_(True)
    out = DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(pose), cfg)(batch)
    t = pose_vec_to_mat(TRUE_POSES.double())[:, :3, 3]
    expected = (t[:, 0] ** 2 / (t[:, 2] ** 2 + 1e-4)).mean()
    assert out.terms["lateral"].item() == pytest.approx(float(expected), rel=1e-5)
    out.terms["lateral"].backward()
    assert pose.grad[:, 0].abs().min() > 0 and pose.grad[:, 2].abs().max() < 1e-6
    plain = DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(TRUE_POSES), Config(variant="baseline"))
    assert "lateral" not in plain(batch).terms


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


def test_geometric_anchor_moves_the_level_only():
    """loss.disparity_anchor_mean: on a map of disparities 1 and 4 the arithmetic anchor holds
    the mean 2.5 and the geometric one exp(mean log) = 2. Per unit of log disparity the
    geometric anchor's gradient is the same at every pixel (it scales the map, which
    normalize_depth does not see); the arithmetic one's grows with the disparity."""
    cfg = Config(variant="baseline")
    cfg.loss.disparity_anchor = 1.0
    cfg.loss.disparity_anchor_level = 0.25  # 0.01 + 10 / 4 = 2.51
    disp = FixedDisp(1.0)
    disp.alpha, disp.beta = 10.0, 0.01
    log_d = torch.tensor([0.0, math.log(4.0)]).repeat(2, 1, 4, 8).requires_grad_()
    value, grad = {}, {}
    for mean in ("arithmetic", "geometric"):
        cfg.loss.disparity_anchor_mean = mean
        system = DepthPoseSystem(disp, FixedPose(TRUE_POSES), cfg)
        term = system._disparity_anchor([log_d.exp()])
        value[mean] = term.item()
        grad[mean] = torch.autograd.grad(term, log_d)[0]
    assert value["arithmetic"] == pytest.approx(math.log(2.5 / 2.51) ** 2)
    assert value["geometric"] == pytest.approx(math.log(2.0 / 2.51) ** 2)
    g = grad["geometric"]
    assert torch.allclose(g, g.flatten()[0].expand_as(g)) and float(g.flatten()[0]) < 0
    a = grad["arithmetic"][..., 1] / grad["arithmetic"][..., 0]
    assert torch.allclose(a, torch.full_like(a, 4.0))


def test_disparity_ceiling_acts_only_near_the_cap_and_scales_the_whole_map():
    """loss.disparity_ceiling: an image whose top pixels are under the ceiling feels nothing;
    one whose top pixels are over it gets (log top - log ceiling)^2 and a gradient that is
    the same at every pixel per unit of log disparity (it scales the map), pointing down."""
    cfg = Config(variant="baseline")
    cfg.loss.disparity_ceiling = 1.0
    cfg.loss.disparity_ceiling_level = 0.5  # 0.01 + 10 / 2 = 5.01
    cfg.loss.disparity_ceiling_quantile = 1.0  # the largest pixel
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
    system = tiny_system("baseline", logit_barrier=1.0, logit_barrier_level=6.0)
    z = torch.tensor([[-8.0, -6.0, 0.0, 5.0, 9.0]]).requires_grad_()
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


def test_turn_sources_is_rotate_sources_for_a_batch_and_the_exact_turned_view():
    """The batched turn is the dataset's `rotate_sources`, and both are the view of a camera
    turned by that yaw, rendered exactly (the plane: exact ray-plane intersection)."""
    from egodepth.data import transforms
    from egodepth.training.system import turn_sources

    batch = plane_scene(batch_size=1)
    angle = torch.tensor([[0.02, -0.015]])
    turned = turn_sources(batch.srcs, batch.K, angle)[0]
    images = torch.cat([batch.tgt, batch.srcs[0]])
    expected, _ = transforms.rotate_sources(images, batch.K[0], angle[0].tolist())
    assert torch.allclose(turned, expected[1:], atol=1e-5)
    K = batch.K[0].double()
    T = pose_vec_to_mat(TRUE_POSES.double())
    for s in range(2):
        R = transforms.yaw_matrix(float(angle[0, s])).double()
        exact = render(K, R @ T[s])
        inner = (slice(None), slice(4, -4), slice(8, -8))  # the border is padded, not seen
        assert (turned[s][inner] - exact[inner]).abs().mean() < 2e-3


def test_turn_consistency_measures_how_far_the_rotations_miss_the_known_turns():
    """A PoseNet that ignores its input misses every turn whole: the term is the sum over
    sources of 2 sin(|turn| / 2) (offsets -1, +1 turn by -rate, +rate); one that follows the turns
    exactly scores 0; the term's gradient reaches PoseNet only through the turned reading."""
    batch = plane_scene(batch_size=3)
    still = torch.zeros(2, 6)
    cfg = Config(variant="baseline")
    cfg.loss.turn_consistency, cfg.loss.turn_consistency_deg = 1.0, 2.0
    system = DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(still), cfg)
    T_fwd = pose_vec_to_mat(still.expand(3, 2, 6))
    torch.manual_seed(0)
    rate = (torch.rand(3, 1) * 2 - 1) * math.radians(2.0)
    torch.manual_seed(0)
    term = system.turn_consistency(batch.tgt, batch.srcs, batch.K, T_fwd)
    assert torch.isclose(term, (2 * 2 * (rate.abs() / 2).sin()).mean(), atol=1e-6)
    assert term > 0.01

    class Follows(nn.Module):
        """Reads the turn off the inputs the way turn_consistency makes them (its rate)."""

        explainability, num_sources = True, 2

        def forward(self, tgt, srcs, *, with_masks=True):
            turned = not torch.equal(srcs, batch.srcs)
            yaw = (rate * torch.tensor([-1.0, 1.0])) if turned else torch.zeros(3, 2)
            vec = torch.zeros(3, 2, 6)
            vec[..., 4] = yaw  # euler [rx, ry, rz]: ry is the yaw
            return PoseOutput(pose_vec=vec, exp_masks=None)

    torch.manual_seed(0)
    follows = DepthPoseSystem(FixedDisp(PLANE_Z), Follows(), cfg)
    assert follows.turn_consistency(batch.tgt, batch.srcs, batch.K, T_fwd) < 1e-5

    trained = tiny_system("baseline", turn_consistency=1.0)
    out = trained(Batch(tgt=batch.tgt[:1, :, :, :64], srcs=batch.srcs[:1, ..., :64],
                        K=batch.K[:1]))
    assert "turn" in out.terms
    grads = torch.autograd.grad(out.terms["turn"], list(trained.pose_net.parameters()),
                                allow_unused=True)
    assert any(g is not None and g.abs().sum() > 0 for g in grads)
    trained.eval()
    with torch.no_grad():
        assert "turn" not in trained(Batch(tgt=batch.tgt[:1], srcs=batch.srcs[:1],
                                           K=batch.K[:1])).terms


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


def test_relight_gain_reaches_the_networks_only():
    batch = plane_scene()
    cfg = Config(variant="baseline")
    disp, pose = SeenBy(FixedDisp(PLANE_Z)), SeenBy(FixedPose(TRUE_POSES))
    plain = DepthPoseSystem(disp, pose, cfg)(batch)
    gain = torch.linspace(0.6, 1.6, W).expand(2, 1, H, W)
    lit_batch = Batch(tgt=batch.tgt, srcs=batch.srcs, K=batch.K, net_gain=gain)
    lit = DepthPoseSystem(disp, pose, cfg)(lit_batch)
    # the networks saw the relit frames, clipped as an exposure would be ...
    torch.testing.assert_close(disp.seen[1][0], (batch.tgt * gain).clamp(0, 1))
    torch.testing.assert_close(pose.seen[1][1], (batch.srcs * gain[:, None]).clamp(0, 1))
    assert torch.equal(disp.seen[0][0], batch.tgt)
    # ... and the loss compared the frames as recorded: same answers, same loss
    assert torch.equal(plain.total, lit.total) and torch.equal(plain.warped, lit.warped)
    ones = Batch(tgt=batch.tgt, srcs=batch.srcs, K=batch.K, net_gain=torch.ones(2, 1, H, W))
    assert torch.equal(DepthPoseSystem(disp, pose, cfg)(ones).total, plain.total)


def test_posenets_view_with_a_mover_reaches_posenet_only():
    batch = plane_scene()
    cfg = Config(variant="baseline")
    disp, pose = SeenBy(FixedDisp(PLANE_Z)), SeenBy(FixedPose(TRUE_POSES))
    plain = DepthPoseSystem(disp, pose, cfg)(batch)
    frames = torch.cat([batch.tgt[:, None], batch.srcs], 1)
    view = frames.clone()
    view[..., 2:6, 3:9] = 0.5  # a patch in every frame
    moved = DepthPoseSystem(disp, pose, cfg)(
        Batch(tgt=batch.tgt, srcs=batch.srcs, K=batch.K, pose_frames=view))
    assert torch.equal(pose.seen[1][0], view[:, 0]) and torch.equal(pose.seen[1][1], view[:, 1:])
    assert torch.equal(disp.seen[1][0], batch.tgt)  # DispNet: the target as recorded
    # the loss compared the frames as recorded (the stand-in PoseNet ignores its input)
    assert torch.equal(plain.total, moved.total) and torch.equal(plain.warped, moved.warped)


class NoDisp(nn.Module):
    """A DispNet that must not run (loss.true_depth puts the true depth in its place)."""

    attention = True

    def forward(self, img):
        raise AssertionError("DispNet ran under loss.true_depth")


def with_truth(batch, depth=PLANE_Z, moving=None):
    b, _, h, w = batch.tgt.shape
    gt = torch.full((b, 1, h, w), depth)
    return Batch(tgt=batch.tgt, srcs=batch.srcs, K=batch.K, gt_depth=gt,
                 moving_mask=moving if moving is not None else torch.zeros(b, 1, h, w))


@pytest.mark.parametrize("normalize", [False, True])
def test_true_depth_is_dispnets_place_taken_by_the_truth(normalize):
    """loss.true_depth: L_p is the one a DispNet predicting the true depth gives (translations
    in mean-depth units under normalize_depth), DispNet does not run, and only L_p is left."""
    batch = with_truth(plane_scene())
    cfg = Config(variant="attention")
    cfg.loss.true_depth = True
    cfg.loss.normalize_depth = normalize
    pose = TRUE_POSES.clone()
    if normalize:
        pose[:, :3] /= PLANE_Z
    out = DepthPoseSystem(NoDisp(), FixedPose(pose), cfg)(batch)
    ref = DepthPoseSystem(FixedDisp(PLANE_Z), FixedPose(TRUE_POSES), Config(variant="baseline"))
    assert set(out.terms) == {"photometric"}
    assert out.total == out.terms["photometric"]
    assert float(out.terms["photometric"]) == pytest.approx(
        float(ref(batch).terms["photometric"]), rel=1e-4)
    assert out.attention == [] and len(out.disps) == 4
    assert out.disps[3].shape[-2:] == (H // 8, W // 8)


def test_true_depth_masks_the_moving_objects_and_puts_the_sky_far():
    batch = plane_scene()
    moving = torch.zeros(2, 1, H, W)
    moving[:, :, 20:40, 50:90] = 1
    gt = torch.full((2, 1, H, W), PLANE_Z)
    gt[:, :, :8] = 0  # no ground truth: the sky
    batch = Batch(tgt=batch.tgt, srcs=batch.srcs, K=batch.K, gt_depth=gt, moving_mask=moving)
    cfg = Config(variant="attention")
    cfg.loss.true_depth = True
    cfg.loss.normalize_depth = True
    system = DepthPoseSystem(NoDisp(), FixedPose(TRUE_POSES), cfg)
    disps, masks = system.true_disparities(batch, [(H, W), (H // 2, W // 2)])
    # the unit is the mean depth of the pixels with ground truth (here PLANE_Z)
    assert torch.allclose(disps[0][:, :, 8:], torch.ones(1))
    assert torch.allclose(disps[0][:, :, :8], torch.tensor(PLANE_Z / 1000.0))
    assert masks[0].shape == (2, 1, 1, H, W) and masks[1].shape == (2, 1, 1, H // 2, W // 2)
    assert torch.equal(masks[0][:, 0], 1 - moving)
    out = system(batch)
    assert float(out.masks[:, :, 20:40, 50:90].abs().sum()) == 0
    assert float(out.masks[:, :, 45:, :].min()) == 1


def test_true_occlusion_masks_what_a_nearer_surface_hides_in_each_source():
    """loss.true_occlusion: per source, the static mask times 1 - hidden_in_source of the
    true depth and motion; a box 2 m in front of the plane hides a strip of it beside the box,
    on the side each source's sideways motion moves the box to."""
    plain = plane_scene()
    gt = torch.full((2, 1, H, W), PLANE_Z)
    gt[:, :, 20:44, 80:110] = 2.0
    moving = torch.zeros(2, 1, H, W)
    moving[:, :, :4] = 1
    T = pose_vec_to_mat(TRUE_POSES, "euler").float()[None].expand(2, -1, -1, -1)
    batch = Batch(tgt=plain.tgt, srcs=plain.srcs, K=plain.K, gt_depth=gt, moving_mask=moving,
                  gt_T_src_from_tgt=T)
    cfg = Config(variant="attention")
    cfg.loss.true_depth = True
    cfg.loss.true_occlusion = True
    system = DepthPoseSystem(NoDisp(), FixedPose(TRUE_POSES), cfg)
    _, masks = system.true_disparities(batch, [(H, W), (H // 2, W // 2)])
    assert masks[0].shape == (2, 2, 1, H, W) and masks[1].shape == (2, 2, 1, H // 2, W // 2)
    for s in range(2):
        hidden = hidden_in_source(gt, T[:, s], plain.K.float())
        assert 0 < hidden.sum() < 0.1 * hidden.numel()
        torch.testing.assert_close(masks[0][:, s], (1 - moving) * (1 - hidden))
    # the sources move the box opposite ways, so different strips are hidden
    assert not torch.equal(masks[0][:, 0], masks[0][:, 1])
    assert system(batch).total.isfinite()
    cfg.loss.true_depth = False
    with pytest.raises(ValueError, match="true_occlusion, true_residual_drop and "):
        DepthPoseSystem(NoDisp(), FixedPose(TRUE_POSES), cfg)


def test_true_residual_drop_masks_the_pixels_the_truth_explains_worst():
    """loss.true_residual_drop = 0.1: per source, the tenth of the in-view pixels whose L1 at
    the true depth and motion is largest is masked; a patch painted over one source's view
    of the plane is what no pose explains, and it is what goes."""
    plain = plane_scene()
    srcs = plain.srcs.clone()
    srcs[:, 0, :, 10:30, 40:100] = 1.0  # 20 x 60 = 10 % of the pixels, in view of source 0
    T = pose_vec_to_mat(TRUE_POSES, "euler").float()[None].expand(2, -1, -1, -1)
    batch = Batch(tgt=plain.tgt, srcs=srcs, K=plain.K, gt_depth=torch.full((2, 1, H, W), PLANE_Z),
                  moving_mask=torch.zeros(2, 1, H, W), gt_T_src_from_tgt=T)
    cfg = Config(variant="attention")
    cfg.loss.true_depth = True
    cfg.loss.true_residual_drop = 0.1
    system = DepthPoseSystem(NoDisp(), FixedPose(TRUE_POSES), cfg)
    _, masks = system.true_disparities(batch, [(H, W)])
    warped, valid = inverse_warp(srcs[:, 0], batch.gt_depth, T[:, 0], plain.K.float())
    painted = (warped - plain.tgt).abs().mean(1, keepdim=True) > 0.2
    dropped = (masks[0][:, 0] == 0) & (valid > 0)
    assert painted.sum() > 0.05 * painted.numel()
    # nearly all that is dropped is the patch, and a tenth of the in-view pixels goes
    assert (dropped & painted).sum() >= 0.9 * dropped.sum()
    assert float(dropped.sum()) == pytest.approx(0.1 * float(valid.sum()), rel=0.02)


def test_true_depth_blur_smooths_the_edges_and_keeps_flat_regions():
    batch = plane_scene()
    gt = torch.full((2, 1, H, W), PLANE_Z)
    gt[:, :, :, 100:] = 2 * PLANE_Z  # a step in depth at column 100
    batch = Batch(tgt=batch.tgt, srcs=batch.srcs, K=batch.K, gt_depth=gt,
                  moving_mask=torch.zeros(2, 1, H, W))
    cfg = Config(variant="attention")
    cfg.loss.true_depth = True
    cfg.loss.normalize_depth = False
    cfg.loss.true_depth_blur = 5
    disp = DepthPoseSystem(NoDisp(), FixedPose(TRUE_POSES), cfg).true_disparities(
        batch, [(H, W)])[0][0]
    torch.testing.assert_close(disp[..., :97], torch.full_like(disp[..., :97], 1 / PLANE_Z))
    torch.testing.assert_close(disp[..., 103:], torch.full_like(disp[..., 103:], 0.5 / PLANE_Z))
    # across the step the box mixes the two: 3 of 5 near, 2 of 5 far at column 99
    assert float(disp[0, 0, 30, 99]) == pytest.approx((3 / PLANE_Z + 2 * 0.5 / PLANE_Z) / 5)
    cfg.loss.true_depth_blur = 4
    with pytest.raises(ValueError, match="true_depth_blur: expected an odd width, got 4"):
        DepthPoseSystem(NoDisp(), FixedPose(TRUE_POSES), cfg)


def test_true_depth_trains_posenet_alone_and_needs_the_truth():
    system = tiny_system("attention", true_depth=True)
    batch = with_truth(plane_scene())
    system(batch).total.backward()
    assert all(p.grad is None for p in system.disp_net.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0
               for p in system.pose_net.parameters())
    with pytest.raises(ValueError, match="loss.true_depth: the batch has no gt_depth"):
        system(plane_scene())
