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


def test_zero_initialised_head_predicts_the_identity_and_still_learns():
    import torch

    from egodepth.models import PoseNet

    torch.manual_seed(0)
    net = PoseNet(num_sources=2, width=0.25, rotation_scale=1.0, zero_init_head=True)
    tgt, srcs = torch.rand(2, 3, 32, 64), torch.rand(2, 2, 3, 32, 64)
    out = net(tgt, srcs)
    assert torch.equal(out.pose_vec, torch.zeros_like(out.pose_vec))
    out.pose_vec.sum().backward()
    assert net.pose_pred.weight.grad.abs().sum() > 0


@pytest.mark.parametrize("mode", ["rotation", "all"])
def test_zero_reference_gives_the_identity_without_motion_and_keeps_the_rest(mode):
    torch.manual_seed(0)
    ref = PoseNet(num_sources=4, explainability=True, width=0.25)
    net = PoseNet(num_sources=4, explainability=True, width=0.25, zero_reference=mode)
    net.load_state_dict(ref.state_dict())
    tgt, srcs = torch.rand(2, 3, 32, 96), torch.rand(2, 4, 3, 32, 96)
    still = net(tgt, tgt.unsqueeze(1).repeat(1, 4, 1, 1, 1)).pose_vec
    plain_still = ref(tgt, tgt.unsqueeze(1).repeat(1, 4, 1, 1, 1)).pose_vec
    assert plain_still[..., 3:].abs().min() > 0  # without it, the place alone answers
    assert torch.allclose(still[..., 3:], torch.zeros_like(still[..., 3:]), atol=1e-7)
    a, b = ref(tgt, srcs), net(tgt, srcs)
    kept = 3 if mode == "rotation" else 0
    assert torch.allclose(b.pose_vec[..., :kept], a.pose_vec[..., :kept], atol=1e-6)
    assert torch.allclose(b.pose_vec, a.pose_vec - torch.cat(
        [torch.zeros_like(plain_still[..., :kept]), plain_still[..., kept:]], -1), atol=1e-6)
    for m, n in zip(a.exp_masks, b.exp_masks, strict=True):  # masks see the real input only
        assert torch.allclose(m, n, atol=1e-6)
    b.pose_vec.sum().backward()
    assert net.encoder[0][0].weight.grad.abs().sum() > 0
    cfg = Config()
    cfg.model.pose_zero_reference = mode
    assert build_pose_net(cfg).zero_reference == mode
    with pytest.raises(ValueError, match="zero_reference"):
        PoseNet(zero_reference="yes")


@pytest.mark.parametrize("zero_reference", ["none", "rotation"])
def test_reversed_rotation_reads_both_orders_the_same_and_keeps_the_translation(zero_reference):
    torch.manual_seed(0)
    kw = dict(num_sources=4, explainability=True, width=0.25, zero_reference=zero_reference,
              translation_scale=1.0, rotation_scale=1.0)  # outputs of order 1e-3, not 1e-5
    ref, net = PoseNet(**kw), PoseNet(**kw, reversed_rotation=True)
    net.load_state_dict(ref.state_dict())
    tgt, srcs = torch.rand(2, 3, 32, 96), torch.rand(2, 4, 3, 32, 96)
    a, b, back = ref(tgt, srcs), net(tgt, srcs), net(tgt, srcs.flip(1))
    # the same frames in either order get the same rotations, slot by slot
    assert torch.allclose(back.pose_vec[..., 3:].flip(1), b.pose_vec[..., 3:], atol=1e-7)
    assert (a.pose_vec[..., 3:] - b.pose_vec[..., 3:]).abs().max() > 1e-4
    # they are the mean of the forward and the backward reading
    plain_back = ref(tgt, srcs.flip(1)).pose_vec[..., 3:].flip(1)
    mean = (a.pose_vec[..., 3:] + plain_back) / 2
    # (with zero_reference, ref's two readings each carry the reference of their own slots)
    assert torch.allclose(b.pose_vec[..., 3:], mean, atol=1e-7)
    assert torch.allclose(b.pose_vec[..., :3], a.pose_vec[..., :3], atol=1e-7)
    for m, n in zip(a.exp_masks, b.exp_masks, strict=True):  # masks see the forward input only
        assert torch.allclose(m, n, atol=1e-7)
    b.pose_vec[..., 3:].sum().backward()
    assert net.encoder[0][0].weight.grad.abs().sum() > 0
    cfg = Config()
    cfg.model.pose_reversed_rotation = True
    assert build_pose_net(cfg).reversed_rotation


@pytest.mark.parametrize("rotation", ["euler", "quat", "axis_angle"])
def test_circular_sideways_derives_tx_from_the_turn_and_keeps_the_rest(rotation):
    from egodepth.evaluation.motion_prior import circular_steps

    torch.manual_seed(0)
    kw = dict(num_sources=2, width=0.25, rotation=rotation, translation_scale=1.0,
              rotation_scale=1.0)
    ref, net = PoseNet(**kw), PoseNet(**kw, sideways="circular")
    net.load_state_dict(ref.state_dict())
    tgt, srcs = torch.rand(2, 3, 32, 96), torch.rand(2, 2, 3, 32, 96)
    a, b = ref(tgt, srcs), net(tgt, srcs)
    assert torch.equal(a.pose_vec[..., 1:], b.pose_vec[..., 1:])
    # the same rule as the evaluation's prior, on the matrices
    T = b.T_src_from_tgt().detach().double().reshape(-1, 4, 4).numpy()
    assert abs(T[:, 0, 3]).max() > 0
    torch.testing.assert_close(torch.from_numpy(circular_steps(T)), torch.from_numpy(T),
                               atol=1e-6, rtol=0)
    b.pose_vec.sum().backward()  # tx is no output of its own: its channel gets no gradient
    head = net.pose_pred.weight.grad.reshape(2, -1, *net.pose_pred.weight.shape[1:])
    assert head[:, 0].abs().sum() == 0 and head[:, 2].abs().sum() > 0
    cfg = Config()
    cfg.model.pose_sideways = "circular"
    assert build_pose_net(cfg).sideways == "circular"


@pytest.mark.parametrize(("rotation", "zero_reference", "reversed_rotation"),
                         [("euler", "none", False), ("6d", "rotation", True),
                          ("quat", "all", False)])
def test_mirrored_pose_net_is_mirror_equivariant_and_the_mean_of_both_readings(
        rotation, zero_reference, reversed_rotation):
    from egodepth.geometry.pose import MIRROR_SIGNS

    torch.manual_seed(0)
    kw = dict(num_sources=2, explainability=True, width=0.25, rotation=rotation,
              zero_reference=zero_reference, reversed_rotation=reversed_rotation,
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
    # it is the mean of the two readings (each with its own reference and reversed reading)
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


def test_mirror_image_maps_each_column_to_its_mirror_about_the_principal_point():
    w = 96
    ramp = torch.arange(w, dtype=torch.float32).expand(2, 3, 8, w).contiguous()  # value = u
    assert torch.equal(mirror_image(ramp), ramp.flip(-1))
    cx = 45.3 / w  # K[0,2] = 45.3 px
    out = mirror_image(ramp, cx)
    inner = out[..., :90]  # columns whose mirror 90.6 - u lies inside the image
    expected = (2 * 45.3 - torch.arange(w, dtype=torch.float32))[:90].expand_as(inner)
    assert torch.allclose(inner, expected, atol=1e-3)
    # a pose net mirrored about cx reads the image mirrored about cx as the mirrored motion,
    # up to the 4 border columns the shift repeats (cx 45.5 px: a whole-pixel shift of 4)
    from egodepth.geometry.pose import MIRROR_SIGNS

    torch.manual_seed(0)
    cx = 45.5 / w
    net = PoseNet(num_sources=2, width=0.25, mirrored=True, mirror_cx=cx,
                  translation_scale=1.0, rotation_scale=1.0)
    tgt, srcs = torch.rand(1, 3, 32, w), torch.rand(1, 2, 3, 32, w)
    a = net(tgt, srcs).pose_vec
    b = net(mirror_image(tgt, cx), mirror_image(srcs.flatten(0, 1), cx).view_as(srcs)).pose_vec
    signs = torch.tensor(MIRROR_SIGNS["euler"])
    assert (b - signs * a).abs().max() < 0.1 * a.abs().max()
    with pytest.raises(ValueError, match="mirror_cx"):
        PoseNet(mirrored=True, mirror_cx=1.2)
    cfg = Config()
    cfg.model.pose_mirror_cx = cx
    assert build_pose_net(cfg).mirror_cx == cx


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
    cfg.model.pose_contrast_floor = 0.05
    cfg.model.pose_contrast_window = 25
    built = build_pose_net(cfg)
    assert built.input_norm == "local_contrast" and built.contrast_floor == 0.05
    assert built.contrast_window == 25
    # the window it reads with is the configured one
    pool = torch.nn.functional.avg_pool2d
    x = torch.rand(1, 15, 32, 96)
    centred = x - pool(x, 25, stride=1, padding=12, count_include_pad=False)
    spread = pool(centred.square(), 25, stride=1, padding=12, count_include_pad=False)
    torch.testing.assert_close(built._normalized(x), centred / spread.add(0.05**2).sqrt())
    # a higher floor damps faint texture: less contrast where the spread is under it
    faint = 0.5 + 0.01 * torch.rand(1, 3, 32, 96)
    assert float(local_contrast(faint, floor=0.05).std()) < 0.5 * float(local_contrast(faint).std())
    with pytest.raises(ValueError, match="input_norm"):
        PoseNet(input_norm="grey")
    with pytest.raises(ValueError, match="contrast_floor"):
        PoseNet(input_norm="local_contrast", contrast_floor=0.0)
    with pytest.raises(ValueError, match="contrast_window"):
        PoseNet(input_norm="local_contrast", contrast_window=10)


def test_coordinate_channels_keep_the_mirror_exact_and_tell_a_patch_where_it_sits():
    from egodepth.geometry.pose import MIRROR_SIGNS

    torch.manual_seed(0)
    net = PoseNet(num_sources=2, width=0.25, mirrored=True, coordinates=True,
                  input_norm="local_contrast", translation_scale=1.0, rotation_scale=1.0)
    assert net.encoder[0][0].in_channels == 3 * 3 + 2
    tgt, srcs = torch.rand(2, 3, 32, 96), torch.rand(2, 2, 3, 32, 96)
    out, flipped = net(tgt, srcs), net(tgt.flip(-1), srcs.flip(-1))
    signs = torch.tensor(MIRROR_SIGNS["euler"])
    assert torch.allclose(flipped.pose_vec, signs * out.pose_vec, atol=1e-6)
    # the columns are antisymmetric under the image's mirror, about the centre or about cx
    grid = net._coordinates(tgt)
    assert grid.shape == (2, 2, 32, 96)
    torch.testing.assert_close(grid[:, 0].flip(-1), -grid[:, 0])
    torch.testing.assert_close(grid[:, 1].flip(-2), -grid[:, 1])
    assert float(grid[0, 0, 0, 0]) == pytest.approx(-95 / 96)
    net.mirror_cx = 45.5 / 96
    cols = net._coordinates(tgt)[:1, :1]  # column u mirrors to 91 - u: inside for u <= 91
    torch.testing.assert_close(mirror_image(cols, 45.5 / 96)[..., :92], -cols[..., :92])
    # on frames of one grey, the first conv's interior answer is flat without the channels
    # and says the column with them: where a patch sits is no longer left to the padding
    def first_layer(model):
        seen = []
        model.encoder[0].register_forward_hook(lambda m, i, o: seen.append(o))
        model(torch.full((1, 3, 32, 96), 0.5), torch.full((1, 2, 3, 32, 96), 0.5))
        return seen[0][..., 4:-4, 4:-4].detach()

    plain = PoseNet(num_sources=2, width=0.25)
    placed = PoseNet(num_sources=2, width=0.25, coordinates=True)
    assert float(first_layer(plain).std(-1).max()) < 1e-6
    assert float(first_layer(placed).std(-1).mean()) > 1e-3
    cfg = Config()
    cfg.model.pose_coordinates = True
    assert build_pose_net(cfg).coordinates


def test_pose_width_sets_posenets_channels_apart_from_dispnets():
    from egodepth.models import build_disp_net

    cfg = Config()
    cfg.model.width = 0.5
    assert build_pose_net(cfg).encoder[0][0].out_channels == 8
    cfg.model.pose_width = 1.0
    assert build_pose_net(cfg).encoder[0][0].out_channels == 16
    assert build_pose_net(cfg).width == 1.0 and build_disp_net(cfg).width == 0.5


@pytest.mark.parametrize("options", [
    {}, dict(mirrored=True, zero_reference="all", input_norm="local_contrast",
             coordinates=True)])
def test_pairs_read_each_source_beside_the_target_alone(options):
    """With pairs, pose s and mask s are what the same weights read off (tgt, src s) as a
    one-source snippet: changing another source changes nothing of them."""
    torch.manual_seed(0)
    kw = dict(explainability=True, width=0.25, translation_scale=1.0, rotation_scale=1.0,
              pairs=True, **options)
    net, single = PoseNet(num_sources=4, **kw), PoseNet(num_sources=1, **kw)
    single.load_state_dict(net.state_dict())  # a pair's weights do not depend on S
    tgt, srcs = torch.rand(2, 3, 32, 96), torch.rand(2, 4, 3, 32, 96)
    out = net(tgt, srcs)
    assert out.pose_vec.shape == (2, 4, 6)
    assert [tuple(m.shape[:2]) for m in out.exp_masks] == [(2, 4)] * 4
    for s in range(4):
        alone = single(tgt, srcs[:, s:s + 1])
        assert torch.allclose(out.pose_vec[:, s], alone.pose_vec[:, 0], atol=1e-6)
        for m, a in zip(out.exp_masks, alone.exp_masks, strict=True):
            assert torch.allclose(m[:, s], a[:, 0], atol=1e-6)
    changed = srcs.clone()
    changed[:, 1] = torch.rand(2, 3, 32, 96)
    other = net(tgt, changed).pose_vec
    assert torch.allclose(other[:, [0, 2, 3]], out.pose_vec[:, [0, 2, 3]], atol=1e-6)
    assert (other[:, 1] - out.pose_vec[:, 1]).abs().max() > 1e-4
    stacked = PoseNet(num_sources=4, **{**kw, "pairs": False})  # reads the snippet as one
    assert (stacked(tgt, changed).pose_vec[:, 0] - stacked(tgt, srcs).pose_vec[:, 0]
            ).abs().max() > 1e-5
    out.pose_vec.sum().backward()
    assert net.encoder[0][0].weight.shape[1] == 6 + 2 * bool(options)
    assert net.encoder[0][0].weight.grad.abs().sum() > 0


def test_pairs_from_the_config_and_not_with_a_reversed_reading():
    cfg = Config()
    cfg.model.pose_input = "pairs"
    assert build_pose_net(cfg).pairs and not build_pose_net(Config()).pairs
    with pytest.raises(ValueError, match="reversed_rotation"):
        PoseNet(pairs=True, reversed_rotation=True)
