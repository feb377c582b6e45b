"""egodepth export --int8: DispNet quantised on prepared frames, its file, run and check."""

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from PIL import Image
from test_export import H, W, make_checkpoint

from egodepth.cli import main
from egodepth.errors import InputError
from egodepth.export import export_onnx
from egodepth.export_int8 import Int8Result, calibration_frames, check_int8

pytestmark = pytest.mark.usefixtures("one_thread")


def make_prepared(root, n=8, size=(48, 96)):
    """A prepared folder as calibration reads it: train.txt and seq/NNNNNN.png, frames of
    smooth structure (a road-like gradient and a moving blob) at another size than H x W."""
    seq = root / "seq"
    seq.mkdir(parents=True)
    yy, xx = np.mgrid[0 : size[0], 0 : size[1]] / np.array(size)[:, None, None]
    for i in range(n):
        blob = np.exp(-((xx - i / n) ** 2 + (yy - 0.4) ** 2) / 0.02)
        rgb = np.stack([yy, 0.5 * xx + 0.3 * blob, blob], -1)
        Image.fromarray((np.clip(rgb, 0, 1) * 255).astype(np.uint8)).save(seq / f"{i:06d}.png")
    (root / "train.txt").write_text("".join(f"seq {i}\n" for i in range(n)))
    return root


@pytest.fixture(scope="module")
def quantised(tmp_path_factory):
    root = tmp_path_factory.mktemp("int8")
    ckpt = make_checkpoint(root / "model.pt")
    prepared = make_prepared(root / "prepared")
    result = export_onnx(ckpt, root / "onnx", int8_calibration=prepared,
                         num_calibration_frames=4)
    return ckpt, prepared, result


def test_int8_file_written_beside_fp32_with_qdq_nodes_and_metadata(quantised):
    _, _, result = quantised
    q = result.int8
    assert q.path == result.disp_net.parent / "disp_net_int8.onnx" and q.path.is_file()
    assert q.calibration_frames == 4
    model = onnx.load(str(q.path))
    ops = {n.op_type for n in model.graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["height"] == str(H) and meta["width"] == str(W)
    assert "per-channel" in meta["quantization"] and "4 prepared frames" in meta["quantization"]
    assert not list(result.disp_net.parent.glob(".int8-*"))  # the staging folder is gone


def test_int8_runs_in_onnxruntime_at_any_batch_and_the_check_reports_it(quantised):
    _, _, result = quantised
    q = result.int8
    assert {"disp_net_int8.disp", "disp_net_int8.alpha_0"} <= set(q.max_abs_diff)
    assert 0 < q.disp_rel_mean <= q.disp_rel_max and q.disp_rel_mean < 0.05
    sess = ort.InferenceSession(str(q.path), providers=["CPUExecutionProvider"])
    img = np.random.default_rng(0).random((5, 3, H, W), dtype=np.float32)
    disp, *alphas = sess.run(None, {"image": img})
    assert disp.shape == (5, 1, H, W) and len(alphas) == 6 and np.isfinite(disp).all()
    assert max(result.max_abs_diff.values()) <= 1e-4  # the fp32 files keep their check


def test_int8_check_refuses_a_gross_failure(quantised):
    from egodepth.export import DispNetForExport
    from egodepth.inference import load_networks

    ckpt, prepared, result = quantised
    disp_net, _, _ = load_networks(ckpt, "cpu")
    _, check = calibration_frames(prepared, 4)
    names = ["disp"] + [f"alpha_{k}" for k in range(6)]
    with pytest.raises(RuntimeError, match="INT8 parity check failed.*relative"):
        check_int8(Int8Result(result.int8.path, 4), DispNetForExport(disp_net).eval(), names,
                   check, H, W, rtol=1e-9)


def test_calibration_frames_spread_over_train_and_check_frames_are_others(tmp_path):
    prepared = make_prepared(tmp_path / "p", n=8)
    calib, check = calibration_frames(prepared, 3)
    assert [p.name for p in calib] == ["000000.png", "000004.png", "000007.png"]
    assert check and not set(check) & set(calib)


def test_cli_export_int8(tmp_path, capsys):
    ckpt = make_checkpoint(tmp_path / "m.pt", variant="baseline")
    prepared = make_prepared(tmp_path / "prepared", n=4)
    assert main(["export", "--checkpoint", str(ckpt), "--onnx", str(tmp_path / "onnx"),
                 "--int8", "--calibration", str(prepared), "--calibration-frames", "2",
                 "--exporter", "torchscript", "--height", "16", "--width", "32"]) == 0
    out = capsys.readouterr().out
    assert "disp_net_int8.onnx (INT8, calibrated on 2 frames)" in out
    assert "INT8 vs PyTorch: disp max |diff|" in out and "relative mean" in out


@pytest.mark.parametrize("make,match", [
    (lambda p: p / "absent", "absent: --calibration: prepared data folder not found"),
    (lambda p: p, "not a prepared data folder"),  # a folder without train.txt
])
def test_bad_calibration_is_one_line_exit_2_before_any_work(tmp_path, capsys, make, match):
    ckpt = make_checkpoint(tmp_path / "m.pt", variant="baseline")
    with pytest.raises(InputError, match=match):
        export_onnx(ckpt, tmp_path / "onnx", int8_calibration=make(tmp_path))
    assert main(["export", "--checkpoint", str(ckpt), "--onnx", str(tmp_path / "onnx"),
                 "--int8", "--calibration", str(make(tmp_path))]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--calibration" in err[0]
    assert not (tmp_path / "onnx" / "disp_net.onnx").exists()


def test_int8_and_calibration_go_together(tmp_path, capsys):
    ckpt = make_checkpoint(tmp_path / "m.pt", variant="baseline")
    assert main(["export", "--checkpoint", str(ckpt), "--onnx", str(tmp_path / "onnx"),
                 "--int8"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--int8 and --calibration" in err[0]


def test_infer_engine_onnxruntime_fp32_and_int8(quantised, tmp_path, capsys):
    ckpt, prepared, result = quantised
    images = [str(p) for p in sorted((prepared / "seq").glob("*.png"))[:3]]
    depths = {}
    for name, extra in (("torch", []), ("fp32", ["--engine", "onnxruntime", "--onnx",
                                                  str(result.disp_net.parent)]),
                        ("int8", ["--engine", "onnxruntime", "--onnx",
                                  str(result.disp_net.parent), "--int8", "--threads", "1"]),
                        ("exported_on_the_fly", ["--engine", "onnxruntime"])):
        out = tmp_path / name
        assert main(["infer", "--checkpoint", str(ckpt), *images, "--out", str(out),
                     "--no-progress", "--no-color", "--no-png16", *extra]) == 0
        depths[name] = np.stack([np.load(p) for p in sorted(out.rglob("*.npy"))])
    assert depths["torch"].shape == (3, H, W)
    np.testing.assert_allclose(depths["fp32"], depths["torch"], rtol=1e-4)
    np.testing.assert_allclose(depths["exported_on_the_fly"], depths["torch"], rtol=1e-4)
    rel = np.abs(depths["int8"] - depths["torch"]) / depths["torch"]
    assert 0 < rel.mean() < 0.05


def test_infer_engine_refusals_are_one_line(quantised, tmp_path, capsys):
    ckpt, prepared, result = quantised
    image = str(next((prepared / "seq").glob("*.png")))
    for extra, match in (
        (["--int8"], "need --engine onnxruntime"),
        (["--engine", "onnxruntime", "--int8"], "--int8: needs --onnx DIR"),
        (["--engine", "onnxruntime", "--onnx", str(tmp_path / "none")], "disp_net.onnx: not"),
        (["--engine", "onnxruntime", "--threads", "0"], "--threads 0: expected >= 1"),
    ):
        assert main(["infer", "--checkpoint", str(ckpt), image, "--out",
                     str(tmp_path / "out"), "--no-progress", *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and match in err[0], (extra, err)


def test_onnx_engine_refuses_a_file_of_another_size(quantised):
    from egodepth.onnx_engine import open_disp_net

    _, _, result = quantised
    with pytest.raises(InputError, match=f"exported at {W}x{H}, the checkpoint runs at {W}x64"):
        open_disp_net(result.disp_net.parent, int8=False, height=64, width=W)
    net = open_disp_net(result.disp_net.parent, int8=True, height=H, width=W, threads=1)
    out = net(torch.rand(2, 3, H, W))
    assert out.disps[0].shape == (2, 1, H, W) and len(out.attention) == 6 and net.int8
