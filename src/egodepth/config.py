"""The one configuration schema: dataclass defaults -> YAML preset -> key=value overrides.

`load_config("configs/bf_attention.yaml", ["optim.lr=1e-4"])` returns a typed `Config`;
OmegaConf checks every key and type against these dataclasses, so a typo in a YAML file
or on the command line is an error, not a silently ignored setting.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from egodepth.errors import InputError

VARIANTS = ("baseline", "bf", "attention", "bf_attention")
ROTATIONS = ("euler", "quat", "axis_angle", "6d")
SMOOTHNESS = ("edge_aware", "second_order")


@dataclass
class ModelConfig:
    width: float = 1.0  # channel multiplier of DispNet/PoseNet; 1.0 = the paper's networks
    rotation: str = "euler"  # pose parametrization: euler (SfMLearner) | quat | axis_angle | 6d
    # PoseNet output scales (SfMLearner: 0.01 for both). Monocular depth takes whatever scale
    # the translations give it; where depths come out small, a lateral translation moves
    # pixels far more per unit of output than a rotation does, and the network learns to
    # fake yaw with sideways motion. A larger rotation scale counters that (cpu_small: 0.2).
    pose_translation_scale: float = 0.01
    pose_rotation_scale: float = 0.01
    pose_zero_init: bool = False  # PoseNet's pose head starts at zero: every pose the identity
    pose_batch_norm: bool = False  # BatchNorm in PoseNet's encoder (SfMLearner has none)


@dataclass
class LossConfig:
    smooth_weight: float = 0.1  # lambda_smo, paper eq. (full)
    mask_reg_weight: float = 0.1  # lambda_reg: cross-entropy of the mask against 1
    bf_weight: float = 0.1  # lambda_bf: backward-forward consistency, paper eq. (BF)
    ssim_weight: float = 0.0  # 0 = pure L1 as in the paper; 0.85 = monodepth2's mix
    num_scales: int = 4  # disparity scales in the photometric and smoothness losses
    # edge_aware: first-order, edge-aware, on disparity / its mean (monodepth2);
    # second_order: SfmLearner-Pytorch's unnormalised second-order term on the disparity
    smoothness: str = "edge_aware"
    # divide the disparity by its per-image mean first (monodepth2); the paper and
    # SfmLearner-Pytorch do not, and then the term also pulls disparities down
    smooth_normalize: bool = True
    smooth_scale_decay: float = 2.0  # scale k weighs 1/decay^k (SfMLearner 2, SfmLearner-Pyt. 2.3)
    # average L_p over the pixels that land inside the source (true) or over all pixels with
    # out-of-view ones counting 0 (false: SfmLearner-Pytorch, which rewards leaving the view)
    photometric_over_valid: bool = True
    # warp with depth / its per-image mean (Wang et al., CVPR 2018): the translations then
    # come in units of the mean scene depth, so nothing rewards shrinking every depth
    normalize_depth: bool = False
    # monodepth2's per-pixel minimum over sources instead of the paper's sum (occlusions)
    min_reprojection: bool = False
    # monodepth2's auto-mask: drop pixels the unwarped source already explains (no parallax:
    # a static camera, objects moving with it); needs min_reprojection
    automask: bool = False


@dataclass
class AugmentConfig:
    scale_crop: bool = True  # random zoom in [1, 1.15] and crop back, intrinsics updated
    flip: bool = True  # horizontal flip with cx updated
    color_jitter: bool = True  # brightness/contrast/saturation, same for every frame


@dataclass
class DataConfig:
    root: str = ""  # folder written by `egodepth prepare`
    height: int = 128  # network input height
    width: int = 416  # network input width
    snippet_length: int = 3  # frames per snippet: 3 (t-1, t, t+1) or 5
    num_workers: int = 2  # DataLoader worker processes
    augment: AugmentConfig = field(default_factory=AugmentConfig)


@dataclass
class OptimConfig:
    lr: float = 2e-4  # Adam learning rate (SfMLearner / the paper)
    beta1: float = 0.9  # Adam beta1
    beta2: float = 0.999  # Adam beta2
    weight_decay: float = 0.0  # Adam weight decay
    batch_size: int = 4  # per process; the effective batch is batch_size x world size
    warmup_steps: int = 0  # linear learning-rate warm-up over this many steps (0 = none)
    lr_decay_steps: int = 0  # StepLR period in steps; 0 keeps the rate constant
    lr_decay_gamma: float = 0.5  # StepLR factor


@dataclass
class TrainConfig:
    max_steps: int = 200_000  # optimizer steps (ignored when epochs > 0)
    epochs: int = 0  # if > 0, train this many passes over the data instead of max_steps
    minutes: float = 0.0  # if > 0, stop (with a checkpoint) after this much wall time
    val_every: int = 1000  # steps between validations
    val_batches: int = 50  # batches per validation pass
    log_every: int = 50  # steps between scalar logs
    image_every: int = 1000  # steps between TensorBoard image summaries
    checkpoint_every: int = 1000  # steps between `last` checkpoints
    precision: str = "32"  # 32 | bf16 | 16 (16 needs CUDA); networks only, losses in fp32
    device: str = "auto"  # auto (cuda if present) | cpu | cuda | cuda:N
    seed: int = 0  # seeds torch, numpy and the data order


@dataclass
class Config:
    variant: str = "bf_attention"  # baseline | bf | attention | bf_attention
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    @property
    def uses_attention(self) -> bool:
        """Attention gates in DispNet, alpha as the photometric mask (paper III-C)."""
        return self.variant in ("attention", "bf_attention")

    @property
    def uses_explainability(self) -> bool:
        """SfMLearner's ExpNet mask; the attention variants replace it."""
        return not self.uses_attention

    @property
    def uses_bf(self) -> bool:
        """Backward-forward consistency loss (paper III-B)."""
        return self.variant in ("bf", "bf_attention")

    def to_dict(self) -> dict:
        return asdict(self)


def _validate(cfg: Config) -> Config:
    if cfg.variant not in VARIANTS:
        raise InputError(f"variant={cfg.variant!r}: expected one of {', '.join(VARIANTS)}")
    if cfg.model.rotation not in ROTATIONS:
        raise InputError(
            f"model.rotation={cfg.model.rotation!r}: expected one of {', '.join(ROTATIONS)}"
        )
    if cfg.data.snippet_length not in (3, 5):
        raise InputError(f"data.snippet_length={cfg.data.snippet_length}: expected 3 or 5")
    if cfg.loss.smoothness not in SMOOTHNESS:
        raise InputError(
            f"loss.smoothness={cfg.loss.smoothness!r}: expected one of {', '.join(SMOOTHNESS)}"
        )
    if cfg.train.precision not in ("32", "bf16", "16"):
        raise InputError(f"train.precision={cfg.train.precision!r}: expected 32, bf16 or 16")
    return cfg


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> Config:
    """Defaults, then the YAML file at `path` (if any), then `key=value` overrides."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    merged = OmegaConf.structured(Config)
    try:
        if path is not None:
            path = Path(path)
            if not path.is_file():
                raise InputError(f"{path}: config file not found")
            merged = OmegaConf.merge(merged, OmegaConf.load(path))
        if overrides:
            bad = [o for o in overrides if "=" not in o]
            if bad:
                raise InputError(f"override {bad[0]!r}: expected key=value")
            merged = OmegaConf.merge(merged, OmegaConf.from_dotlist(list(overrides)))
    except OmegaConfBaseException as exc:
        where = f"{path}: " if path is not None else ""
        key = getattr(exc, "full_key", None)
        key = f"{key}: " if key else ""
        raise InputError(f"{where}{key}{str(exc).splitlines()[0]}") from None
    return _validate(OmegaConf.to_object(merged))


def config_from_dict(d: dict) -> Config:
    """Rebuild a Config from `Config.to_dict()` output (as stored in checkpoints)."""
    from omegaconf import OmegaConf

    return _validate(OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(Config), d)))


def save_config(cfg: Config, path: str | Path) -> None:
    from omegaconf import OmegaConf

    Path(path).write_text(OmegaConf.to_yaml(OmegaConf.structured(cfg)))
