"""DispNet in onnxruntime: the engine behind `egodepth infer --engine onnxruntime`.

`OnnxDispNet(path)` is called like the PyTorch DispNet (images [B,3,H,W] in [0,1] ->
an object with `.disps` [finest only] and `.attention`), so `inference.predict` and the
evaluation's `predict_depths` run it unchanged. The session runs every graph optimisation
onnxruntime has (ORT_ENABLE_ALL: constant folding, Conv+ReLU fusion, the NCHWc layout of
its x86 kernels; on an INT8 file, QuantizeLinear/DequantizeLinear pairs around a Conv
become one QLinearConv) on `threads` intra-op threads, PyTorch's thread count by default,
so both engines use the cores they are given.

Only DispNet runs here: PoseNet's passes turn the sources back between readings
(export.py's docstring), which stays in PyTorch, and a trajectory is a few snippets a
second, not a frame's worth of convolutions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from egodepth.errors import InputError

ENGINES = ("torch", "onnxruntime")
DISP_FP32, DISP_INT8 = "disp_net.onnx", "disp_net_int8.onnx"


def session(path: str | Path, threads: int | None = None):
    """An onnxruntime CPU session on `path` with every graph optimisation and `threads`
    intra-op threads (default: torch.get_num_threads())."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.intra_op_num_threads = threads or torch.get_num_threads()
    opts.log_severity_level = 3
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


@dataclass
class OnnxDispOutput:
    """What `OnnxDispNet` returns: the finest disparity and the gates' alpha maps."""

    disps: list[Tensor]  # [disp [B,1,H,W]]: only the finest scale is exported
    attention: list[Tensor] = field(default_factory=list)  # [B,1,h_k,w_k], finest first


class OnnxDispNet:
    """An exported DispNet (export.py) as a callable on tensors; see the module docstring."""

    def __init__(self, path: str | Path, threads: int | None = None):
        self.path = Path(path)
        self.session = session(self.path, threads)
        meta = self.session.get_modelmeta().custom_metadata_map
        self.height, self.width = int(meta.get("height", 0)), int(meta.get("width", 0))
        self.int8 = meta.get("quantization", "") != ""

    def __call__(self, images: Tensor) -> OnnxDispOutput:
        """images: [B,3,H,W] float RGB in [0,1], H x W the export's size."""
        feed = np.ascontiguousarray(images.detach().float().cpu().numpy())
        outs = [torch.from_numpy(o).to(images.device) for o in
                self.session.run(None, {"image": feed})]
        return OnnxDispOutput(disps=outs[:1], attention=outs[1:])


def open_disp_net(onnx_dir: str | Path, *, int8: bool, height: int, width: int,
                  threads: int | None = None) -> OnnxDispNet:
    """The DispNet of an `egodepth export` folder (disp_net_int8.onnx with int8), checked
    to take height x width; InputError naming the file if absent or of another size."""
    name = DISP_INT8 if int8 else DISP_FP32
    path = Path(onnx_dir) / name
    if not path.is_file():
        how = (" (egodepth export --int8 --calibration PREPARED_DIR writes it)" if int8
               else " (egodepth export --onnx DIR writes it)")
        raise InputError(f"{path}: not found{how}")
    try:
        net = OnnxDispNet(path, threads)
    except Exception as exc:  # onnxruntime's own error for a file it cannot load
        detail = " ".join(str(exc).split())[:160]
        raise InputError(f"{path}: not a loadable ONNX model ({detail})") from None
    if (net.height, net.width) != (height, width):
        raise InputError(f"{path}: exported at {net.width}x{net.height}, the checkpoint "
                         f"runs at {width}x{height} (WIDTHxHEIGHT; export again with "
                         "--height/--width)")
    return net


def engine_disp_net(engine: str, disp_net, checkpoint: str | Path, height: int, width: int, *,
                    onnx_dir: str | Path | None = None, int8: bool = False,
                    threads: int | None = None):
    """The DispNet `infer` runs: `disp_net` itself for engine "torch"; for "onnxruntime"
    the file of `onnx_dir` (disp_net_int8.onnx with int8), or without onnx_dir the
    checkpoint exported (fp32, parity-checked) to a temporary folder first. The ONNX one
    carries the PyTorch DispNet's alpha and beta (its disparity range)."""
    if engine not in ENGINES:
        raise ValueError(f"engine: expected one of {ENGINES}, got {engine!r}")
    if engine == "torch":
        if onnx_dir is not None or int8:
            raise InputError("--onnx / --int8: need --engine onnxruntime")
        return disp_net
    if onnx_dir is None:
        if int8:
            raise InputError("--int8: needs --onnx DIR holding disp_net_int8.onnx (egodepth "
                             "export --int8 --calibration PREPARED_DIR writes it)")
        import tempfile

        from egodepth.export import export_onnx

        with tempfile.TemporaryDirectory(prefix="egodepth-onnx-") as tmp:
            path = export_onnx(checkpoint, tmp, height=height, width=width).disp_net
            net = open_disp_net(path.parent, int8=False, height=height, width=width,
                                threads=threads)  # the session holds the model: tmp may go
    else:
        net = open_disp_net(onnx_dir, int8=int8, height=height, width=width, threads=threads)
    net.alpha, net.beta = getattr(disp_net, "alpha", None), getattr(disp_net, "beta", 0.01)
    return net
