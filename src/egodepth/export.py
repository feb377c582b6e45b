"""Export DispNet and PoseNet to ONNX, and check onnxruntime against PyTorch.

`export_onnx(ckpt, out_dir)` (`egodepth export --checkpoint CKPT --onnx DIR`) writes:

    disp_net.onnx   input  "image"  [N,3,H,W] float32 RGB in [0,1] (normalised inside)
                    output "disp"   [N,1,H,W] finest disparity; depth = 1 / disp, up to scale
                    attention models also output "alpha_0" ... "alpha_5": the gates' alpha
                    maps [N,1,h,w] finest first, at 1/2 ... 1/64 of H x W
    pose_net.onnx   inputs "target" [N,3,H,W] and "sources" [N,S,3,H,W] (S = snippet
                    length - 1, the frames before then after the target, in time order)
                    outputs "pose_vec" [N,S,D] and "T_src_from_tgt" [N,S,4,4]

pose_net.onnx is one PoseNet reading. A checkpoint whose model reads in passes
(model.pose_passes > 1) reads again on the sources turned back by the rotation read so far, a
homography with the camera's K (geometry.rotate_views), and keeps the first pass's
translation (egodepth.evaluation.derotate). For such a checkpoint a third file holds that
reading, as eval-pose and infer --intrinsics make it:

    pose_net_passes.onnx  inputs "target", "sources" as above and "K" [N,3,3], the
                    intrinsics of these frames in pixels of the exported H x W
                    outputs "pose_vec" [N,S,D] and "T_src_from_tgt" [N,S,4,4]

and `egodepth export` warns that pose_net.onnx alone is not the checkpoint's reading. The
metadata says which file is what: "pose_passes_in_checkpoint" (model.pose_passes;
"pose_passes", the older key, holds the same) and "pose_passes_exported" (1 in
pose_net.onnx, the checkpoint's in pose_net_passes.onnx).

Only the finest disparity is exported: the coarser ones exist for the multi-scale training
loss, and a deployed model has no use for them. The explainability masks are left out for
the same reason. The batch axis N is dynamic; H and W are fixed at export (default: the
checkpoint's training size). Each file's metadata_props record the variant, rotation
parametrisation, input size and these conventions.

With int8_calibration (`--int8 --calibration PREPARED_DIR`) a third file,
disp_net_int8.onnx, is DispNet statically quantised to 8 bits on frames of that prepared
data, with its own parity check (export_int8.py says how and why).

The exporter is torch.export-based (`dynamo=True`, the default since PyTorch 2.9); the
legacy TorchScript one (`exporter="torchscript"`) is kept as a fallback because PyTorch
is removing it.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import shutil
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from egodepth.errors import InputError
from egodepth.export_int8 import (
    DEFAULT_CALIBRATION_FRAMES,
    DEFAULT_RTOL,
    Int8Result,
    calibration_frames,
    check_int8,
    quantize_disp_net,
)

EXPORTERS = ("dynamo", "torchscript")
# The lowest opset each exporter writes. torch.onnx's dynamo exporter implements its ops at
# opset 18 and converts lower requests with a version converter that may fail, in which case
# it keeps 18 without an error; the TorchScript exporter goes down to 7.
MIN_OPSET = {"dynamo": 18, "torchscript": 7}


@dataclass
class ExportResult:
    """Paths written and the parity check (max |onnxruntime - torch| per output)."""

    disp_net: Path
    pose_net: Path
    exporter: str
    opset: int
    max_abs_diff: dict[str, float] = field(default_factory=dict)
    int8: Int8Result | None = None  # disp_net_int8.onnx and its own check (export_int8)
    # model.pose_passes: the readings eval-pose and infer --intrinsics make; pose_net.onnx
    # makes one, pose_net_passes.onnx (written when it is > 1) all of them
    pose_passes_in_checkpoint: int = 1
    pose_net_passes: Path | None = None


class DispNetForExport(nn.Module):
    """DispNet with a flat output tuple: (disp [N,1,H,W], *alpha maps finest first)."""

    def __init__(self, disp_net: nn.Module):
        super().__init__()
        self.net = disp_net

    def forward(self, image: Tensor) -> tuple[Tensor, ...]:
        out = self.net(image)
        return (out.disps[0], *out.attention)


class PoseNetForExport(nn.Module):
    """PoseNet without ExpNet: (pose_vec [N,S,D], T_src_from_tgt [N,S,4,4])."""

    def __init__(self, pose_net: nn.Module, rotation: str):
        super().__init__()
        self.net = pose_net
        self.rotation = rotation

    def forward(self, target: Tensor, sources: Tensor) -> tuple[Tensor, Tensor]:
        from egodepth.geometry import pose_vec_to_mat

        vec = self.net(target, sources, with_masks=False).pose_vec
        return vec, pose_vec_to_mat(vec, self.rotation)


class PoseNetPassesForExport(nn.Module):
    """PoseNet read in `passes` passes as eval-pose and infer --intrinsics read it
    (evaluation.derotate): (pose_vec [N,S,D], T_src_from_tgt [N,S,4,4]) from target
    [N,3,H,W], sources [N,S,3,H,W] and K [N,3,3], the intrinsics of these frames."""

    def __init__(self, pose_net: nn.Module, rotation: str, passes: int):
        super().__init__()
        self.net = pose_net
        self.rotation = rotation
        self.passes = passes

    def forward(self, target: Tensor, sources: Tensor, K: Tensor) -> tuple[Tensor, Tensor]:
        from egodepth.evaluation.derotate import derotated_poses
        from egodepth.geometry import pose_vec_to_mat

        first = self.net(target, sources, with_masks=False).pose_vec
        vec = derotated_poses(self.net, target, sources, K, first, passes=self.passes)
        return vec, pose_vec_to_mat(vec, self.rotation)


def _inverse_3x3(M: Tensor) -> Tensor:
    """[...,3,3] inverse by the adjugate over the determinant (elementwise ops only)."""
    a, b, c = M[..., 0, 0], M[..., 0, 1], M[..., 0, 2]
    d, e, f = M[..., 1, 0], M[..., 1, 1], M[..., 1, 2]
    g, h, i = M[..., 2, 0], M[..., 2, 1], M[..., 2, 2]
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    adj = torch.stack([torch.stack([A, c * h - b * i, b * f - c * e], -1),
                       torch.stack([B, a * i - c * g, c * d - a * f], -1),
                       torch.stack([C, b * g - a * h, a * e - b * d], -1)], -2)
    return adj / (a * A + b * B + c * C)[..., None, None]


@contextlib.contextmanager
def _traceable_inverse():
    """torch.linalg.inv as _inverse_3x3 while a graph is traced for ONNX, which has no matrix
    inverse: the passes' homography inverts K (geometry.camera.backproject). Training and
    every other reading keep torch's inverse; the parity check compares the two."""
    inv = torch.linalg.inv

    def traced(M: Tensor) -> Tensor:
        return _inverse_3x3(M) if M.shape[-2:] == (3, 3) else inv(M)

    torch.linalg.inv = traced
    try:
        yield
    finally:
        torch.linalg.inv = inv


def example_intrinsics(n: int, h: int, w: int) -> Tensor:
    """[n,3,3] KITTI-like intrinsics for h x w frames (KITTI's fx/w, fy/h, centred), for the
    parity check of pose_net_passes.onnx."""
    K = torch.tensor([[0.58 * w, 0.0, 0.5 * w], [0.0, 1.92 * h, 0.5 * h], [0.0, 0.0, 1.0]])
    return K.repeat(n, 1, 1)


def _export(
    module: nn.Module,
    args: tuple[Tensor, ...],
    path: Path,
    *,
    input_names: list[str],
    output_names: list[str],
    opset: int,
    exporter: str,
) -> None:
    """torch.onnx.export with a dynamic batch axis, by the dynamo or the TorchScript exporter."""
    # The exporters print progress and deprecation chatter; keep the CLI's output clean.
    onnx_log = logging.getLogger("torch.onnx")
    level = onnx_log.level
    onnx_log.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            if exporter == "dynamo":
                batch = torch.export.Dim("batch", min=1, max=4096)
                shapes = {name: {0: batch} for name in input_names}
                program = torch.onnx.export(
                    module, args, dynamo=True, input_names=input_names,
                    output_names=output_names, dynamic_shapes=shapes, opset_version=opset,
                    verbose=False, optimize=True,
                )
                program.save(str(path))
            else:
                axes = {name: {0: "batch"} for name in input_names + output_names}
                torch.onnx.export(
                    module, args, str(path), dynamo=False, input_names=input_names,
                    output_names=output_names, dynamic_axes=axes, opset_version=opset,
                )
    finally:
        onnx_log.setLevel(level)


def _add_metadata(path: Path, props: dict[str, str]) -> int:
    """Add `props` to the file's metadata; returns the opset it was written with."""
    import onnx

    model = onnx.load(str(path))
    for key, value in props.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, str(path))
    return next(o.version for o in model.opset_import if o.domain in ("", "ai.onnx"))


def _run_onnx(path: Path, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    return session.run(None, feeds)


PARITY_BATCHES = (1, 2, 3)  # batch sizes the parity check runs both files at


def _record_parity(result, path: Path, feeds: dict, names: list[str], refs: list) -> None:
    """The largest |onnxruntime - torch| of each output so far into result.max_abs_diff;
    RuntimeError naming the file and batch if onnxruntime cannot run it at that batch."""
    net, batch = path.stem, len(next(iter(feeds.values())))
    try:
        got = _run_onnx(path, feeds)
    except Exception as exc:  # onnxruntime's shape errors, one line
        detail = " ".join(str(exc).split())[:160]
        raise RuntimeError(f"ONNX parity check failed: {net}.onnx does not run at batch "
                           f"{batch} ({detail})") from None
    for name, ref, val in zip(names, refs, got, strict=True):
        key = f"{net}.{name}"
        result.max_abs_diff[key] = max(result.max_abs_diff.get(key, 0.0),
                                       float(np.abs(ref - val).max()))


def export_onnx(
    checkpoint: str | Path,
    out_dir: str | Path,
    *,
    height: int | None = None,
    width: int | None = None,
    opset: int = 18,
    exporter: str = "dynamo",
    check: bool = True,
    atol: float = 1e-4,
    int8_calibration: str | Path | None = None,
    num_calibration_frames: int = DEFAULT_CALIBRATION_FRAMES,
    int8_rtol: float = DEFAULT_RTOL,
) -> ExportResult:
    """Write disp_net.onnx and pose_net.onnx under out_dir (see the module docstring).

    height/width: the fixed input size (default: the checkpoint's data.height/width).
    check: run both files in onnxruntime on random inputs of batches 1, 2 and 3 and raise
    RuntimeError if any output differs from PyTorch's by more than atol (the files are
    kept for inspection).
    int8_calibration: a prepared data folder; also write disp_net_int8.onnx, calibrated on
    num_calibration_frames of its train split and checked to int8_rtol (export_int8).
    """
    from egodepth.inference import load_networks

    if exporter not in EXPORTERS:
        raise ValueError(f"exporter: expected one of {EXPORTERS}, got {exporter!r}")
    if opset < MIN_OPSET[exporter]:
        lower = " (--exporter torchscript writes 7 or newer)" if exporter == "dynamo" else ""
        raise InputError(f"--opset {opset}: the {exporter} exporter writes opset "
                         f"{MIN_OPSET[exporter]} or newer{lower}")
    import onnx

    if opset > onnx.defs.onnx_opset_version():
        raise InputError(f"--opset {opset}: the installed onnx {onnx.__version__} knows opsets "
                         f"up to {onnx.defs.onnx_opset_version()}")
    calib = (calibration_frames(int8_calibration, num_calibration_frames)
             if int8_calibration is not None else None)  # a bad folder fails before any work
    disp_net, pose_net, cfg = load_networks(checkpoint, "cpu")
    h = cfg.data.height if height is None else height
    w = cfg.data.width if width is None else width
    if h < 1 or w < 1:
        raise ValueError(f"height, width: expected >= 1, got {w}x{h} (WIDTHxHEIGHT)")
    num_sources = cfg.data.snippet_length - 1
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    disp_module = DispNetForExport(disp_net).eval()
    pose_module = PoseNetForExport(pose_net, cfg.model.rotation).eval()
    passes_module = (PoseNetPassesForExport(pose_net, cfg.model.rotation,
                                            cfg.model.pose_passes).eval()
                     if cfg.model.pose_passes > 1 else None)
    gen = torch.Generator().manual_seed(0)
    image = torch.rand(2, 3, h, w, generator=gen)
    target = torch.rand(2, 3, h, w, generator=gen)
    sources = torch.rand(2, num_sources, 3, h, w, generator=gen)

    with torch.inference_mode():
        n_alphas = len(disp_module(image)) - 1  # the attention variants' gate maps
    disp_outputs = ["disp"] + [f"alpha_{k}" for k in range(n_alphas)]
    pose_outputs = ["pose_vec", "T_src_from_tgt"]

    # written beside --onnx first and moved in once the opset is right: a refused export
    # never replaces an earlier one
    stage = Path(tempfile.mkdtemp(prefix=".export-", dir=out))
    try:
        disp_path, pose_path = _write_both(stage, disp_module, pose_module, image, target,
                                           sources, disp_outputs, pose_outputs, cfg, h, w,
                                           opset, exporter)
        passes_path = (_write_passes(stage, passes_module, target, sources, pose_outputs, cfg,
                                     h, w, opset, exporter)
                       if passes_module is not None else None)
        for path in (disp_path, pose_path, passes_path):
            if path is not None:
                os.replace(path, out / path.name)
        disp_path, pose_path = out / disp_path.name, out / pose_path.name
        if passes_path is None:  # an earlier export's, of another checkpoint
            (out / PASSES_FILE).unlink(missing_ok=True)
        else:
            passes_path = out / PASSES_FILE
    finally:
        shutil.rmtree(stage, ignore_errors=True)

    result = ExportResult(disp_net=disp_path, pose_net=pose_path, exporter=exporter, opset=opset,
                          pose_passes_in_checkpoint=cfg.model.pose_passes,
                          pose_net_passes=passes_path)
    result = _checked(result, check, atol, disp_module, pose_module, disp_outputs,
                      pose_outputs, h, w, num_sources, gen, out, passes_module)
    if calib is not None:
        paths, check_paths = calib
        result.int8 = Int8Result(quantize_disp_net(disp_path, paths, h, w), len(paths))
        if check:
            check_int8(result.int8, disp_module, disp_outputs, check_paths, h, w, int8_rtol)
    return result


def _write_both(stage: Path, disp_module, pose_module, image, target, sources,
                disp_outputs, pose_outputs, cfg, h: int, w: int, opset: int,
                exporter: str) -> tuple[Path, Path]:
    """Both networks as ONNX files in `stage`, with their metadata; InputError if the
    exporter wrote another opset than asked."""
    from egodepth import __version__

    disp_path, pose_path = stage / "disp_net.onnx", stage / "pose_net.onnx"
    _export(disp_module, (image,), disp_path, input_names=["image"],
            output_names=disp_outputs, opset=opset, exporter=exporter)
    _export(pose_module, (target, sources), pose_path, input_names=["target", "sources"],
            output_names=pose_outputs, opset=opset, exporter=exporter)
    common = {
        "egodepth_version": __version__, "variant": cfg.variant,
        "height": str(h), "width": str(w), "input_range": "RGB float32 in [0,1], NCHW",
    }
    disp_meta = {**common, "depth": "depth = 1 / disp, up to scale",
                 "outputs": ",".join(disp_outputs)}
    pose_meta = {**common, "rotation": cfg.model.rotation,
                 "snippet_length": str(cfg.data.snippet_length),
                 "pose": "T_src_from_tgt per source; sources in time order",
                 "pose_passes": str(cfg.model.pose_passes),  # the older key, kept
                 "pose_passes_in_checkpoint": str(cfg.model.pose_passes),
                 "pose_passes_exported": "1"}
    written = {_add_metadata(disp_path, disp_meta), _add_metadata(pose_path, pose_meta)}
    if written != {opset}:  # the exporter fell back to another opset without an error
        raise InputError(f"--opset {opset}: the {exporter} exporter wrote opset "
                         f"{', '.join(map(str, sorted(written)))} instead")
    return disp_path, pose_path


PASSES_FILE = "pose_net_passes.onnx"


def _write_passes(stage: Path, module, target, sources, pose_outputs, cfg, h: int, w: int,
                  opset: int, exporter: str) -> Path:
    """pose_net_passes.onnx in `stage`: the checkpoint's model.pose_passes reading, K an
    input; InputError if the exporter wrote another opset than asked."""
    from egodepth import __version__

    path = stage / PASSES_FILE
    with _traceable_inverse():
        _export(module, (target, sources, example_intrinsics(len(target), h, w)), path,
                input_names=["target", "sources", "K"], output_names=pose_outputs,
                opset=opset, exporter=exporter)
    meta = {
        "egodepth_version": __version__, "variant": cfg.variant, "height": str(h),
        "width": str(w), "input_range": "RGB float32 in [0,1], NCHW",
        "rotation": cfg.model.rotation, "snippet_length": str(cfg.data.snippet_length),
        "pose": "T_src_from_tgt per source; sources in time order",
        "K": f"[N,3,3] intrinsics of the {w}x{h} input frames, in pixels",
        "pose_passes_in_checkpoint": str(cfg.model.pose_passes),
        "pose_passes_exported": str(cfg.model.pose_passes),
    }
    if _add_metadata(path, meta) != opset:
        raise InputError(f"--opset {opset}: the {exporter} exporter wrote another opset for "
                         f"{PASSES_FILE}")
    return path


def _checked(result: ExportResult, check: bool, atol: float, disp_module, pose_module,
             disp_outputs, pose_outputs, h: int, w: int, num_sources: int, gen,
             out: Path, passes_module=None) -> ExportResult:
    """`result` after the parity check (see export_onnx), or RuntimeError."""
    disp_path, pose_path = result.disp_net, result.pose_net
    if check:
        # batches 1 to 3, not only the example's 2: a size taken from a traced shape fixes
        # the exported batch (the mirrored PoseNet's once did) and only another size shows it
        for n in PARITY_BATCHES:
            image = torch.rand(n, 3, h, w, generator=gen)
            target = torch.rand(n, 3, h, w, generator=gen)
            sources = torch.rand(n, num_sources, 3, h, w, generator=gen)
            with torch.inference_mode():
                disp_ref = [t.numpy() for t in disp_module(image)]
                pose_ref = [t.numpy() for t in pose_module(target, sources)]
            _record_parity(result, disp_path, {"image": image.numpy()}, disp_outputs, disp_ref)
            _record_parity(result, pose_path, {"target": target.numpy(),
                                               "sources": sources.numpy()},
                           pose_outputs, pose_ref)
            if passes_module is not None:
                K = example_intrinsics(n, h, w)
                with torch.inference_mode():
                    ref = [t.numpy() for t in passes_module(target, sources, K)]
                _record_parity(result, result.pose_net_passes,
                               {"target": target.numpy(), "sources": sources.numpy(),
                                "K": K.numpy()}, pose_outputs, ref)
        worst = max(result.max_abs_diff, key=result.max_abs_diff.get)
        if result.max_abs_diff[worst] > atol:
            raise RuntimeError(
                f"ONNX parity check failed: {worst} differs from PyTorch by "
                f"{result.max_abs_diff[worst]:.3g} > {atol:g} ({out})"
            )
    return result
