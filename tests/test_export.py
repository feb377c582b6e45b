import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from egodepth.checkpoint import load_models, save_checkpoint
from egodepth.cli import main
from egodepth.config import Config
from egodepth.errors import InputError
from egodepth.export import export_onnx
from egodepth.geometry import pose_vec_to_mat
from egodepth.models import build_disp_net, build_pose_net

H, W = 32, 64


def make_checkpoint(path, variant="bf_attention", rotation="euler", pose_passes=1,
                    rotation_scale=None):
    cfg = Config(variant=variant)
    cfg.model.width, cfg.model.rotation = 0.25, rotation
    cfg.model.pose_passes = pose_passes
    if rotation_scale is not None:  # turns large enough that a second pass changes them
        cfg.model.pose_rotation_scale = rotation_scale
    cfg.data.height, cfg.data.width = H, W
    torch.manual_seed(0)
    disp_net, pose_net = build_disp_net(cfg), build_pose_net(cfg)
    save_checkpoint(path, {"config": cfg.to_dict(), "disp_net": disp_net.state_dict(),
                           "pose_net": pose_net.state_dict()})
    return path


pytestmark = pytest.mark.usefixtures("one_thread")


def _session(path):
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    ckpt = make_checkpoint(root / "model.pt")
    return ckpt, export_onnx(ckpt, root / "onnx")


def test_onnx_matches_pytorch_within_1e_4(exported):
    ckpt, result = exported
    assert result.exporter == "dynamo"
    assert max(result.max_abs_diff.values()) <= 1e-4
    assert set(result.max_abs_diff) >= {"disp_net.disp", "disp_net.alpha_5",
                                        "pose_net.pose_vec", "pose_net.T_src_from_tgt"}
    # Independently of export_onnx's own check, at a batch size it never saw (dynamic N).
    disp_net, pose_net, cfg = load_models(ckpt, "cpu")
    img = torch.rand(3, 3, H, W, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        out = disp_net(img)
        vec = pose_net(img, torch.stack([img.flip(0), img.roll(1, 0)], 1)).pose_vec
    disp, *alphas = _session(result.disp_net).run(None, {"image": img.numpy()})
    assert disp.shape == (3, 1, H, W)
    np.testing.assert_allclose(disp, out.disps[0].numpy(), atol=1e-4, rtol=0)
    assert len(alphas) == len(out.attention) == 6
    for a, ref in zip(alphas, out.attention, strict=True):
        np.testing.assert_allclose(a, ref.numpy(), atol=1e-4, rtol=0)
    srcs = torch.stack([img.flip(0), img.roll(1, 0)], 1).numpy()
    got_vec, got_T = _session(result.pose_net).run(None, {"target": img.numpy(),
                                                          "sources": srcs})
    np.testing.assert_allclose(got_vec, vec.numpy(), atol=1e-4, rtol=0)
    np.testing.assert_allclose(got_T, pose_vec_to_mat(vec, cfg.model.rotation).numpy(),
                               atol=1e-4, rtol=0)


def test_onnx_files_carry_their_conventions(exported):
    _, result = exported
    meta = {p.key: p.value for p in onnx.load(str(result.pose_net)).metadata_props}
    assert meta["rotation"] == "euler" and meta["height"] == str(H) and meta["width"] == str(W)
    assert meta["pose_passes"] == "1"  # one reading a call; the checkpoint's passes recorded
    assert meta["pose_passes_in_checkpoint"] == "1" and meta["pose_passes_exported"] == "1"
    names = [o.name for o in _session(result.disp_net).get_outputs()]
    assert names == ["disp"] + [f"alpha_{k}" for k in range(6)]


@pytest.mark.slow
@pytest.mark.parametrize("variant,rotation,exporter", [
    ("baseline", "quat", "torchscript"),
    ("bf", "axis_angle", "dynamo"),
    ("attention", "6d", "torchscript"),
])
def test_parity_other_variants_rotations_exporters(tmp_path, variant, rotation, exporter):
    ckpt = make_checkpoint(tmp_path / "m.pt", variant=variant, rotation=rotation)
    result = export_onnx(ckpt, tmp_path / "onnx", exporter=exporter)
    assert max(result.max_abs_diff.values()) <= 1e-4
    if variant in ("baseline", "bf"):  # no gates: only the disparity comes out
        assert [o.name for o in _session(result.disp_net).get_outputs()] == ["disp"]


def test_export_bad_checkpoint_is_input_error(tmp_path, capsys):
    with pytest.raises(InputError, match="absent.pt"):
        export_onnx(tmp_path / "absent.pt", tmp_path / "onnx")
    assert main(["export", "--checkpoint", str(tmp_path / "absent.pt"),
                 "--onnx", str(tmp_path / "onnx")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "absent.pt" in err[0]


def test_cli_export_torchscript(tmp_path, capsys):
    ckpt = make_checkpoint(tmp_path / "m.pt", variant="baseline")
    assert main(["export", "--checkpoint", str(ckpt), "--onnx", str(tmp_path / "onnx"),
                 "--exporter", "torchscript", "--height", "16", "--width", "32"]) == 0
    assert "max |diff|" in capsys.readouterr().out
    inp = _session(tmp_path / "onnx" / "disp_net.onnx").get_inputs()[0]
    assert inp.name == "image" and inp.shape[1:] == [3, 16, 32]


def test_cli_export_of_a_two_pass_checkpoint_writes_the_passes_and_warns(tmp_path, capsys):
    from egodepth.evaluation.derotate import derotated_poses
    from egodepth.export import example_intrinsics
    from egodepth.inference import load_networks

    ckpt = make_checkpoint(tmp_path / "m.pt", "baseline", pose_passes=2, rotation_scale=20.0)
    onnx_dir = tmp_path / "onnx"
    assert main(["export", "--checkpoint", str(ckpt), "--onnx", str(onnx_dir),
                 "--exporter", "torchscript", "--height", "16", "--width", "32"]) == 0
    out, err = capsys.readouterr()
    assert "warning: the checkpoint reads PoseNet in 2 passes (model.pose_passes=2)" in err
    assert "pose_net.onnx computes one reading" in err and "intrinsics" in err
    assert f"{onnx_dir / 'pose_net_passes.onnx'} reads in all 2" in err
    meta = {p.key: p.value for p in onnx.load(str(onnx_dir / "pose_net.onnx")).metadata_props}
    assert meta["pose_passes_in_checkpoint"] == "2" and meta["pose_passes_exported"] == "1"
    passes = onnx_dir / "pose_net_passes.onnx"
    meta = {p.key: p.value for p in onnx.load(str(passes)).metadata_props}
    assert meta["pose_passes_exported"] == "2" and meta["K"].startswith("[N,3,3]")
    # the file reads as eval-pose does (derotate), at another batch than the check's
    _, pose_net, _ = load_networks(ckpt, "cpu")
    gen = torch.Generator().manual_seed(5)
    tgt, srcs = torch.rand(4, 3, 16, 32, generator=gen), torch.rand(4, 2, 3, 16, 32, generator=gen)
    K = example_intrinsics(4, 16, 32)
    with torch.inference_mode():
        first = pose_net(tgt, srcs, with_masks=False).pose_vec
        ref = derotated_poses(pose_net, tgt, srcs, K, first, passes=2)
    got, _ = _session(passes).run(None, {"target": tgt.numpy(), "sources": srcs.numpy(),
                                         "K": K.numpy()})
    np.testing.assert_allclose(got, ref.numpy(), atol=1e-4, rtol=0)
    assert (ref - first)[..., 3:].abs().max().item() > 1e-3  # the second pass turned it
    one, _ = _session(onnx_dir / "pose_net.onnx").run(None, {"target": tgt.numpy(),
                                                             "sources": srcs.numpy()})
    np.testing.assert_allclose(one, first.numpy(), atol=1e-4, rtol=0)
    # a later one-pass export into the same folder leaves no stale passes file
    assert main(["export", "--checkpoint", str(make_checkpoint(tmp_path / "n.pt", "baseline")),
                 "--onnx", str(onnx_dir), "--exporter", "torchscript", "--height", "16",
                 "--width", "32", "--no-check"]) == 0
    assert not passes.exists()


def test_cli_export_of_one_pass_checkpoint_does_not_warn(tmp_path, capsys):
    ckpt = make_checkpoint(tmp_path / "m.pt", "baseline")
    assert main(["export", "--checkpoint", str(ckpt), "--onnx", str(tmp_path / "onnx"),
                 "--exporter", "torchscript", "--height", "16", "--width", "32",
                 "--no-check"]) == 0
    assert "pose_passes" not in capsys.readouterr().err


@pytest.mark.parametrize("exporter", ["dynamo", "torchscript"])
def test_a_mirrored_posenet_exports_with_a_free_batch(tmp_path, exporter):
    """cpu_small's mirrored PoseNet halved its batch by a size the trace fixed: the exported
    graph ran at the example's batch of 2 only. The parity check now runs batches 1-3."""
    from egodepth.export import PARITY_BATCHES

    cfg = Config(variant="attention")
    cfg.model.width, cfg.model.pose_mirrored = 0.25, True
    cfg.model.pose_input_norm, cfg.loss.mirror_consistency = "local_contrast", 0.3
    cfg.data.height, cfg.data.width, cfg.data.snippet_length = H, W, 5
    torch.manual_seed(0)
    disp_net, pose_net = build_disp_net(cfg), build_pose_net(cfg)
    ckpt = tmp_path / "m.pt"
    save_checkpoint(ckpt, {"config": cfg.to_dict(), "disp_net": disp_net.state_dict(),
                           "pose_net": pose_net.state_dict()})
    result = export_onnx(ckpt, tmp_path / "onnx", exporter=exporter)
    assert PARITY_BATCHES == (1, 2, 3) and max(result.max_abs_diff.values()) <= 1e-4
    srcs = torch.rand(3, 4, 3, H, W, generator=torch.Generator().manual_seed(1))
    tgt = srcs[:, 0].flip(-2)
    with torch.no_grad():
        vec = pose_net.eval()(tgt, srcs).pose_vec
    got_vec, _ = _session(result.pose_net).run(None, {"target": tgt.numpy(),
                                                      "sources": srcs.numpy()})
    np.testing.assert_allclose(got_vec, vec.numpy(), atol=1e-4, rtol=0)


@pytest.mark.slow
def test_cpu_small_like_two_pass_posenet_exports_its_passes_by_dynamo(tmp_path):
    """The mirrored, local-contrast PoseNet read in two passes (cpu_small's reading) by the
    default exporter: pose_net_passes.onnx passes the parity check at batches 1-3."""
    cfg = Config(variant="attention")
    cfg.model.width, cfg.model.pose_mirrored, cfg.model.pose_passes = 0.25, True, 2
    cfg.model.pose_input_norm, cfg.loss.mirror_consistency = "local_contrast", 0.3
    cfg.data.height, cfg.data.width, cfg.data.snippet_length = H, W, 5
    torch.manual_seed(0)
    ckpt = tmp_path / "m.pt"
    save_checkpoint(ckpt, {"config": cfg.to_dict(), "disp_net": build_disp_net(cfg).state_dict(),
                           "pose_net": build_pose_net(cfg).state_dict()})
    result = export_onnx(ckpt, tmp_path / "onnx")
    assert result.pose_net_passes == tmp_path / "onnx" / "pose_net_passes.onnx"
    assert result.max_abs_diff["pose_net_passes.pose_vec"] <= 1e-4
    assert result.max_abs_diff["pose_net_passes.T_src_from_tgt"] <= 1e-4
