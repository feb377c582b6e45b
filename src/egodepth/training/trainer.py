"""The training loop: budget, stop signals, the optimizer step, scalar logs, DDP.

The step itself is `DepthPoseSystem.forward` (the paper's eq. (full)); this module only
feeds it batches and owns everything around it, with checkpoints and resume in
`checkpointing`, validation and image logs in `validation`. One process or many: under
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
import signal
import threading
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import torch
from torch import Tensor, nn

from egodepth.checkpoint import remove_partial_writes
from egodepth.config import Config, OptimConfig, save_config
from egodepth.errors import InputError
from egodepth.training import environment
from egodepth.training.checkpointing import Checkpointing
from egodepth.training.distributed import (
    DistInfo,
    all_gather_objects,
    any_flag,
    barrier,
    dist_info_from_env,
    init_process_group,
)
from egodepth.training.loading import _batches
from egodepth.training.precision import autocast, autocast_dtype
from egodepth.training.rng import get_rng_state, seed_everything, set_rng_state
from egodepth.training.run_lock import run_folder_lock
from egodepth.training.sampler import EpochBatchSampler
from egodepth.training.validation import Validation

# what other modules import from here, some of it from the modules this one is split into
__all__ = [
    "TrainResult",
    "TrainingDiverged",
    "autocast",
    "autocast_dtype",
    "build_datasets",
    "build_system",
    "get_rng_state",
    "lr_factor",
    "resolve_device",
    "seed_everything",
    "set_rng_state",
    "train",
]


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


class _Trainer(Checkpointing, Validation):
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

    # -- budget --------------------------------------------------------------------------
    def total_steps(self) -> int:
        t = self.cfg.train
        if t.epochs > 0:
            return t.epochs * self.sampler.batches_per_epoch
        return t.max_steps

    # -- the loop ------------------------------------------------------------------------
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
                        self.system.step = self.step  # for loss.min_reprojection_from_step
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
    lock = run_folder_lock(out_dir) if info.is_main else contextlib.nullcontext()
    try:
        with lock:
            return _Trainer(cfg, out_dir, info, device, progress).run(resume)
    finally:
        if created:
            torch.distributed.destroy_process_group()
