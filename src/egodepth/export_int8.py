"""INT8 DispNet: static quantisation of disp_net.onnx, calibrated on prepared frames.

`egodepth export --int8 --calibration PREPARED_DIR` writes disp_net_int8.onnx beside
disp_net.onnx: the same inputs, outputs and metadata (plus "quantization"), with QDQ
nodes (QuantizeLinear/DequantizeLinear around each quantised op, which onnxruntime fuses
into integer kernels) from onnxruntime.quantization.quantize_static:

- weights int8, per output channel (per_channel=True), symmetric;
- activations uint8 with one scale per tensor, their ranges the min/max seen on
  `calibration_frames` frames of the prepared data's train split, spread evenly over it and
  resized to the export's H x W as `infer` resizes its inputs;
- after onnxruntime's pre-processing (quant_pre_process: shape inference and its basic
  graph optimisations, so that Conv+ReLU is quantised once).

Only DispNet is quantised. Depth is what runs at camera rate (onnx_engine); PoseNet runs a
few times per snippet, and its output is a small rotation whose error compounds along the
trajectory, where 8-bit activations would cost the most for the least time.

The parity check runs the INT8 file against PyTorch on other frames of the same split
(real images: a random image is outside the calibrated ranges and says nothing) at batches
1, 2 and 3, and reports each output's max |diff| and the disparity's relative difference,
mean and max. INT8 cannot meet the fp32 file's 1e-4; the check refuses only a gross
failure, a mean relative disparity difference above `rtol` (default 0.05).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from egodepth.data.dataset import read_split
from egodepth.errors import InputError

DEFAULT_CALIBRATION_FRAMES = 64
DEFAULT_RTOL = 0.05
CHECK_BATCHES = (1, 2, 3)


@dataclass
class Int8Result:
    """The INT8 file and its parity check against PyTorch (empty without the check)."""

    path: Path
    calibration_frames: int
    max_abs_diff: dict[str, float] = field(default_factory=dict)  # per output
    disp_rel_mean: float | None = None  # mean |int8 - torch| / torch disparity
    disp_rel_max: float | None = None


def calibration_frames(prepared: str | Path, n: int) -> tuple[list[Path], list[Path]]:
    """(n calibration frames, up to 6 other frames for the check) of the train split of a
    prepared folder, spread evenly over it; InputError naming the folder or list if bad."""
    if n < 1:
        raise InputError(f"--calibration-frames {n}: expected >= 1")
    root = Path(prepared)
    split = root / "train.txt"
    if not root.is_dir():
        raise InputError(f"{root}: --calibration: prepared data folder not found")
    if not split.is_file():
        raise InputError(f"{root}: --calibration: not a prepared data folder (expected "
                         "train.txt written by egodepth prepare)")
    entries = read_split(split)
    paths = [root / name / f"{frame:06d}.png" for name, frame, _ in entries]
    linenos = [lineno for _, _, lineno in entries]
    if not paths:
        raise InputError(f"{split}: no frames listed")
    pick = np.unique(np.linspace(0, len(paths) - 1, min(n, len(paths))).round().astype(int))
    rest = sorted(set(range(len(paths))) - set(pick.tolist()))
    check = rest if rest else pick.tolist()
    check = [check[int(i)] for i in np.linspace(0, len(check) - 1, min(6, len(check)))]
    for i in [*pick.tolist(), *check]:  # a target past its sequence's end, before any work
        if not paths[i].is_file():
            raise InputError(f"{split}:{linenos[i]}: {paths[i]}: frame not found (expected "
                             "a target of a prepared sequence)")
    return [paths[i] for i in pick], [paths[i] for i in check]


def _frames(paths: list[Path], height: int, width: int) -> np.ndarray:
    """[N,3,height,width] float32 in [0,1], each frame resized as `infer` resizes it."""
    from egodepth.inference_inputs import load_image

    return np.stack([load_image(p, height, width)[0].numpy() for p in paths])


class _FrameReader:
    """onnxruntime's CalibrationDataReader protocol over frame files, one at a time."""

    def __init__(self, paths: list[Path], height: int, width: int):
        self._paths, self._size = iter(paths), (height, width)

    def get_next(self) -> dict[str, np.ndarray] | None:
        path = next(self._paths, None)
        return None if path is None else {"image": _frames([path], *self._size)}


def quantize_disp_net(fp32: Path, paths: list[Path], height: int, width: int) -> Path:
    """disp_net_int8.onnx beside `fp32` (see the module docstring); written in a temporary
    folder and moved in, so a failure leaves no half-written file."""
    import onnx
    from onnxruntime.quantization import (
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    from egodepth.onnx_engine import DISP_INT8

    out = fp32.parent / DISP_INT8
    stage = Path(tempfile.mkdtemp(prefix=".int8-", dir=fp32.parent))
    try:
        pre = stage / "pre.onnx"
        # onnx's shape inference is enough: the symbolic one stops on the dynamo graph
        quant_pre_process(str(fp32), str(pre), skip_symbolic_shape=True)
        staged = stage / DISP_INT8
        quantize_static(
            str(pre), str(staged), _FrameReader(paths, height, width),
            quant_format=QuantFormat.QDQ, per_channel=True,
            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.MinMax,
        )
        meta = {p.key: p.value for p in onnx.load(str(fp32)).metadata_props}
        meta["quantization"] = (f"static QDQ, int8 per-channel weights, uint8 activations, "
                                f"min/max of {len(paths)} prepared frames")
        model = onnx.load(str(staged))
        del model.metadata_props[:]
        for key, value in meta.items():
            entry = model.metadata_props.add()
            entry.key, entry.value = key, value
        onnx.save(model, str(staged))
        os.replace(staged, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return out


def check_int8(result: Int8Result, disp_module, names: list[str], paths: list[Path],
               height: int, width: int, rtol: float) -> Int8Result:
    """Fill result's parity figures (module docstring); RuntimeError if the mean relative
    disparity difference exceeds rtol, or if onnxruntime cannot run the file."""
    from egodepth.onnx_engine import session

    frames = _frames(paths, height, width)
    sess = session(result.path, threads=1)
    rel_sum, count, rel_max = 0.0, 0, 0.0
    start = 0
    for n in CHECK_BATCHES:
        batch = frames[start : start + n] if start + n <= len(frames) else frames[:n]
        start += n
        if len(batch) < n:  # fewer check frames than 1+2+3: repeat them
            batch = np.concatenate([batch] * n)[:n]
        with torch.inference_mode():
            refs = [t.numpy() for t in disp_module(torch.from_numpy(batch))]
        try:
            got = sess.run(None, {"image": batch})
        except Exception as exc:
            detail = " ".join(str(exc).split())[:160]
            raise RuntimeError(f"INT8 parity check failed: {result.path.name} does not run "
                               f"at batch {n} ({detail})") from None
        for name, ref, val in zip(names, refs, got, strict=True):
            key = f"{result.path.stem}.{name}"
            diff = float(np.abs(ref - val).max())
            result.max_abs_diff[key] = max(result.max_abs_diff.get(key, 0.0), diff)
        rel = np.abs(got[0] - refs[0]) / refs[0]
        rel_sum, count = rel_sum + float(rel.sum()), count + rel.size
        rel_max = max(rel_max, float(rel.max()))
    result.disp_rel_mean, result.disp_rel_max = rel_sum / count, rel_max
    if not result.disp_rel_mean <= rtol:
        raise RuntimeError(f"INT8 parity check failed: {result.path.name}'s disparity differs "
                           f"from PyTorch's by {result.disp_rel_mean:.3g} on average (relative) "
                           f"> {rtol:g} ({result.path})")
    return result
