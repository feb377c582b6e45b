"""The training loop: budget, validation, checkpoints, exact resume, logging, DDP.

The step itself is `DepthPoseSystem.forward` (the paper's eq. (full)); this module only
feeds it batches and owns everything around it. One process or many: under
`torchrun --nproc_per_node=N -m egodepth train ...` every process trains on its own shard
of each epoch with `optim.batch_size` snippets, so the effective batch is
batch_size x world size; validation, logging and checkpoints happen on rank 0 only.

Resume is exact (bit-identical weights on CPU fp32) with data.num_workers=0: the data
order is always restored from (epoch, batch), and the augmentation draws come from the
global RNG the checkpoint restores. That holds after Ctrl-C / SIGTERM too, because a stop
takes effect between steps, before the next batch is drawn. With worker processes the
order is still exact but the workers' augmentation seeds restart with the resumed epoch.

Run folder:
    config.yaml     the resolved config of the run (rewritten once a resume has loaded)
    environment.jsonl  one line per start (fresh or resumed): step, torch, CPU, threads,
                    device; runs compared must share one (training/environment.py)
    last.pt         the latest state (models, optimizer, scheduler, step, RNG, data position)
    best.pt         the state with the best validation metric so far
    events.out.*    TensorBoard scalars and images
"""

from __future__ import annotations

import contextlib
import math
import random
import signal
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from egodepth.checkpoint import (
    checkpoint_config,
    load_checkpoint,
    load_state,
    remove_partial_writes,
    save_checkpoint,
)
from egodepth.config import Config, OptimConfig, save_config
from egodepth.errors import InputError
from egodepth.training import environment
from egodepth.training.distributed import (
    DistInfo,
    all_gather_objects,
    any_flag,
    barrier,
    dist_info_from_env,
    init_process_group,
)
from egodepth.training.sampler import EpochBatchSampler

# what --resume needs from last.pt besides the networks
_TRAINING_STATE = (
    "optimizer",
    "scheduler",
    "scaler",
    "step",
    "rng",
    "data_position",
    "best_metric",
    "best_metric_name",
)
# the config fields that shape the networks (models/__init__.py builds them from these)
_ARCHITECTURE = ("variant", "model.width", "model.rotation", "data.snippet_length")


def _dotted(cfg: Config, key: str):
    value = cfg
    for part in key.split("."):
        value = getattr(value, part)
    return value


@dataclass
class TrainResult:
    """What a finished (or stopped) run leaves behind."""

    steps: int  # optimizer steps done in total, including those before a resume
    best_checkpoint: Path | None  # best.pt (None without validation data)
    last_checkpoint: Path | None  # last.pt
    metrics: dict[str, float] = field(default_factory=dict)  # the last validation metrics
    wall_time_s: float = 0.0  # wall time of this call
    stopped_by: str = "steps"  # steps | epochs | minutes | interrupt


class TrainingDiverged(RuntimeError):
    """A loss term became NaN or inf; the last good checkpoint is kept untouched."""

    def __init__(self, step: int, term: str, value: float, checkpoint: Path | None) -> None:
        kept = f"last good checkpoint: {checkpoint}" if checkpoint else "no checkpoint written yet"
        super().__init__(f"loss term '{term}' is {value} at step {step}; stopped ({kept})")
        self.step, self.term, self.value, self.checkpoint = step, term, value, checkpoint


def build_system(cfg: Config) -> tuple[nn.Module, nn.Module, nn.Module]:
    """(system, disp_net, pose_net) for `cfg`; the system owns both networks."""
    from egodepth.models import build_disp_net, build_pose_net
    from egodepth.training.system import DepthPoseSystem

    disp_net, pose_net = build_disp_net(cfg), build_pose_net(cfg)
    return DepthPoseSystem(disp_net, pose_net, cfg), disp_net, pose_net


def build_datasets(cfg: Config):
    """(train, val) datasets of the prepared folder `cfg.data.root`; val may be None."""
    from egodepth.data.dataset import build_dataset

    if not cfg.data.root:
        raise InputError(
            "data.root is empty: pass --data PREPARED (a folder from egodepth prepare)"
        )
    train_ds = build_dataset(cfg, "train")
    if len(train_ds) == 0:  # e.g. left by `prepare --val-fraction 1`
        raise InputError(
            f"{Path(cfg.data.root) / 'train.txt'}: no training snippets of "
            f"data.snippet_length={cfg.data.snippet_length} frames (expected '<sequence> "
            "<frame>' lines from egodepth prepare)"
        )
    try:
        val_ds = build_dataset(cfg, "val")
    except InputError:
        val_ds = None  # a prepared folder without a val split trains without validation
    if val_ds is not None and len(val_ds) == 0:
        val_ds = None
    return train_ds, val_ds


def _batches(loader):
    """Iterate `loader`. An InputError raised in a DataLoader worker (a missing frame or
    depth file) comes back with the worker's traceback in its message; re-raise the one
    line it was, which is what the CLI prints."""
    it = iter(loader)
    try:
        while True:
            try:
                batch = next(it)
            except StopIteration:
                return
            except InputError as exc:
                lines = str(exc).strip().splitlines()
                if len(lines) > 1 and lines[0].startswith("Caught InputError"):
                    raise InputError(lines[-1].split(": ", 1)[-1]) from None
                raise
            yield batch
    finally:
        # An iterator that an exception left in a reference cycle has its workers shut
        # down by the garbage collector, which waits torch's 5 s status interval for each.
        shutdown = getattr(it, "_shutdown_workers", None)  # absent with num_workers=0
        if shutdown is not None:
            shutdown()


def resolve_device(spec: str, info: DistInfo) -> torch.device:
    """`auto` picks cuda when present; under DDP each process takes GPU LOCAL_RANK."""
    if spec == "auto":
        spec = "cuda" if torch.cuda.is_available() else "cpu"
    if spec.startswith("cuda"):
        if not torch.cuda.is_available():
            raise InputError(f"train.device={spec!r}: CUDA is not available on this machine")
        if spec == "cuda":
            spec = f"cuda:{info.local_rank}" if info.enabled else "cuda"
    elif spec != "cpu":
        raise InputError(f"train.device={spec!r}: expected auto, cpu, cuda or cuda:N")
    return torch.device(spec)


def autocast_dtype(precision: str, device: torch.device) -> torch.dtype | None:
    """None for fp32; the networks' dtype under autocast otherwise (losses stay fp32)."""
    if precision == "32":
        return None
    if precision == "bf16":
        return torch.bfloat16
    if precision == "16":
        if device.type != "cuda":
            raise InputError("train.precision=16: float16 training needs CUDA; use bf16 on CPU")
        return torch.float16
    raise InputError(f"train.precision={precision!r}: expected 32, bf16 or 16")


def autocast(device: torch.device, dtype: torch.dtype | None):
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=dtype)


def get_rng_state() -> dict:
    """torch / CUDA / numpy / python RNG states as tensors and plain numbers (weights_only)."""
    np_state = np.random.get_state()
    py_version, py_internal, py_gauss = random.getstate()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": {
            "keys": torch.from_numpy(np_state[1].astype(np.int64)),
            "pos": int(np_state[2]),
            "has_gauss": int(np_state[3]),
            "cached_gaussian": float(np_state[4]),
        },
        "python": {
            "version": py_version,
            "internal": torch.tensor(py_internal, dtype=torch.int64),
            "gauss_next": py_gauss,
        },
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state(
        (
            "MT19937",
            n["keys"].numpy().astype(np.uint32),
            n["pos"],
            n["has_gauss"],
            n["cached_gaussian"],
        )
    )
    p = state["python"]
    random.setstate((p["version"], tuple(int(v) for v in p["internal"].tolist()), p["gauss_next"]))
    if "cuda" in state and torch.cuda.is_available():
        with contextlib.suppress(Exception):  # a different GPU count: keep fresh CUDA states
            torch.cuda.set_rng_state_all(state["cuda"])


def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


class _StopSignals:
    """First Ctrl-C / SIGTERM asks the loop to stop at the next step boundary (and save);
    a second one interrupts at once."""

    def __init__(self) -> None:
        self.requested = False
        self._old: dict[int, object] = {}

    def _handle(self, signum, frame) -> None:
        if self.requested:
            self.__exit__()
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> _StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}


def lr_factor(optim: OptimConfig, step: int) -> float:
    """Learning-rate multiplier after `step` optimizer steps: a linear warm-up over
    optim.warmup_steps (the early steps are where every disparity can run into the sigmoid's
    cap), then StepLR's decay by lr_decay_gamma every lr_decay_steps."""
    warm = min(1.0, (step + 1) / optim.warmup_steps) if optim.warmup_steps > 0 else 1.0
    decay = optim.lr_decay_gamma ** (step // optim.lr_decay_steps) if optim.lr_decay_steps > 0 \
        else 1.0
    return warm * decay


def _first_nonfinite(out) -> tuple[str, float]:
    for name, value in out.terms.items():
        v = float(value.detach().float().sum())
        if not math.isfinite(v):
            return name, v
    return "total", float(out.total.detach().float())


def _median_scaled_depth_metrics(gt: Tensor, disp: Tensor) -> list[dict[str, float]]:
    """Per-image depth metrics of 1/disp against gt after median scaling (SfMLearner).

    gt: [B,1,H,W] metres, 0 where unknown. disp: [B,1,h,w], resized to gt's size.
    """
    from egodepth.evaluation.depth import compute_depth_metrics

    if disp.shape[-2:] != gt.shape[-2:]:
        disp = nn.functional.interpolate(disp, size=gt.shape[-2:], mode="bilinear")
    pred = 1.0 / disp.clamp_min(1e-6)
    rows = []
    for g, p in zip(gt.flatten(1), pred.flatten(1), strict=True):
        valid = (g > 0) & torch.isfinite(g)
        if valid.sum() < 1:
            continue
        g, p = g[valid], p[valid]
        p = p * (g.median() / p.median())
        rows.append(compute_depth_metrics(g.cpu().double().numpy(), p.cpu().double().numpy()))
    return rows


def _pose_errors(gt_T: Tensor, pred_T: Tensor) -> dict[str, Tensor]:
    """Per-snippet pose errors: translation RMSE after the least-squares scale (monocular
    poses have no scale, SfMLearner's alignment) and mean rotation angle in degrees.

    gt_T, pred_T: [B,S,4,4] T_src_from_tgt. Returns tensors of shape [B].
    """
    t_gt, t_pr = gt_T[..., :3, 3], pred_T[..., :3, 3]
    scale = (t_gt * t_pr).sum((1, 2)) / (t_pr**2).sum((1, 2)).clamp_min(1e-12)
    trans = ((scale[:, None, None] * t_pr - t_gt) ** 2).sum(-1).mean(-1).sqrt()
    R = gt_T[..., :3, :3].transpose(-1, -2) @ pred_T[..., :3, :3]
    # atan2(sin, cos) keeps small angles that acos(trace) rounds to 0
    cos = (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    skew = torch.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1
    )
    rot = torch.rad2deg(torch.atan2(skew.norm(dim=-1) / 2, cos)).mean(-1)
    return {"pose_trans_rmse": trans, "pose_rot_deg": rot}


def _colorize(x: Tensor) -> np.ndarray:
    """[H,W] -> uint8 [H,W,3] with the package's colormap."""
    from egodepth.visualize import colorize

    return colorize(x.detach().float().cpu().numpy())


class _Trainer:
    def __init__(
        self, cfg: Config, out_dir: Path, info: DistInfo, device: torch.device, progress: bool
    ) -> None:
        self.cfg, self.out_dir, self.info, self.device = cfg, out_dir, info, device
        self.progress = progress and info.is_main
        self.dtype = autocast_dtype(cfg.train.precision, device)
        seed_everything(cfg.train.seed)  # identical initial weights on every rank
        self.system, self.disp_net, self.pose_net = build_system(cfg)
        self.system.to(device)
        self.grad_norms: dict[str, Tensor] = {}  # the last step's, before clipping
        self.clipped_steps: dict[str, Tensor] = {}  # steps clipped since the last log
        self.barrier_steps: Tensor | int = 0  # steps loss.logit_barrier acted on, the same
        self.train_ds, self.val_ds = build_datasets(cfg)
        self.sampler = EpochBatchSampler(
            len(self.train_ds),
            cfg.optim.batch_size,
            seed=cfg.train.seed,
            rank=info.rank,
            world_size=info.world_size,
        )
        if self.sampler.batches_per_epoch == 0:
            raise InputError(
                f"{cfg.data.root}: {len(self.train_ds)} training snippets, fewer than "
                f"optim.batch_size={cfg.optim.batch_size} x {info.world_size} process(es)"
            )
        params = [p for p in self.system.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(
            params,
            lr=cfg.optim.lr,
            betas=(cfg.optim.beta1, cfg.optim.beta2),
            weight_decay=cfg.optim.weight_decay,
        )
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer, partial(lr_factor, cfg.optim)
        )
        self.scaler = torch.amp.GradScaler(device.type, enabled=self.dtype == torch.float16)
        self.model: nn.Module = self.system
        if info.enabled:
            self.model = nn.parallel.DistributedDataParallel(
                self.system, device_ids=[device.index] if device.type == "cuda" else None
            )
        self.step = 0
        self.epoch = 0
        self.batch_in_epoch = 0
        self.best_metric = math.inf
        self.best_metric_name = ""
        self.metrics: dict[str, float] = {}
        self.last_path = out_dir / "last.pt"
        self.best_path = out_dir / "best.pt"
        self.saved_last = False
        self.validated_at = -1
        self.writer = None

    # -- state -------------------------------------------------------------------------
    def _extra_state(self) -> dict[str, Tensor]:
        """System parameters/buffers that belong to neither network (kept for resume)."""
        owned = {
            t.data_ptr() for m in (self.disp_net, self.pose_net) for t in m.state_dict().values()
        }
        return {k: v for k, v in self.system.state_dict().items() if v.data_ptr() not in owned}

    def payload(self) -> dict:
        return {
            "config": self.cfg.to_dict(),
            "disp_net": self.disp_net.state_dict(),
            "pose_net": self.pose_net.state_dict(),
            "system_extra": self._extra_state(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "scaler": self.scaler.state_dict(),
            "step": self.step,
            "rng": all_gather_objects(get_rng_state(), self.info),
            "data_position": {"epoch": self.epoch, "batch": self.batch_in_epoch},
            "train_snippets": len(self.train_ds),  # resume warns when the data changed
            "world_size": self.info.world_size,
            "best_metric": self.best_metric,
            "best_metric_name": self.best_metric_name,
            "metrics": dict(self.metrics),
        }

    def save(self, path: Path) -> None:
        payload = self.payload()  # every rank: the RNG gather is a collective
        if self.info.is_main:
            save_checkpoint(path, payload)
            if path == self.last_path:
                self.saved_last = True

    def restore(self) -> dict:
        """Load last.pt into the networks, optimizer and counters, and return this rank's
        RNG state for the caller to set last. Writes nothing, so a resume that fails here
        (InputError naming last.pt) leaves the run folder as it was."""
        path = self.last_path
        if not path.is_file():
            raise InputError(f"{path}: no checkpoint to resume from")
        p = load_checkpoint(path, map_location=self.device)
        missing = [k for k in _TRAINING_STATE if k not in p]
        if missing:
            raise InputError(
                f"{path}: no {missing[0]!r} entry (expected a last.pt written by egodepth train)"
            )
        self._check_architecture(checkpoint_config(p, path))
        self._load_networks(p, path)
        try:
            self._load_training_state(p)
            rng = self._saved_rng(p)
        except (KeyError, IndexError, TypeError, ValueError, RuntimeError) as exc:
            detail = " ".join(str(exc).split())[:200] or type(exc).__name__
            raise InputError(f"{path}: training state does not fit this run ({detail})") from None
        self._check_data_position(int(p.get("train_snippets", len(self.train_ds))))
        if int(p.get("world_size", 1)) != self.info.world_size and self.info.is_main:
            print(
                f"warning: resuming a {p.get('world_size')}-process run with "
                f"{self.info.world_size} process(es); the data order is no longer identical"
            )
        self.saved_last = True
        return rng

    def _load_networks(self, p: dict, path: Path) -> None:
        load_state(self.disp_net, p, "disp_net", path)
        load_state(self.pose_net, p, "pose_net", path)

    def _check_architecture(self, saved: Config) -> None:
        """The networks are built from the run's config plus the command line's overrides;
        an override that changes them cannot load the saved weights."""
        for key in _ARCHITECTURE:
            old, new = _dotted(saved, key), _dotted(self.cfg, key)
            if old != new:
                raise InputError(
                    f"{self.last_path}: the run was trained with {key}={old!r}, not {new!r}; "
                    "resume keeps the networks (drop the override, or train into a new --out)"
                )

    def _load_training_state(self, p: dict) -> None:
        if p.get("system_extra"):
            self.system.load_state_dict(p["system_extra"], strict=False)
        self.optimizer.load_state_dict(p["optimizer"])
        self.scheduler.load_state_dict(p["scheduler"])
        self.scaler.load_state_dict(p["scaler"])
        self.step = int(p["step"])
        self.epoch = int(p["data_position"]["epoch"])
        self.batch_in_epoch = int(p["data_position"]["batch"])
        self.best_metric = float(p["best_metric"])
        self.best_metric_name = str(p["best_metric_name"])
        self.metrics = dict(p.get("metrics", {}))

    def _saved_rng(self, p: dict) -> dict:
        """This rank's RNG state in `p`, applied once and undone: a malformed state fails
        here, before anything is written, not when the caller sets it for real."""
        if not isinstance(p["rng"], list) or not p["rng"]:
            raise ValueError("'rng' is not a list of RNG states")
        rng = p["rng"][self.info.rank % len(p["rng"])]
        current = get_rng_state()
        set_rng_state(rng)
        set_rng_state(current)
        return rng

    def _check_data_position(self, saved_snippets: int) -> None:
        """The saved (epoch, batch) indexes the epochs of the data the run started on."""
        n, per_epoch = len(self.train_ds), self.sampler.batches_per_epoch
        if not 0 <= self.batch_in_epoch <= per_epoch:
            raise InputError(
                f"{self.last_path}: saved at batch {self.batch_in_epoch} of an epoch, but "
                f"{self.cfg.data.root} gives {per_epoch} batches of optim.batch_size="
                f"{self.cfg.optim.batch_size} an epoch: the prepared data (or the batch size) "
                "changed since the run started; resume needs the same, or train into a new --out"
            )
        if saved_snippets != n and self.info.is_main:
            print(
                f"warning: {self.cfg.data.root} has {n} training snippets, the run started with "
                f"{saved_snippets}; the data order is no longer identical"
            )

    # -- budget --------------------------------------------------------------------------
    def total_steps(self) -> int:
        t = self.cfg.train
        if t.epochs > 0:
            return t.epochs * self.sampler.batches_per_epoch
        return t.max_steps

    # -- logging -------------------------------------------------------------------------
    def _log_images(self, out, batch) -> None:
        w, s = self.writer, self.step
        w.add_image("images/target", batch.tgt[0].clamp(0, 1), s)
        w.add_image("images/disp", _colorize(out.disps[0][0, 0]), s, dataformats="HWC")
        n_src = out.warped.shape[1]
        w.add_image(
            "images/warped_sources",
            torch.cat(list(out.warped[0].detach().float().clamp(0, 1)), dim=1),
            s,
        )
        err = torch.cat([out.photo_error[0, k, 0] for k in range(n_src)], dim=0)
        w.add_image("images/photo_error", _colorize(err), s, dataformats="HWC")
        if out.masks is not None:
            m = torch.cat(list(out.masks[0].detach().float().clamp(0, 1)), dim=0)
            tag = "images/attention" if self.cfg.uses_attention else "images/explainability"
            w.add_image(tag, m[None], s)

    # -- validation ----------------------------------------------------------------------
    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        from torch.utils.data import DataLoader

        from egodepth.data.batch import collate
        from egodepth.evaluation.motion import (
            axis_gains,
            cap_fraction,
            floor_fraction,
            motion_vectors,
        )

        system = self.system
        system.eval()
        loader = DataLoader(
            self.val_ds,
            batch_size=self.cfg.optim.batch_size,
            shuffle=False,
            collate_fn=collate,
            num_workers=self.cfg.data.num_workers,
            generator=torch.Generator().manual_seed(self.cfg.train.seed),
        )
        sums: dict[str, float] = defaultdict(float)
        n_batches = 0
        depth_rows: list[dict[str, float]] = []
        pose_rows: dict[str, list[Tensor]] = defaultdict(list)
        motions: dict[str, list[np.ndarray]] = defaultdict(list)  # pred / gt motion vectors
        at_cap: list[float] = []
        at_floor: list[float] = []
        cap = system.disp_net.alpha + system.disp_net.beta
        floor = system.disp_net.floor_level()
        for i, batch in enumerate(_batches(loader)):
            if i >= self.cfg.train.val_batches:
                break
            batch = batch.to(self.device)
            with autocast(self.device, self.dtype):
                out = system(batch)
            sums["total"] += float(out.total)
            for k, v in out.terms.items():
                sums[k] += float(v)
            n_batches += 1
            disp = out.disps[0].float().cpu().numpy()
            at_cap.append(cap_fraction(disp, cap))
            at_floor.append(floor_fraction(disp, floor))
            if batch.gt_depth is not None:
                depth_rows += _median_scaled_depth_metrics(
                    batch.gt_depth.float(), out.disps[0].float()
                )
            if batch.gt_T_src_from_tgt is not None:
                for k, v in _pose_errors(
                    batch.gt_T_src_from_tgt.double(), out.T_src_from_tgt.double()
                ).items():
                    pose_rows[k].append(v)
                for key, T in (("pred", out.T_src_from_tgt), ("gt", batch.gt_T_src_from_tgt)):
                    motions[key].append(motion_vectors(T.double().flatten(0, 1).cpu().numpy()))
        system.train()
        metrics = {f"val/{k}": v / max(n_batches, 1) for k, v in sums.items()}
        if depth_rows:
            for k in depth_rows[0]:
                metrics[f"val/{k}"] = float(np.mean([r[k] for r in depth_rows]))
        for k, vs in pose_rows.items():
            metrics[f"val/{k}"] = float(torch.cat(vs).mean())
        # collapse and turning diagnostics (evaluation.motion), to see a failure early
        metrics["val/disp_at_cap"] = float(np.mean(at_cap)) if at_cap else math.nan
        metrics["val/disp_at_floor"] = float(np.mean(at_floor)) if at_floor else math.nan
        if motions:
            gains, _ = axis_gains(np.concatenate(motions["pred"]), np.concatenate(motions["gt"]))
            for axis, g in gains["axes"].items():
                metrics[f"val/gain_{axis}"] = g["gain"]
                metrics[f"val/corr_{axis}"] = g["correlation"]
        return metrics

    def _validate_and_checkpoint(self) -> None:
        self.validated_at = self.step
        if self.val_ds is None:
            return
        if self.info.is_main:
            rng = get_rng_state()
            self.metrics = self.validate()
            set_rng_state(rng)  # validation must not shift the training streams (exact resume)
            if not self.best_metric_name:
                # Depth error when the val split has ground truth (synthetic), else the
                # self-supervised objective itself.
                self.best_metric_name = (
                    "val/abs_rel" if "val/abs_rel" in self.metrics else "val/total"
                )
            for k, v in self.metrics.items():
                self.writer.add_scalar(k, v, self.step)
        improved = self.info.is_main and self.metrics.get(self.best_metric_name, math.inf) < (
            self.best_metric
        )
        improved = bool(all_gather_objects(improved, self.info)[0])
        if improved:
            if self.info.is_main:
                self.best_metric = self.metrics[self.best_metric_name]
            self.save(self.best_path)

    def _open_run_dir(self) -> None:
        """Create the run folder, write its config.yaml and open TensorBoard; temp files of
        a checkpoint write that was killed (kill -9) go, as nothing will finish them."""
        from torch.utils.tensorboard import SummaryWriter

        self.out_dir.mkdir(parents=True, exist_ok=True)
        for path in (self.last_path, self.best_path):
            remove_partial_writes(path)
        save_config(self.cfg, self.out_dir / "config.yaml")
        environment.record(self.out_dir, self.device, self.step, self.info.world_size)
        self.writer = SummaryWriter(log_dir=str(self.out_dir))

    # -- the loop ------------------------------------------------------------------------
    def run(self, resume: bool) -> TrainResult:
        from torch.utils.data import DataLoader

        from egodepth.data.batch import collate

        t0 = time.monotonic()
        cfg, t = self.cfg, self.cfg.train
        rng = self.restore() if resume else None  # first: a failed resume writes nothing
        if self.info.is_main:
            self._open_run_dir()
        # RNG streams are set last, so nothing above can shift them between a run and its resume
        if rng is not None:
            set_rng_state(rng)
        else:
            seed_everything(t.seed + self.info.rank)  # augmentations differ between ranks
        total = self.total_steps()
        eff = cfg.optim.batch_size * self.info.world_size
        if self.info.is_main and self.progress:
            print(
                f"egodepth train: {cfg.variant}, {len(self.train_ds)} snippets, effective batch "
                f"{eff} ({cfg.optim.batch_size} x {self.info.world_size} process(es)), "
                f"{self.device}, precision {t.precision}, steps {self.step}->{total}"
            )
        from tqdm import tqdm

        bar = tqdm(total=total, initial=self.step, disable=not self.progress, dynamic_ncols=True)
        stopped_by = "epochs" if t.epochs > 0 else "steps"
        log_t, log_step = time.monotonic(), self.step
        pin = self.device.type == "cuda"
        try:
            with _StopSignals() as stop:
                while self.step < total:
                    self.sampler.set_epoch(self.epoch, self.batch_in_epoch)
                    loader = DataLoader(
                        self.train_ds,
                        batch_sampler=self.sampler,
                        collate_fn=collate,
                        num_workers=cfg.data.num_workers,
                        pin_memory=pin,
                        generator=torch.Generator().manual_seed(
                            t.seed * 7919 + self.epoch * 104_729 + self.batch_in_epoch
                        ),
                    )
                    it = _batches(loader)
                    while self.step < total:
                        try:
                            batch = next(it)
                        except StopIteration:
                            break
                        except Exception:
                            if stop.requested:  # workers died of the same Ctrl-C
                                stopped_by = "interrupt"
                                break
                            raise
                        out, loss, stop_reason = self._train_step(batch, stop, t0)
                        self.step += 1
                        self.batch_in_epoch += 1
                        if self.batch_in_epoch >= self.sampler.batches_per_epoch:
                            self.epoch, self.batch_in_epoch = self.epoch + 1, 0
                        bar.update(1)
                        bar.set_postfix(loss=f"{loss:.4f}", epoch=self.epoch)
                        if self.info.is_main and self.step % max(t.log_every, 1) == 0:
                            now = time.monotonic()
                            sps = (self.step - log_step) * eff / max(now - log_t, 1e-9)
                            log_t, log_step = now, self.step
                            self.writer.add_scalar("train/total", loss, self.step)
                            for k, v in out.terms.items():
                                self.writer.add_scalar(f"train/{k}", float(v.detach()), self.step)
                            for k, v in self.grad_norms.items():
                                self.writer.add_scalar(f"train/grad_norm_{k}", float(v),
                                                       self.step)
                            for k, v in self.clipped_steps.items():
                                self.writer.add_scalar(f"train/clipped_steps_{k}", float(v),
                                                       self.step)
                            self.clipped_steps = {}
                            if "logit_barrier" in out.terms:
                                self.writer.add_scalar("train/barrier_steps",
                                                       float(self.barrier_steps), self.step)
                                self.barrier_steps = 0
                            lr = self.optimizer.param_groups[0]["lr"]
                            self.writer.add_scalar("train/lr", lr, self.step)
                            self.writer.add_scalar("train/samples_per_s", sps, self.step)
                        if (
                            self.info.is_main
                            and t.image_every > 0
                            and self.step % t.image_every == 0
                        ):
                            self._log_images(out, batch)
                        del out
                        if t.val_every > 0 and self.step % t.val_every == 0:
                            self._validate_and_checkpoint()
                        if t.checkpoint_every > 0 and self.step % t.checkpoint_every == 0:
                            self.save(self.last_path)
                        if stop_reason is not None and self.step < total:
                            stopped_by = stop_reason
                            break
                    if stopped_by in ("minutes", "interrupt"):
                        break
            if stopped_by != "interrupt" and self.validated_at != self.step:
                self._validate_and_checkpoint()  # final metrics for the result
            self.save(self.last_path)
        finally:
            bar.close()
            if self.writer is not None:
                self.writer.close()
        barrier(self.info)
        return TrainResult(
            steps=self.step,
            best_checkpoint=self.best_path if self.best_path.is_file() else None,
            last_checkpoint=self.last_path,
            metrics=dict(self.metrics),
            wall_time_s=time.monotonic() - t0,
            stopped_by=stopped_by,
        )

    def _clip_gradients(self) -> dict[str, Tensor]:
        """Each network's gradient norm before the clip (logged as train/grad_norm_*), each
        clipped apart (optim.grad_clip_disp, optim.grad_clip_pose): PoseNet's gradient is
        usually several times DispNet's, so one norm for both would let a spike in DispNet's
        through, and a clip PoseNet's usual norm reaches would reweigh its batches. The
        steps each clip cut are counted (train/clipped_steps_*, per log interval): a clip
        meant for spikes should act on few."""
        o = self.cfg.optim
        norms = {}
        for name, net, clip in (("disp", self.disp_net, o.grad_clip_disp),
                                ("pose", self.pose_net, o.grad_clip_pose)):
            params = [p for p in net.parameters() if p.grad is not None]
            if params:
                norms[name] = torch.nn.utils.clip_grad_norm_(
                    params, clip if clip > 0 else math.inf)
                if clip > 0:
                    cut = (norms[name] > clip).to(torch.int64)
                    self.clipped_steps[name] = self.clipped_steps.get(name, 0) + cut
        return norms  # tensors: read only when logged, no device sync every step

    def _train_step(self, batch, stop: _StopSignals, t0: float):
        """One optimizer step on `batch`: (out, loss, why to stop after it or None).

        A stop request (Ctrl-C, SIGTERM, train.minutes) takes effect after this step and
        before the next batch is drawn: drawing it would advance the RNG the checkpoint
        saves past a batch no step trains on, and the resumed run would diverge. The
        flags travel in the collective that checks the loss, so every rank agrees on them.
        """
        t = self.cfg.train
        batch = batch.to(self.device, non_blocking=True)
        with autocast(self.device, self.dtype):
            out = self.model(batch)
        total = out.total.float()
        loss = float(total.detach())
        if "logit_barrier" in out.terms:  # a guard: a healthy run counts none
            self.barrier_steps = self.barrier_steps + (out.terms["logit_barrier"].detach() > 0)
        out_of_time = t.minutes > 0 and (time.monotonic() - t0) >= t.minutes * 60
        flags = torch.tensor(
            [float(stop.requested), float(out_of_time), float(not math.isfinite(loss))]
        )
        flags = any_flag(flags.to(self.device), self.info).cpu()
        if flags[2] > 0:
            term, value = _first_nonfinite(out)
            found = [
                r
                for r in all_gather_objects((term, value, math.isfinite(loss)), self.info)
                if not r[2]
            ]
            term, value = found[0][:2]
            raise TrainingDiverged(
                self.step + 1, term, value, self.last_path if self.saved_last else None
            )
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(total).backward()
        self.scaler.unscale_(self.optimizer)  # true gradients for the norms and the clip
        self.grad_norms = self._clip_gradients()
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.scheduler.step()
        reason = "interrupt" if flags[0] > 0 else "minutes" if flags[1] > 0 else None
        return out, loss, reason


def train(
    cfg: Config, out_dir: Path, *, resume: bool = False, progress: bool = True
) -> TrainResult:
    """Train `cfg` into the run folder `out_dir` (see the module docstring for its files).

    resume: continue exactly from out_dir/last.pt (same steps, data order and RNG streams as
    an uninterrupted run; raise the budget, e.g. train.max_steps, to train further).
    Under torchrun this joins the process group (gloo on CPU, NCCL on CUDA).
    Raises TrainingDiverged on a NaN/inf loss, InputError on bad data or options.
    """
    out_dir = Path(out_dir)
    info = dist_info_from_env()
    device = resolve_device(cfg.train.device, info)
    if device.type == "cuda" and device.index is not None:
        torch.cuda.set_device(device)
    created = init_process_group(info, device)
    try:
        return _Trainer(cfg, out_dir, info, device, progress).run(resume)
    finally:
        if created:
            torch.distributed.destroy_process_group()
