"""Checkpoints of a run and exact resume: what last.pt / best.pt hold, how they are written,
and how --resume loads them back, refusing what no longer fits the run.
"""

from __future__ import annotations

from pathlib import Path

from torch import Tensor

from egodepth.checkpoint import checkpoint_config, load_checkpoint, load_state, save_checkpoint
from egodepth.config import Config
from egodepth.errors import InputError
from egodepth.training.distributed import all_gather_objects
from egodepth.training.rng import get_rng_state, set_rng_state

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


class Checkpointing:
    """Save and restore for `trainer._Trainer` (a mixin): they read and set its networks,
    optimizer, scheduler, scaler, step and data position, best metric and paths."""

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
        # which file of the run it is, for the outputs that name what they scored
        payload["saved_as"] = "best" if path == self.best_path else "last"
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
        saved = checkpoint_config(p, path)
        self._check_architecture(saved)
        self._load_networks(p, path)
        try:
            self._load_training_state(p)
            self._apply_optim_config(saved)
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

    def _apply_optim_config(self, saved: Config) -> None:
        """The optimizer as the run's config says now. load_state_dict brings back the saved
        learning rate, betas and weight decay, so a resume whose config.yaml or command line
        changed them trained with the old values while config.yaml recorded the new ones.
        An unchanged config gives the same numbers bit for bit (the rate is recomputed as
        the scheduler computes it)."""
        from egodepth.training.trainer import lr_factor

        o = self.cfg.optim
        self.scheduler.base_lrs = [o.lr for _ in self.optimizer.param_groups]
        for group in self.optimizer.param_groups:
            group["initial_lr"] = o.lr
            group["lr"] = o.lr * lr_factor(o, self.scheduler.last_epoch)
            group["betas"] = (o.beta1, o.beta2)
            group["weight_decay"] = o.weight_decay
        changed = [f"optim.{k} {getattr(saved.optim, k)} -> {getattr(o, k)}"
                   for k in ("lr", "beta1", "beta2", "weight_decay", "warmup_steps",
                             "lr_decay_steps", "lr_decay_gamma")
                   if getattr(saved.optim, k) != getattr(o, k)]
        if changed and self.info.is_main:
            print(f"resume: {', '.join(changed)} (applied from the config)")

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
