"""The one configuration schema: nested dataclasses, their accepted values, validation.

The comment beside each field is its documentation: docs/configuration.md is generated from
them (`python -m egodepth.config_reference`). `_CHECKS` gives each field's accepted values
and `_validate` applies them and the rules across fields. Options that were measured in the
learning study and not adopted are not here; `egodepth.config.loading.REMOVED` names them,
and docs/learning.md the commit to rerun them from.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

from egodepth.errors import InputError

VARIANTS = ("baseline", "bf", "attention", "bf_attention")
ROTATIONS = ("euler", "quat", "axis_angle", "6d")
SMOOTHNESS = ("edge_aware", "second_order")
MULTISCALES = ("downsample", "upsample")
POSE_INPUT_NORMS = ("none", "local_contrast")
PRESETS = ("baseline", "bf", "attention", "bf_attention", "cpu_small")


@dataclass
class ModelConfig:
    """The networks: DispNet (with attention gates in the attention variants) and PoseNet
    (with SfMLearner's explainability decoder in the others)."""

    width: float = 1.0  # channel multiplier of DispNet and PoseNet; 1.0 = the paper's networks
    rotation: str = "euler"  # pose parametrization: euler (SfMLearner) | quat | axis_angle | 6d
    # PoseNet's output scales (SfMLearner: 0.01 for both; every preset: 0.1 and 0.2). With
    # loss.normalize_depth translations come in units of the mean scene depth (~0.1 a frame),
    # hence 0.1; with equal scales the network fakes yaw with sideways motion, which moves
    # pixels far more per unit of output, hence a larger rotation scale (docs/learning.md s. 1-2)
    pose_translation_scale: float = 0.01
    pose_rotation_scale: float = 0.01  # the same for the rotations (see above)
    # PoseNet also reads every snippet flipped left-right and averages the two readings, the
    # mirrored one mapped back (tx, turn and roll change sign): it cannot prefer one side,
    # and a left turn teaches the mirrored right turn. Needs loss.mirror_consistency, or the
    # two readings drift apart (cpu_small; docs/learning.md sections 20-22)
    pose_mirrored: bool = False
    # what PoseNet's frames are scaled by: none (SfMLearner's [-1, 1]) | local_contrast (each
    # channel less its mean over a square window, over the window's spread), so a surface's
    # brightness under its light cancels and the sun's shading is less of a cue to a turn
    # (cpu_small; docs/learning.md sections 23-25)
    pose_input_norm: str = "none"
    # local_contrast's window side in pixels, odd so the mirror stays exact (cpu_small: 25;
    # 9 halves the yaw bias too but adds noise, docs/learning.md section 24)
    pose_contrast_window: int = 9
    # how a trained PoseNet reads a snippet: each pass after the first reads the sources
    # turned back by the rotation read so far (a homography, exact for any depth) and adds
    # what it finds; translations stay the first pass's. 1 = the paper's single reading;
    # eval-pose, demo, reproduce and infer --intrinsics read a checkpoint this way
    # (cpu_small: 2, with loss.pose_passes; docs/learning.md section 28)
    pose_passes: int = 1


@dataclass
class LossConfig:
    """The terms of the paper's eq. (full) and the fixes the presets carry where the paper
    is silent."""

    smooth_weight: float = 0.1  # lambda_smo, paper eq. (full)
    mask_reg_weight: float = 0.1  # lambda_reg: cross-entropy of the mask against 1
    # lambda_bf: backward-forward consistency, paper eq. (BF). The backward poses come from
    # PoseNet with target and source swapped and the source slots in reverse order, so the
    # target lands in the slot of its true time offset ("changing the order of the
    # concatenation", paper III-B; swapping in place collapsed the translations,
    # docs/learning.md section 9)
    bf_weight: float = 0.1
    ssim_weight: float = 0.0  # 0 = pure L1 as in the paper; 0.85 = monodepth2's mix
    num_scales: int = 4  # disparity scales in the photometric and smoothness losses
    # where L_p of a coarse scale is computed: downsample = the images and K brought down to
    # the disparity's size (SfMLearner, the paper); upsample = the disparity (and mask)
    # brought up to the input size and warped there (monodepth2, "full-res multi-scale")
    multiscale: str = "downsample"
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
    # come in units of the mean scene depth, so nothing rewards shrinking every depth. Every
    # preset: with SfMLearner's raw depth the disparities run into DispNet's cap within a few
    # hundred steps and the depth collapses to a constant (docs/learning.md section 1)
    normalize_depth: bool = False
    # weight of (log mean disparity - log of the anchor level)^2: under normalize_depth the
    # disparity's level is free and drifts until the nearest pixels sit at DispNet's cap,
    # where the sigmoid has no gradient; this holds the mean at beta +
    # disparity_anchor_level * alpha (disp = alpha sigmoid + beta). cpu_small: 0.1 at 1/4,
    # which leaves the nearest road rows (~2.8x the mean) room (docs/learning.md section 10)
    disparity_anchor: float = 0.0
    disparity_anchor_level: float = 0.5  # the anchor's level, a fraction of DispNet's range
    # weight of a one-sided anchor: relu(log q - log ceiling)^2 per image, q the image's
    # 99th-percentile disparity and ceiling beta + disparity_ceiling_level * alpha. Its
    # gradient scales the whole map and acts only while the nearest pixels near the cap, so
    # a level with room is left where it is. The paper presets: 1.0 at 0.97 (no pixel at the
    # cap through step 3000 at 128x416; docs/learning.md sections 35-36)
    disparity_ceiling: float = 0.0
    disparity_ceiling_level: float = 0.9  # the ceiling, a fraction of DispNet's range
    # weight of relu(|z| - 12)^2, z DispNet's sigmoid inputs (averaged over pixels, summed
    # over scales), exactly zero inside the band. A map whose logits run off to +-thousands
    # (a decoder's gain blown up by a few spiky steps) has no photometric gradient left and
    # stays collapsed; this term pulls it back. The paper presets: 1.0 (docs/learning.md
    # section 39; train/barrier_steps counts the steps it acts on: a healthy run shows none)
    logit_barrier: float = 0.0
    # weight of the mirror consistency (needs model.pose_mirrored): the L1 size of half the
    # difference between PoseNet's plain and mirrored readings. The mean alone leaves that
    # difference free, and PoseNet fills it with a yaw that tells a mirrored image by its
    # traffic side (cpu_small: 0.3; docs/learning.md sections 20-21)
    mirror_consistency: float = 0.0
    # the passes of PoseNet's reading (model.pose_passes) that the photometric loss sees,
    # with gradients into every pass (the turned-back view held fixed); 1: a single reading
    pose_passes: int = 1
    # monodepth2's per-pixel minimum instead of the paper's sum over sources (occlusions):
    # over t-1 / t+1, and for 5-frame snippets over t-2 / t+2 too, the two summed (one
    # minimum over all four leaves t±2's poses untrained, docs/learning.md section 42)
    min_reprojection: bool = False
    # monodepth2's auto-mask: drop pixels the unwarped source already explains (no parallax:
    # a static camera, objects moving with it); needs min_reprojection
    automask: bool = False
    # the smoothness weight's factor on the pixels the auto-mask drops at every time
    # distance (no parallax to learn from there: the prior alone fills them, e.g. a car
    # moving with the camera); 1: the same weight everywhere. Needs automask
    automask_smoothness: float = 1.0
    # the step from which min_reprojection (and automask) act; the paper's sum before
    min_reprojection_from_step: int = 0


@dataclass
class AugmentConfig:
    """Training-time augmentation; intrinsics and poses follow every geometric change."""

    scale_crop: bool = True  # random zoom in [1, 1.15] and crop back, intrinsics updated
    flip: bool = True  # horizontal flip with cx updated
    color_jitter: bool = True  # brightness/contrast/saturation, same for every frame
    # An extra turn: each source re-rendered as if the camera had turned at a rate drawn in
    # [-yaw_rate_deg, yaw_rate_deg] degrees a frame (a homography, exact for any depth), so
    # the same place comes with many yaw rates and only comparing the frames gives the turn.
    # Every preset: 1.5 with flip and scale_crop off; on a few short drives SfMLearner's flip
    # and scale-crop let PoseNet recall the training drives' turns (docs/learning.md s. 6, 36)
    yaw_rate_deg: float = 0.0


@dataclass
class DataConfig:
    """The prepared data a run trains on and how it is read."""

    root: str = ""  # folder written by `egodepth prepare`
    height: int = 128  # network input height
    width: int = 416  # network input width
    snippet_length: int = 3  # frames per snippet: 3 (t-1, t, t+1) or 5
    num_workers: int = 2  # DataLoader worker processes
    augment: AugmentConfig = field(default_factory=AugmentConfig)


@dataclass
class OptimConfig:
    """Adam and its schedule, as SfMLearner trains."""

    lr: float = 2e-4  # Adam learning rate (SfMLearner / the paper)
    beta1: float = 0.9  # Adam beta1
    beta2: float = 0.999  # Adam beta2
    weight_decay: float = 0.0  # Adam weight decay
    batch_size: int = 4  # per process; the effective batch is batch_size x world size
    warmup_steps: int = 0  # linear learning-rate warm-up over this many steps (0 = none)
    lr_decay_steps: int = 0  # StepLR period in steps; 0 keeps the rate constant
    lr_decay_gamma: float = 0.5  # StepLR factor
    # Largest L2 norm of DispNet's gradient, clipped apart from PoseNet's; 0 = off. One
    # batch whose gradient is many times the usual fills Adam's first moment for ~10 steps,
    # and in DispNet (no normalisation layers) that can blow up the decoder's gain and push
    # the disparities into the sigmoid's floor for good. The paper presets: 1.0, above the
    # usual 0.03-0.4, so only spikes are cut (docs/learning.md sections 38-39)
    grad_clip_disp: float = 0.0
    grad_clip_pose: float = 0.0  # the same for PoseNet's gradient (usually 1-3); 0 = off


@dataclass
class TrainConfig:
    """The budget, checkpoints, logging and the device of a run."""

    max_steps: int = 200_000  # optimizer steps (ignored when epochs > 0)
    epochs: int = 0  # if > 0, train this many passes over the data instead of max_steps
    minutes: float = 0.0  # if > 0, stop (with a checkpoint) after this much wall time
    val_every: int = 1000  # steps between validations; 0: validate once, at the end
    val_batches: int = 50  # batches per validation pass
    log_every: int = 50  # steps between scalar logs
    image_every: int = 1000  # steps between TensorBoard image summaries; 0: none
    checkpoint_every: int = 1000  # steps between `last` checkpoints; 0: only when the run stops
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


def _finite(v) -> bool:
    return isinstance(v, int) or math.isfinite(v)


def _above(lo: float) -> Callable[[float], bool]:
    return lambda v: _finite(v) and v > lo


def _at_least(lo: float) -> Callable[[float], bool]:
    return lambda v: _finite(v) and v >= lo


def _within(lo: float, hi: float) -> Callable[[float], bool]:
    return lambda v: _finite(v) and lo <= v <= hi


# (dotted key, accepted values, what the error says is expected). NaN and inf fail every
# numeric check: a NaN learning rate or weight only shows up steps later as a NaN loss.
_CHECKS: tuple[tuple[str, Callable[[object], bool], str], ...] = (
    ("variant", lambda v: v in VARIANTS, f"one of {', '.join(VARIANTS)}"),
    ("model.rotation", lambda v: v in ROTATIONS, f"one of {', '.join(ROTATIONS)}"),
    ("model.width", _above(0), "a number > 0"),
    ("model.pose_translation_scale", _above(0), "a number > 0"),
    ("model.pose_rotation_scale", _above(0), "a number > 0"),
    ("model.pose_input_norm", lambda v: v in POSE_INPUT_NORMS,
     f"one of {', '.join(POSE_INPUT_NORMS)}"),
    ("model.pose_contrast_window", lambda v: _at_least(3)(v) and v % 2 == 1,
     "an odd integer >= 3"),
    ("model.pose_passes", _at_least(1), "an integer >= 1"),
    ("loss.pose_passes", _at_least(1), "an integer >= 1"),
    ("loss.smooth_weight", _at_least(0), "a number >= 0"),
    ("loss.mask_reg_weight", _at_least(0), "a number >= 0"),
    ("loss.bf_weight", _at_least(0), "a number >= 0"),
    ("loss.ssim_weight", _within(0, 1), "a number in [0, 1]"),
    ("loss.num_scales", _within(1, 4), "1, 2, 3 or 4 (DispNet's output scales)"),
    ("loss.multiscale", lambda v: v in MULTISCALES, f"one of {', '.join(MULTISCALES)}"),
    ("loss.smoothness", lambda v: v in SMOOTHNESS, f"one of {', '.join(SMOOTHNESS)}"),
    ("loss.smooth_scale_decay", _above(0), "a number > 0"),
    ("loss.disparity_anchor", _at_least(0), "a number >= 0"),
    ("loss.mirror_consistency", _at_least(0), "a number >= 0"),
    ("loss.disparity_anchor_level", lambda v: _finite(v) and 0 < v < 1, "a number in (0, 1)"),
    ("loss.disparity_ceiling", _at_least(0), "a number >= 0"),
    ("loss.disparity_ceiling_level", lambda v: _finite(v) and 0 < v < 1, "a number in (0, 1)"),
    ("loss.logit_barrier", _at_least(0), "a number >= 0"),
    ("data.snippet_length", lambda v: v in (3, 5), "3 or 5"),
    ("data.num_workers", _at_least(0), "an integer >= 0"),
    ("data.augment.yaw_rate_deg", _within(0, 10), "degrees a frame in [0, 10]"),
    ("optim.lr", _above(0), "a number > 0"),
    ("optim.beta1", lambda v: _finite(v) and 0 <= v < 1, "a number in [0, 1)"),
    ("optim.beta2", lambda v: _finite(v) and 0 <= v < 1, "a number in [0, 1)"),
    ("optim.weight_decay", _at_least(0), "a number >= 0"),
    ("optim.batch_size", _at_least(1), "an integer >= 1"),
    ("optim.warmup_steps", _at_least(0), "an integer >= 0 (0 = no warm-up)"),
    ("optim.lr_decay_steps", _at_least(0), "an integer >= 0 (0 = constant rate)"),
    ("optim.lr_decay_gamma", _above(0), "a number > 0"),
    ("optim.grad_clip_disp", _at_least(0), "a number >= 0 (0 = no clipping)"),
    ("optim.grad_clip_pose", _at_least(0), "a number >= 0 (0 = no clipping)"),
    ("train.max_steps", _at_least(1), "an integer >= 1"),
    ("train.epochs", _at_least(0), "an integer >= 0 (0 = use max_steps)"),
    ("train.minutes", _at_least(0), "a number >= 0 (0 = no time limit)"),
    ("train.val_every", _at_least(0), "an integer >= 0 (0 = validate at the end only)"),
    ("train.val_batches", _at_least(1), "an integer >= 1"),
    ("train.log_every", _at_least(1), "an integer >= 1"),
    ("train.image_every", _at_least(0), "an integer >= 0 (0 = no image summaries)"),
    ("train.checkpoint_every", _at_least(0), "an integer >= 0 (0 = only when the run stops)"),
    ("train.precision", lambda v: v in ("32", "bf16", "16"), "32, bf16 or 16"),
    ("train.seed", _at_least(0), "an integer >= 0"),
)


def _get(cfg: Config, key: str):
    value = cfg
    for part in key.split("."):
        value = getattr(value, part)
    return value


def _problem(cfg: Config) -> tuple[str, str] | None:
    """(dotted key, what was expected) of the first field out of range, or None."""
    for key, ok, expected in _CHECKS:
        if not ok(_get(cfg, key)):
            return key, expected
    if cfg.loss.mirror_consistency > 0 and not cfg.model.pose_mirrored:
        return "loss.mirror_consistency", "0 without model.pose_mirrored=true"
    # Every loss scale halves the input (rounding up); a 1-pixel coarsest scale has no
    # neighbours for the smoothness term and its loss is NaN.
    coarsest = 2 ** (cfg.loss.num_scales - 1)
    for key in ("data.height", "data.width"):
        if _get(cfg, key) <= coarsest:
            return key, f"an integer > {coarsest} for loss.num_scales={cfg.loss.num_scales}"
    return None


def _validate(
    cfg: Config, prefix: str = "", origin: Callable[[str], str | None] = lambda key: None
) -> Config:
    """`cfg`, or InputError for its first out-of-range field. The message starts with
    `origin(key)` (the override that set it) if not None, else with `prefix` (a file)."""
    problem = _problem(cfg)
    if problem is None:
        return cfg
    key, expected = problem
    where = origin(key) or f"{prefix}{key}={_get(cfg, key)!r}"
    raise InputError(f"{where}: expected {expected}")
