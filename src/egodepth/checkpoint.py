"""Checkpoints are data: state dicts + JSON-able metadata, never pickled code.

Loaded with `torch.load(weights_only=True)`, which refuses anything but tensors and
plain containers, so opening a checkpoint from the internet cannot run code. Written to
a temporary file in the same folder and renamed, so a crash never leaves half a file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import torch

from egodepth.errors import InputError

FORMAT_VERSION = 1


def save_checkpoint(path: str | Path, payload: dict) -> None:
    """Atomically write `payload` (state dicts, numbers, strings, a config dict)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        torch.save({"format_version": FORMAT_VERSION, **payload}, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def remove_partial_writes(path: str | Path) -> None:
    """Delete the temporary files that a `save_checkpoint(path)` killed mid-write (kill -9,
    power loss) left next to `path`; the checkpoint itself is never one of them."""
    path = Path(path)
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        tmp.unlink(missing_ok=True)


# The checkpoint a run folder stands for, for every command: the state training ends with,
# as monodepth2 evaluates its last epoch; no labels choose it. best.pt is scored only when
# named (train.select_on says how it was chosen).
RUN_FOLDER_CHECKPOINT = "last.pt"


def resolve_checkpoint(path: str | Path) -> Path:
    """The checkpoint file `path` names: a file as given, a run folder's last.pt.
    InputError for a run folder without one (naming its best.pt if it has that)."""
    path = Path(path)
    if not path.is_dir():
        return path
    last = path / RUN_FOLDER_CHECKPOINT
    if last.is_file():
        return last
    hint = (f"; it has best.pt: pass {path / 'best.pt'} to score that"
            if (path / "best.pt").is_file() else " (expected a run folder of egodepth train)")
    raise InputError(f"{path}: no {RUN_FOLDER_CHECKPOINT} in this run folder{hint}")


def checkpoint_record(path: str | Path, payload: dict | None = None) -> dict:
    """What an output records about the checkpoint it scored: the file, its training
    step, which of a run's files it is (last / best) and, for best.pt, the validation metric
    that chose it (`payload`: the loaded checkpoint, read from `path` if None)."""
    path = resolve_checkpoint(path)
    if payload is None:
        payload = load_checkpoint(path)
    role = payload.get("saved_as") or {"last.pt": "last", "best.pt": "best"}.get(path.name)
    record = {"file": str(path), "step": payload.get("step"), "saved_as": role}
    if role == "best":
        record["selected_on"] = payload.get("best_metric_name")
        record["selected_value"] = payload.get("best_metric")
    return record


def load_checkpoint(path: str | Path, map_location="cpu") -> dict:
    """Read a checkpoint written by `save_checkpoint`; InputError if it is not one."""
    path = resolve_checkpoint(path)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found")
    not_torch = _not_torch_file(path)
    if not_torch:
        raise InputError(f"{path}: not a checkpoint ({not_torch}; expected a .pt file written "
                         "by egodepth train, or its run folder)")
    import warnings

    try:
        with warnings.catch_warnings():  # torch warns about foreign pickle protocols
            warnings.simplefilter("ignore")
            payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # pickle errors, truncated files, foreign objects
        raise InputError(f"{path}: not a readable egodepth checkpoint ({_reason(exc)})") from None
    if not isinstance(payload, dict) or "config" not in payload:
        raise InputError(f"{path}: not an egodepth checkpoint (no 'config' entry)")
    version = payload.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise InputError(f"{path}: checkpoint format {version!r}, this egodepth reads "
                         f"format {FORMAT_VERSION} or older (a newer egodepth wrote it?)")
    return payload


def _not_torch_file(path: Path) -> str:
    """What `path` is, if its first bytes say torch.save did not write it (a zip archive,
    or a pickle before torch 1.6), else ''. A config YAML or an image given as the
    checkpoint is then named as such, not as a failed unpickling."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(512)
    except OSError as exc:
        return f"cannot be read: {exc.strerror or type(exc).__name__}"
    if head.startswith(b"PK\x03\x04") or head[:1] == b"\x80":
        return ""
    if not head:
        return "an empty file"
    try:
        head.decode("utf-8")
    except UnicodeDecodeError:
        return "a binary file torch.save did not write"
    return "a YAML file" if path.suffix.lower() in (".yaml", ".yml") else "a text file"


def _reason(exc: Exception) -> str:
    """The first line of torch.load's error, without its advice to load unsafely."""
    text = str(exc).strip()
    if "Weights only load failed" in text:
        return "it holds Python objects, not only tensors: refused, as loading them could " \
               "run code"
    return text.splitlines()[0] if text else type(exc).__name__


def checkpoint_config(payload: dict, path: str | Path):
    """The Config stored in `payload` (read from `path`); InputError naming `path` if the
    entry does not fit the schema."""
    from egodepth.config import config_from_dict

    try:
        return config_from_dict(payload["config"])
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


def load_state(module: torch.nn.Module, payload: dict, key: str, path: str | Path) -> None:
    """Load `payload[key]` into `module`; InputError naming `path` if the entry is missing
    or its tensors do not fit (another architecture, a foreign file)."""
    if not isinstance(payload.get(key), dict):
        raise InputError(f"{path}: not an egodepth checkpoint (no {key!r} state dict)")
    try:
        module.load_state_dict(payload[key])
    except (RuntimeError, TypeError, ValueError) as exc:
        # torch lists every mismatch on its own line below a header: name the first one
        lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
        detail = lines[1] if len(lines) > 1 else lines[0] if lines else type(exc).__name__
        raise InputError(f"{path}: the {key!r} weights do not fit the network ({detail})") from None


def load_models(path: str | Path, device="cpu"):
    """(disp_net, pose_net, config) from a checkpoint, in eval mode on `device`."""
    from egodepth.models import build_disp_net, build_pose_net

    path = resolve_checkpoint(path)
    payload = load_checkpoint(path)
    cfg = checkpoint_config(payload, path)
    disp_net, pose_net = build_disp_net(cfg), build_pose_net(cfg)
    load_state(disp_net, payload, "disp_net", path)
    load_state(pose_net, payload, "pose_net", path)
    return disp_net.to(device).eval(), pose_net.to(device).eval(), cfg
