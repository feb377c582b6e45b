import pytest
import torch

from egodepth.config import Config
from egodepth.models import PoseNet, build_pose_net
from egodepth.models.blocks import normalize_image
from egodepth.models.pose_net import local_contrast, mirror_image


def n_params(m):
    return sum(p.numel() for p in m.parameters())


@pytest.mark.parametrize("hw", [(128, 416), (100, 300)])
def test_shapes_and_ranges(hw):
    torch.manual_seed(0)
    h, w = hw
    net = PoseNet(num_sources=2, explainability=True, width=0.25)
    out = net(torch.rand(2, 3, h, w), torch.rand(2, 2, 3, h, w))
    assert out.pose_vec.shape == (2, 2, 6)
    assert out.pose_vec.abs().max() < 0.1  # 0.01 * output: near-identity at init
    sizes = [(h, w), ((h + 1) // 2, (w + 1) // 2)]
    sizes += [((sizes[-1][0] + 1) // 2, (sizes[-1][1] + 1) // 2)]
    sizes += [((sizes[-1][0] + 1) // 2, (sizes[-1][1] + 1) // 2)]
    assert [tuple(m.shape) for m in out.exp_masks] == [(2, 2, *s) for s in sizes]
    for m in out.exp_masks:
        assert m.min() >= 0 and m.max() <= 1
    T = out.T_src_from_tgt()
    assert T.shape == (2, 2, 4, 4) and T.dtype == torch.float32
    assert torch.allclose(T[..., 3, :], torch.tensor([0.0, 0, 0, 1]).expand(2, 2, 4))


def test_rotation_dims_and_no_masks():
    net = PoseNet(num_sources=4, width=0.25, rotation="6d")
    out = net(torch.rand(1, 3, 64, 192), torch.rand(1, 4, 3, 64, 192))
    assert out.pose_vec.shape == (1, 4, 9) and out.exp_masks is None
    assert out.T_src_from_tgt().shape == (1, 4, 4, 4)
    exp = PoseNet(explainability=True, width=0.25)
    assert exp(torch.rand(1, 3, 32, 96), torch.rand(1, 2, 3, 32, 96),
               with_masks=False).exp_masks is None


def test_zero_head_predicts_identity():
    net = PoseNet(width=0.25)
    with torch.no_grad():
        net.pose_pred.weight.zero_()
    out = net(torch.rand(2, 3, 32, 96), torch.rand(2, 2, 3, 32, 96))
    assert torch.equal(out.T_src_from_tgt(), torch.eye(4).expand(2, 2, 4, 4))


def test_target_comes_first_in_the_stack():
    """With conv1 seeing only input channels 0-2, the output depends on tgt alone."""
    torch.manual_seed(0)
    net = PoseNet(width=0.25)
    with torch.no_grad():
        net.encoder[0][0].weight[:, 3:].zero_()
    tgt = torch.rand(1, 3, 32, 96)
    a = net(tgt, torch.rand(1, 2, 3, 32, 96)).pose_vec
    b = net(tgt, torch.rand(1, 2, 3, 32, 96)).pose_vec
    c = net(torch.rand(1, 3, 32, 96), torch.rand(1, 2, 3, 32, 96)).pose_vec
    assert torch.allclose(a, b) and not torch.allclose(a, c)


def test_parameter_counts():
    # SfmLearner-Pytorch's PoseExpNet(nb_ref_imgs=2) without and with output_exp.
    assert n_params(PoseNet()) == 1_590_668
    assert n_params(PoseNet(explainability=True)) == 3_340_388


def test_builder_maps_config():
    cfg = Config(variant="baseline")
    cfg.data.snippet_length = 5
    cfg.model.rotation = "quat"
    net = build_pose_net(cfg)
    assert net.num_sources == 4 and net.explainability and net.rotation == "quat"
    assert not build_pose_net(Config(variant="bf_attention")).explainability


def test_bad_input_raises():
    net = PoseNet(width=0.25)
    with pytest.raises(ValueError, match="srcs"):
        net(torch.rand(1, 3, 32, 96), torch.rand(1, 3, 3, 32, 96))
    with pytest.raises(ValueError, match="rotation"):
        PoseNet(rotation="rodrigues")


def test_translation_and_rotation_scales_apply_to_their_own_dims():
    torch.manual_seed(0)
    ref = PoseNet(width=0.25)
    scaled = PoseNet(width=0.25, translation_scale=0.02, rotation_scale=0.1)
    scaled.load_state_dict(ref.state_dict())
    tgt, srcs = torch.rand(1, 3, 32, 96), torch.rand(1, 2, 3, 32, 96)
    a, b = ref(tgt, srcs).pose_vec, scaled(tgt, srcs).pose_vec
    assert torch.allclose(b[..., :3], 2 * a[..., :3])
    assert torch.allclose(b[..., 3:], 10 * a[..., 3:])
    cfg = Config()
    cfg.model.pose_rotation_scale = 0.1
    assert build_pose_net(cfg).rotation_scale == 0.1
    with pytest.raises(ValueError, match="rotation_scale"):
        PoseNet(rotation_scale=0)


@pytest.mark.parametrize("rotation", ["euler", "6d", "quat"])
def test_mirrored_pose_net_is_mirror_equivariant_and_the_mean_of_both_readings(rotation):
    from egodepth.geometry.pose import MIRROR_SIGNS

    torch.manual_seed(0)
    kw = dict(num_sources=2, explainability=True, width=0.25, rotation=rotation,
              translation_scale=1.0, rotation_scale=1.0)  # outputs of order 1e-3, not 1e-5
    ref, net = PoseNet(**kw), PoseNet(**kw, mirrored=True)
    net.load_state_dict(ref.state_dict())
    tgt, srcs = torch.rand(2, 3, 32, 96), torch.rand(2, 2, 3, 32, 96)
    signs = torch.tensor(MIRROR_SIGNS[rotation])
    plain, mirror = ref(tgt, srcs), ref(tgt.flip(-1), srcs.flip(-1))
    out, out_flipped = net(tgt, srcs), net(tgt.flip(-1), srcs.flip(-1))
    # the flipped snippet gets the mirrored motion exactly; the plain network does not
    assert torch.allclose(out_flipped.pose_vec, signs * out.pose_vec, atol=1e-7)
    assert (mirror.pose_vec - signs * plain.pose_vec).abs().max() > 1e-4
    # it is the mean of the two readings
    mean = (plain.pose_vec + signs * mirror.pose_vec) / 2
    assert torch.allclose(out.pose_vec, mean, atol=1e-7)
    # and mirror_gap gives the two readings back
    assert torch.allclose(out.pose_vec + out.mirror_gap, plain.pose_vec, atol=1e-7)
    assert torch.allclose(out.pose_vec - out.mirror_gap, signs * mirror.pose_vec, atol=1e-7)
    assert plain.mirror_gap is None
    for m, n in zip(plain.exp_masks, out.exp_masks, strict=True):  # masks: the plain input
        assert torch.allclose(m, n, atol=1e-7)
    out.pose_vec.sum().backward()
    assert net.encoder[0][0].weight.grad.abs().sum() > 0
    cfg = Config()
    cfg.model.pose_mirrored = True
    assert build_pose_net(cfg).mirrored


def test_mirror_image_flips_about_the_centre():
    ramp = torch.arange(96, dtype=torch.float32).expand(2, 3, 8, 96).contiguous()  # value = u
    assert torch.equal(mirror_image(ramp), ramp.flip(-1))


def test_local_contrast_cancels_a_surfaces_light_and_commutes_with_the_mirror():
    torch.manual_seed(0)
    texture = 0.1 + 0.5 * torch.rand(1, 3, 40, 60)
    lit, dim = texture * 1.6, texture * 0.5  # one surface under two lights
    torch.testing.assert_close(local_contrast(lit), local_contrast(dim), atol=0.02, rtol=0.02)
    assert (normalize_image(lit) - normalize_image(dim)).abs().mean() > 0.5  # plain inputs differ
    out = local_contrast(texture)
    assert abs(float(out.mean())) < 0.05 and 0.8 < float(out.std()) < 1.1
    torch.testing.assert_close(local_contrast(texture.flip(-1)), out.flip(-1))
    # the separable passes are the 9 x 9 window mean, borders included
    def window_mean(t):
        return torch.nn.functional.avg_pool2d(t, 9, stride=1, padding=4, count_include_pad=False)

    centred = texture - window_mean(texture)
    torch.testing.assert_close(out, centred / window_mean(centred.square()).add(1e-4).sqrt())
    flat = torch.full((1, 3, 20, 20), 0.7)  # no texture: no signal, not noise blown up
    assert float(local_contrast(flat).abs().max()) < 1e-3


def test_local_contrast_input_keeps_the_mirror_exact_and_is_built_from_the_config():
    from egodepth.geometry.pose import MIRROR_SIGNS

    torch.manual_seed(0)
    net = PoseNet(num_sources=2, width=0.25, mirrored=True, input_norm="local_contrast",
                  translation_scale=1.0, rotation_scale=1.0)
    tgt, srcs = torch.rand(2, 3, 32, 96), torch.rand(2, 2, 3, 32, 96)
    out, flipped = net(tgt, srcs), net(tgt.flip(-1), srcs.flip(-1))
    signs = torch.tensor(MIRROR_SIGNS["euler"])
    assert torch.allclose(flipped.pose_vec, signs * out.pose_vec, atol=1e-6)
    # a gain on every frame leaves the reading nearly as it is; the plain input does not
    plain = PoseNet(num_sources=2, width=0.25, translation_scale=1.0, rotation_scale=1.0)
    plain.load_state_dict(net.state_dict())
    gained = net(tgt * 0.6, srcs * 0.6).pose_vec
    assert (gained - out.pose_vec).abs().max() < 0.2 * (plain(tgt * 0.6, srcs * 0.6).pose_vec
                                                      - plain(tgt, srcs).pose_vec).abs().max()
    cfg = Config()
    cfg.model.pose_input_norm = "local_contrast"
    cfg.model.pose_contrast_window = 25
    built = build_pose_net(cfg)
    assert built.input_norm == "local_contrast"
    assert built.contrast_window == 25
    # the window it reads with is the configured one
    pool = torch.nn.functional.avg_pool2d
    x = torch.rand(1, 15, 32, 96)
    centred = x - pool(x, 25, stride=1, padding=12, count_include_pad=False)
    spread = pool(centred.square(), 25, stride=1, padding=12, count_include_pad=False)
    torch.testing.assert_close(built._normalized(x), centred / spread.add(0.01**2).sqrt())
    # a higher floor damps faint texture: less contrast where the spread is under it
    faint = 0.5 + 0.01 * torch.rand(1, 3, 32, 96)
    assert float(local_contrast(faint, floor=0.05).std()) < 0.5 * float(local_contrast(faint).std())
    with pytest.raises(ValueError, match="input_norm"):
        PoseNet(input_norm="grey")
    with pytest.raises(ValueError, match="contrast_window"):
        PoseNet(input_norm="local_contrast", contrast_window=10)

