"""The one configuration schema: dataclass defaults -> YAML preset -> key=value overrides.

`load_config("configs/bf_attention.yaml", ["optim.lr=1e-4"])` returns a typed `Config`;
OmegaConf checks every key and type against these dataclasses, so a typo in a YAML file
or on the command line is an error, not a silently ignored setting.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path

from egodepth.errors import InputError

VARIANTS = ("baseline", "bf", "attention", "bf_attention")
ROTATIONS = ("euler", "quat", "axis_angle", "6d")
SMOOTHNESS = ("edge_aware", "second_order")
BF_INPUTS = ("swap", "mirror")
MULTISCALES = ("downsample", "upsample")
ZERO_REFERENCES = ("none", "rotation", "all")
SIDEWAYS = ("free", "circular")
PASS_TRANSLATIONS = ("first", "last")  # model.pose_pass_translation (evaluation.derotate)
POSE_INPUT_NORMS = ("none", "local_contrast")
POSE_INPUTS = ("stacked", "pairs")  # model.pose_input
PRESETS = ("baseline", "bf", "attention", "bf_attention", "cpu_small")


@dataclass
class ModelConfig:
    width: float = 1.0  # channel multiplier of DispNet/PoseNet; 1.0 = the paper's networks
    # PoseNet's own channel multiplier (None: width). 1.0 beside cpu_small's half-width
    # DispNet: 1.10x the training time, world 2's yaw correlation up on every seed, its ATE
    # and heading down; not adopted (docs/learning.md section 26)
    pose_width: float | None = None
    rotation: str = "euler"  # pose parametrization: euler (SfMLearner) | quat | axis_angle | 6d
    # PoseNet output scales (SfMLearner: 0.01 for both). Monocular depth takes whatever scale
    # the translations give it; where depths come out small, a lateral translation moves
    # pixels far more per unit of output than a rotation does, and the network learns to
    # fake yaw with sideways motion. A larger rotation scale counters that (cpu_small: 0.2).
    pose_translation_scale: float = 0.01
    pose_rotation_scale: float = 0.01
    pose_zero_init: bool = False  # PoseNet's pose head starts at zero: every pose the identity
    # where DispNet's disparity starts, as a fraction of its range: the heads' bias is
    # logit(level), so disp = alpha level + beta at zero features. None: zero biases
    # (SfMLearner), about the sigmoid's middle. Under loss.normalize_depth no loss term sees
    # the level: the paper presets at 64x208 end 1200 steps where they start, at 0.46-0.50,
    # with the nearest pixels (~2x the mean) at the cap. Started at 1/4 alone the level
    # drifts back up (0.43 by step 1200); with the anchor it spares the anchor's first pull
    # (docs/learning.md section 34). Off in every preset
    disp_init_level: float | None = None
    # DispNet's map from sigmoid to disparity: linear (SfMLearner: 10 s + 0.01) | log
    # (0.01 x 1001^s: the same range, a disparity ratio the same step in s at any level).
    # log on the baseline preset at 64x208: a flat depth on two seeds of two (AbsRel 0.438,
    # constant depth's; docs/learning.md section 34). disparity_anchor_level stays a
    # fraction of the linear range
    disp_activation: str = "linear"
    pose_batch_norm: bool = False  # BatchNorm in PoseNet's encoder (SfMLearner has none)
    # subtract PoseNet's answer to the snippet with every source replaced by the target (the
    # identity's input): none (SfMLearner) | rotation | all. On a new drive PoseNet adds a
    # place-dependent yaw offset of its own (docs/learning.md section 14).
    pose_zero_reference: str = "none"
    # average PoseNet's rotations with its reading of the same snippet played backwards (the
    # sources in reverse order; translations stay the forward reading's). A place cannot tell
    # a rotation's sign in both orders, so only comparing the frames can; the reverse
    # augmentation does the same for translations too and loses them in sharp turns
    # (docs/learning.md section 16).
    pose_reversed_rotation: bool = False
    # average PoseNet's pose with its reading of the snippet flipped left-right, mapped back
    # (tx, turn and roll change sign): PoseNet becomes mirror-equivariant, a bias towards one
    # side cancels and a left turn teaches the mirrored right turn; time keeps its direction.
    # With loss.mirror_consistency=0.3 the raw pose is better than the plain PoseNet's on
    # every seed of the demo world (snippet ATE 0.029 -> 0.024 on the mean of 3) and worlds 2
    # and 3 (3 seeds each) at about the same depth; what is left of the demo drive's
    # heading is a bias common to every seed (docs/learning.md sections 20-22). Off here
    # (the paper's PoseNet); cpu_small turns it on.
    pose_mirrored: bool = False
    # the principal point's x as a fraction of the width (K[0,2] / W) for pose_mirrored: the
    # mirror is exact about it. None mirrors about the image centre; KITTI and the synthetic
    # world: 0.49 (203.8 of 416 px), and the centre then shifts straight driving's focus of
    # expansion by 3.7 px at 208 px wide, which PoseNet reads as a turn
    pose_mirror_cx: float | None = None
    # PoseNet's sideways translation: free (SfMLearner) | circular: tx = tz tan(ry/2), the
    # camera moving along its heading on an arc (evaluation.motion_prior), so a turn cannot
    # be traded for a sideways step the loss hardly sees (docs/learning.md section 18)
    pose_sideways: str = "free"
    # what PoseNet's frames are scaled by before its encoder: none (SfMLearner's [-1, 1]) |
    # local_contrast: each channel less its mean over a square window (pose_contrast_window),
    # over the window's standard deviation, so a surface's brightness under its light cancels
    # and a dim facade shows its texture as a lit one does. The demo drive's yaw bias follows
    # its sun; with the 9-pixel window this more than halves it on attention seeds 0-2 (-0.20
    # -> -0.08 deg a frame) but makes the yaw noisier elsewhere (demo seed 2, two of three
    # seeds on worlds 2 and 3); cpu_small turns it on with a 25-pixel window (sections 23-25).
    pose_input_norm: str = "none"
    # local_contrast's least spread divided by (image units, about a sensor's noise): a flat
    # sky or road stays flat rather than its faintest gradient blown up to unit contrast
    pose_contrast_floor: float = 0.01
    # local_contrast's window side in pixels (odd: a symmetric window keeps the mirror exact).
    # 25 keeps what 9 does to the demo drive's bias without its noise: attention, 3 seeds on
    # each of 3 worlds, the mean raw snippet ATE better on all three, yaw correlation within
    # 0.02 of plain cpu_small or higher on all nine runs (demo bias -0.06 to -0.12 deg a
    # frame, heading 0.75-0.80x; world 2 ATE 0.68x against 0.77x constant velocity;
    # docs/learning.md section 24). cpu_small sets 25; section 25 reruns its figures with it
    pose_contrast_window: int = 9
    # two more input channels for PoseNet's encoder, each pixel's column and row (-1 to 1
    # about the mirror's axis: the image centre, or pose_mirror_cx). A conv sees a patch
    # and not where it sits, and at a patch right of centre forward motion's expansion flows
    # as a left turn's does: only the place in the image tells them apart (CoordConv, Liu
    # et al. 2018). Measured: the mean raw snippet ATE worse on the demo world and on world 2
    # (2 seeds each), not adopted: PoseNet already finds the place through its padding
    # (docs/learning.md section 26)
    pose_coordinates: bool = False
    # how the trained model reads a snippet's pose, in passes: each after the first reads the
    # sources turned back by the rotation read so far (a homography, exact for any depth) and
    # adds what it finds; the translations stay the first pass's (evaluation.derotate). Every
    # command that reads a checkpoint's poses uses it (eval-pose, demo, reproduce; infer with
    # the camera's intrinsics). 1 = the paper's single reading. Training sees
    # loss.pose_passes (docs/learning.md section 28)
    pose_passes: int = 1
    # which pass's translation a multi-pass reading keeps: first (the snippet as it is) |
    # last (read on the sources turned back, where no rotation is left to explain it; turned
    # into the source's frame). last needs pose_sideways=free: the circular rule ties tx to
    # the pass's own turn, which on a turned-back source is the remainder, not the turn.
    # Trained with last (cpu_small, 3 runs): world 3's speed profile followed better, its
    # ATE both ways, and world 2 seed 0 traded its turn for a sideways step (yaw correlation
    # -0.71); not adopted (docs/learning.md section 29)
    pose_pass_translation: str = "first"
    # what one PoseNet reading sees: stacked (SfMLearner: the target and every source on the
    # channels, one encoder pass for the snippet's S poses) | pairs (monodepth2's: the target
    # beside one source, an encoder pass per source, so no pose can borrow another's). On
    # world 3 a stacked PoseNet gives nearly every snippet a constant speed (profile slope
    # 0.05-0.11, docs/learning.md section 33); pairs must measure each step on its own. They
    # do, with 4x the noise of the profile: world 3 snippet ATE 3.1-3.4x constant velocity
    # against 0.91-0.95x stacked, 2 seeds; not adopted (section 40)
    pose_input: str = "stacked"


@dataclass
class LossConfig:
    smooth_weight: float = 0.1  # lambda_smo, paper eq. (full)
    mask_reg_weight: float = 0.1  # lambda_reg: cross-entropy of the mask against 1
    bf_weight: float = 0.1  # lambda_bf: backward-forward consistency, paper eq. (BF)
    # weight of the translation column inside L_bf (1 = the paper's plain entrywise sum)
    bf_translation_weight: float = 1.0
    # the backward pass's PoseNet input (DepthPoseSystem.backward_poses): swap = the target
    # and source s trade places; mirror = the same, then the source slots in reverse order,
    # so I_t sits in the slot of its true time offset from I_s. Both are the paper's
    # "changing the order of the concatenation"; with swap the BF variants lost their
    # translation and collapsed (docs/learning.md section 9)
    bf_input: str = "mirror"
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
    # come in units of the mean scene depth, so nothing rewards shrinking every depth
    normalize_depth: bool = False
    # weight of (log mean disparity - log of the anchor level)^2: with normalize_depth the
    # disparity's level is free and can drift into the cap; this holds it at
    # beta + disparity_anchor_level * alpha (DispNet's disp = alpha sigmoid + beta). The
    # nearest pixels of a scene have 2-3x the mean disparity (2.8x on the demo's world),
    # so a level of 1/4 leaves them room below the cap and 1/2 does not
    disparity_anchor: float = 0.0
    disparity_anchor_level: float = 0.5
    # which mean the anchor holds: arithmetic (the mean disparity; its gradient moves every
    # disparity by the same amount, the far ones most relative to their size) | geometric
    # (exp of the mean log disparity; its gradient scales every disparity by the same
    # factor, which under normalize_depth no other term sees: it moves the level only).
    # Measured on the baseline preset at 64x208, three seeds: the same cost as arithmetic
    # (AbsRel 0.256 against 0.264; 0.228 without an anchor; docs/learning.md section 34)
    disparity_anchor_mean: str = "arithmetic"
    # weight of a one-sided anchor: relu(log q - log ceiling)^2 per image, q the image's
    # disparity_ceiling_quantile disparity, ceiling beta + disparity_ceiling_level * alpha;
    # its gradient scales the whole map (through the geometric mean, as the geometric
    # anchor's does) and only while the nearest pixels near the cap, so a level with room
    # is left where it is. Measured (docs/learning.md section 35): at 128x416 (0.9) no
    # pixel at the cap through step 3000; at 64x208 the training images' top pixels still
    # bring the level down (to 0.25-0.37 at 0.9, 0.33-0.42 at 0.97) and the baseline
    # preset's pose costs as with the anchors (five seeds: ATE 0.0371 at 0.9, 0.0351 at
    # 0.97, 0.0333 without). With the extra turn in place of flip and scale-crop it costs
    # about nothing (seeds 0-3: ATE 0.0285 with it at 0.97, 0.0281 without; five seeds
    # 0.0275, section 36), so the paper presets carry it, 1.0 at 0.97
    disparity_ceiling: float = 0.0
    disparity_ceiling_level: float = 0.9
    disparity_ceiling_quantile: float = 0.99
    # weight of relu(|z| - logit_barrier_level)^2, z DispNet's sigmoid inputs (averaged over
    # pixels, summed over scales), zero inside the band. A map whose logits run off to
    # +-thousands (a decoder's gain blown up by a few spiky steps) has no photometric
    # gradient left and stays collapsed for good; this term is then the one that pulls it
    # back. Level 12: the sigmoid's gradient there is 2.5e-5 of its peak; a healthy run's
    # logits reach ~9 on its spikiest batches (past 12 on 2 of bf seed 0's 1200 steps, at
    # 6 on 3-8 steps of a run; docs/learning.md section 39)
    logit_barrier: float = 0.0
    logit_barrier_level: float = 12.0
    # weight of (tx / tz)^2, the sideways part of each predicted translation (a car does not
    # slide sideways; under normalize_depth sideways motion moves pixels at the mean depth
    # exactly as a turn does, and a PoseNet can take one for the other)
    lateral_weight: float = 0.0
    # weight of the extra-turn consistency (not in SfMLearner or the paper): PoseNet also reads
    # the snippet with each source turned by a known yaw (a homography, exact for any depth),
    # and there its rotations must be those it gives the snippet as it is, composed with the
    # turns. The photometric loss asks the same only through the pixels; this asks it with
    # the turn known exactly, so that the response to a turn is measured, not recalled from
    # the place (`DepthPoseSystem.turn_consistency`). Off: on the demo world it raises the
    # held-out yaw correlation (0.90 / 0.81 -> 0.93 / 0.93 at 0.3) but the sideways steps
    # lose theirs, and on world 2 it over-reads the turns (docs/learning.md section 19)
    turn_consistency: float = 0.0
    turn_consistency_deg: float = 1.5  # the turn's rate, drawn in [-deg, deg] a frame
    # weight of the mirror consistency (needs model.pose_mirrored): the L1 size of half the
    # difference between PoseNet's plain reading and its mirrored one mapped back. The mean
    # alone leaves that difference free, and PoseNet fills it: it tells a mirrored image by
    # its traffic side and adds +-1.8 deg a frame of yaw to each reading, which cancel on the
    # training drives and not quite on a new one (docs/learning.md section 20); cpu_small: 0.3
    mirror_consistency: float = 0.0
    # the passes of PoseNet's reading (model.pose_passes) that the photometric loss sees, with
    # gradients into every pass (the turned-back view held fixed); 1: the single reading
    pose_passes: int = 1
    # monodepth2's per-pixel minimum instead of the paper's sum over sources (occlusions):
    # over t-1 / t+1, and for 5-frame snippets over t-2 / t+2 too, the two summed (one
    # minimum over all four leaves t±2's poses untrained, docs/learning.md section 42). Its
    # L_p is 1 (3 frames) or 2 (5 frames) terms where the sum is 2 or 4, so the other terms'
    # weights count 2x as much against it
    min_reprojection: bool = False
    # monodepth2's auto-mask: drop pixels the unwarped source already explains (no parallax:
    # a static camera, objects moving with it); needs min_reprojection
    automask: bool = False
    # a diagnostic for synthetic worlds, not a way to train: the target's true depth in
    # DispNet's place and the true moving objects masked out, so PoseNet alone learns, and
    # DispNet (not run) and its terms are left out. What this loss can teach PoseNet given a
    # perfect DispNet (docs/learning.md section 41). One process: DDP needs every weight used
    true_depth: bool = False
    # with true_depth: also mask, per source, the target pixels a nearer surface hides in
    # that source (occlusions, from the true depth and motion: geometry.hidden_in_source),
    # the pixels the attention variants' alpha is low on (benchmarks/attention_residual.py)
    true_occlusion: bool = False
    # with true_depth: also mask, per source, this share of the in-view pixels whose L1 at
    # the true depth and motion is largest (an oracle of what the attention's alpha removes)
    true_residual_drop: float = 0.0
    # with true_depth: the true disparity averaged over a box this many pixels wide (odd;
    # 0 = off), so that its edges are as smooth as a learnt disparity's
    true_depth_blur: int = 0


@dataclass
class AugmentConfig:
    scale_crop: bool = True  # random zoom in [1, 1.15] and crop back, intrinsics updated
    flip: bool = True  # horizontal flip with cx updated
    color_jitter: bool = True  # brightness/contrast/saturation, same for every frame
    # Temporal draws. On a few short drives PoseNet can recognise the place and recall its
    # motion instead of measuring it; the same target with another frame gap (the motion
    # scales) or played backwards (it inverts) makes recalling useless.
    max_stride: int = 1  # frame gap drawn in 1..max_stride for each snippet (1 = always 1)
    reverse: bool = False  # some snippets with their sources in reverse time order
    # How often `reverse` plays a snippet backwards. At 0.5 the place says nothing about the
    # sign of its motion, but the direction of travel must then be read from the images too,
    # and in a sharp turn it can be read wrong (docs/learning.md, section 16).
    reverse_probability: float = 0.5
    # Uneven gaps: with this probability each gap between neighbouring frames of a snippet
    # (target to the inner sources, inner to the outer ones) is 1 or 2 frames, drawn on its
    # own, so the sources' displacements no longer come in the ratios of a constant speed
    # (1 : 2 outwards, equal on both sides). On world 3 PoseNet reads a snippet's speed
    # profile at a slope of 0.05-0.11 (docs/learning.md section 33): it predicts the
    # constant speed of almost every training snippet instead of measuring each source.
    # Measured at 0.5 there (two seeds): the profile is read on one seed (slope 0.46) but the
    # steps come with twice the noise, and the snippet ATE gets worse on both (0.97x / 0.97x
    # constant velocity against 0.91x / 0.95x), so no preset turns it on.
    gap_jitter: float = 0.0
    # An extra turn: each source re-rendered as if the camera had turned at a rate drawn in
    # [-yaw_rate_deg, yaw_rate_deg] degrees a frame (a homography, exact for any depth), so
    # the same place comes with many yaw rates and only comparing the frames gives the turn.
    yaw_rate_deg: float = 0.0
    # Relighting: the networks see each snippet under a smooth random gain, the same for
    # every frame (log-gains drawn in +-relight on a 2 x 3 grid: top / bottom by left /
    # middle / right, bilinearly upsampled), the loss still the frames as recorded: a gain
    # fixed in image coordinates is not brightness-constant for a point that moves across
    # it, hence network inputs only (as monodepth2 does with its colour jitter). Measured
    # against the demo drive's yaw bias, which follows the drive's sun (docs/learning.md
    # section 23): relight=0.5 leaves it, -0.21 / -0.22 deg a frame against -0.20 / -0.21
    # (attention seeds 0 / 1), so no preset turns it on.
    relight: float = 0.0
    # Movers: with this probability a snippet comes to PoseNet with a patch that slides across
    # it on its own (`transforms.paste_mover`), the loss still the frames as recorded. On
    # world 2 the held-out drive's yaw error follows the cars that move by themselves (an
    # oncoming car filling the left of the view: +0.18 deg a frame), which the loss's masks
    # leave out; the patches are to teach PoseNet that motion of its own is not the camera's.
    # Measured at 0.5 (docs/learning.md section 27): the noise stops following the cars on
    # one world-2 seed of two but is no smaller, and grows by two thirds on the demo world
    # (yaw correlation 0.98 / 0.99 -> 0.95 / 0.97), so no preset turns it on.
    mover_probability: float = 0.0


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
    # Largest L2 norm of DispNet's and of PoseNet's gradient, each clipped apart; 0 = off.
    # Why: one batch whose gradient is many times the usual fills Adam's first moment for
    # ~10 steps while the second moment barely moves, so every weight steps ~3 x lr the same
    # way; in DispNet (no normalisation layers) that can multiply the decoder's gain within
    # a few steps and push the disparities into the sigmoid's floor for good (docs/learning.md
    # section 38). A clip above a network's usual norm acts only on such spikes.
    grad_clip_disp: float = 0.0
    grad_clip_pose: float = 0.0


@dataclass
class TrainConfig:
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
    # An exponential moving average of the weights (torch.optim.swa_utils), updated after
    # every step with this decay (0 = none): validation and the checkpoints' networks are
    # the average, the optimizer goes on with the weights it trains. 0.995 averages about
    # the last 200 steps; measured there, the attention variant's depth gains and the demo
    # drive's heading moves away from its target, so no preset turns it on (docs/learning.md
    # section 27).
    ema_decay: float = 0.0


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
    ("model.disp_init_level", lambda v: v is None or (_finite(v) and 0 < v < 1),
     "a number in (0, 1) or null"),
    ("model.disp_activation", lambda v: v in ("linear", "log"), "linear or log"),
    ("model.pose_width", lambda v: v is None or _above(0)(v), "a number > 0 or null"),
    ("model.pose_translation_scale", _above(0), "a number > 0"),
    ("model.pose_rotation_scale", _above(0), "a number > 0"),
    ("model.pose_zero_reference", lambda v: v in ZERO_REFERENCES,
     f"one of {', '.join(ZERO_REFERENCES)}"),
    ("model.pose_sideways", lambda v: v in SIDEWAYS, f"one of {', '.join(SIDEWAYS)}"),
    ("model.pose_input_norm", lambda v: v in POSE_INPUT_NORMS,
     f"one of {', '.join(POSE_INPUT_NORMS)}"),
    ("model.pose_contrast_floor", _above(0), "a number > 0"),
    ("model.pose_contrast_window", lambda v: _at_least(3)(v) and v % 2 == 1,
     "an odd integer >= 3"),
    ("model.pose_passes", _at_least(1), "an integer >= 1"),
    ("model.pose_input", lambda v: v in POSE_INPUTS, f"one of {', '.join(POSE_INPUTS)}"),
    ("loss.pose_passes", _at_least(1), "an integer >= 1"),
    ("model.pose_pass_translation", lambda v: v in PASS_TRANSLATIONS,
     f"one of {', '.join(PASS_TRANSLATIONS)}"),
    ("model.pose_mirror_cx", lambda v: v is None or (_finite(v) and 0 < v < 1),
     "null or a fraction of the width in (0, 1)"),
    ("loss.smooth_weight", _at_least(0), "a number >= 0"),
    ("loss.mask_reg_weight", _at_least(0), "a number >= 0"),
    ("loss.bf_weight", _at_least(0), "a number >= 0"),
    ("loss.bf_translation_weight", _at_least(0), "a number >= 0"),
    ("loss.bf_input", lambda v: v in BF_INPUTS, f"one of {', '.join(BF_INPUTS)}"),
    ("loss.ssim_weight", _within(0, 1), "a number in [0, 1]"),
    ("loss.num_scales", _within(1, 4), "1, 2, 3 or 4 (DispNet's output scales)"),
    ("loss.multiscale", lambda v: v in MULTISCALES, f"one of {', '.join(MULTISCALES)}"),
    ("loss.smoothness", lambda v: v in SMOOTHNESS, f"one of {', '.join(SMOOTHNESS)}"),
    ("loss.smooth_scale_decay", _above(0), "a number > 0"),
    ("loss.disparity_anchor", _at_least(0), "a number >= 0"),
    ("loss.lateral_weight", _at_least(0), "a number >= 0"),
    ("loss.turn_consistency", _at_least(0), "a number >= 0"),
    ("loss.turn_consistency_deg", _within(0, 10), "degrees a frame in [0, 10]"),
    ("loss.mirror_consistency", _at_least(0), "a number >= 0"),
    ("loss.disparity_anchor_level", lambda v: _finite(v) and 0 < v < 1, "a number in (0, 1)"),
    ("loss.disparity_anchor_mean", lambda v: v in ("arithmetic", "geometric"),
     "arithmetic or geometric"),
    ("loss.disparity_ceiling", _at_least(0), "a number >= 0"),
    ("loss.disparity_ceiling_level", lambda v: _finite(v) and 0 < v < 1, "a number in (0, 1)"),
    ("loss.disparity_ceiling_quantile", _within(0, 1), "a number in [0, 1]"),
    ("loss.logit_barrier", _at_least(0), "a number >= 0"),
    ("loss.logit_barrier_level", _above(0), "a number > 0"),
    ("data.snippet_length", lambda v: v in (3, 5), "3 or 5"),
    ("data.num_workers", _at_least(0), "an integer >= 0"),
    ("data.augment.max_stride", _at_least(1), "an integer >= 1 (1 = consecutive frames)"),
    ("data.augment.reverse_probability", _within(0, 1), "a probability in [0, 1]"),
    ("data.augment.gap_jitter", _within(0, 1), "a probability in [0, 1]"),
    ("data.augment.yaw_rate_deg", _within(0, 10), "degrees a frame in [0, 10]"),
    ("data.augment.relight", _within(0, 1.5), "a log-gain bound in [0, 1.5]"),
    ("data.augment.mover_probability", _within(0, 1), "a probability in [0, 1]"),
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
    ("train.ema_decay", lambda v: _finite(v) and 0 <= v < 1, "a number in [0, 1) (0 = none)"),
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
    if cfg.model.pose_input == "pairs" and cfg.model.pose_reversed_rotation:
        # a pair read with its sources in reverse order is the same pair: nothing to average
        return "model.pose_reversed_rotation", "false with model.pose_input=pairs"
    if cfg.model.pose_pass_translation == "last" and cfg.model.pose_sideways != "free":
        return "model.pose_pass_translation", "first with model.pose_sideways=circular"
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


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _yaml_problem(exc: Exception, *, with_line: bool) -> str:
    """What PyYAML objects to, in one line (its str() spans several)."""
    problem = getattr(exc, "problem", None) or _first_line(exc)
    mark = getattr(exc, "problem_mark", None)
    return f"{problem} at line {mark.line + 1}" if with_line and mark is not None else problem


def _read_yaml(path: Path):
    """The DictConfig of a YAML preset; InputError naming `path` for anything else."""
    import yaml
    from omegaconf import OmegaConf

    if not path.is_file():
        raise InputError(f"{path}: config file not found")
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise InputError(f"{path}: not readable ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not UTF-8 text (expected a YAML config)") from None
    try:
        # safe_load for the top-level type only: OmegaConf asserts or raises OSError on a
        # scalar; OmegaConf's own loader then reads the values (it takes 1e-4 as a float)
        tree = yaml.safe_load(text)
        if tree is not None and not isinstance(tree, dict):
            raise InputError(
                f"{path}: expected a YAML mapping of config sections (variant, model, loss, "
                f"data, optim, train), got a {'list' if isinstance(tree, list) else 'scalar'}"
            )
        return OmegaConf.create(text)
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML ({_yaml_problem(exc, with_line=True)})") from None


def _parse_override(override: str):
    import yaml
    from omegaconf import OmegaConf

    if "=" not in override:
        raise InputError(f"override {override!r}: expected key=value")
    try:
        return OmegaConf.from_dotlist([override])
    except yaml.YAMLError as exc:  # the value is parsed as YAML: `optim.lr=[1,`
        problem = _yaml_problem(exc, with_line=False)
        raise InputError(f"override {override}: not a valid value ({problem})") from None


def _schema_error(exc: Exception, where: str, *, key: bool = True) -> InputError:
    name = getattr(exc, "full_key", None) if key else None
    return InputError(f"{where}{name + ': ' if name else ''}{_first_line(exc)}")


def _merge(base, other, where: str, *, key: bool = True):
    """OmegaConf.merge, with schema errors (unknown key, wrong type) as InputError that
    starts with `where` and, if `key`, the offending key."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        return OmegaConf.merge(base, other)
    except (OmegaConfBaseException, TypeError) as exc:
        raise _schema_error(exc, where, key=key) from None


def _to_config(merged, prefix: str, origin: Callable[[str], str | None]) -> Config:
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:  # interpolations such as ${x} resolve only here
        return OmegaConf.to_object(merged)
    except OmegaConfBaseException as exc:
        by = origin(str(getattr(exc, "full_key", "")))
        if by is None:
            raise _schema_error(exc, prefix) from None
        raise InputError(f"{by}: {_first_line(exc)}") from None


def preset_path(name_or_path: str) -> Path:
    """A YAML path as given, or the packaged preset `name` (with or without .yaml)."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    if p.is_dir():
        raise InputError(f"{name_or_path}: a folder; expected a YAML config file or one of "
                         f"{', '.join(PRESETS)}")
    stem = p.name[:-5] if p.name.endswith(".yaml") else p.name
    packaged = Path(str(resources.files("egodepth") / "configs" / f"{stem}.yaml"))
    if p.parent == Path(".") and packaged.is_file():
        return packaged
    raise InputError(
        f"{name_or_path}: config file not found (expected a YAML path or one of "
        f"{', '.join(PRESETS)})"
    )


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> Config:
    """Defaults, then the YAML file at `path` (if any), then `key=value` overrides.

    An error names its source: `override optim.lr=abc: ...` for an override (merged one at
    a time for that), `PATH: ...` for the file.
    """
    from omegaconf import OmegaConf

    overrides = list(overrides or [])
    merged = OmegaConf.structured(Config)
    prefix = ""
    if path is not None:
        path = Path(path)
        prefix = f"{path}: "
        merged = _merge(merged, _read_yaml(path), prefix)
    for override in overrides:
        # the override's text holds its key, so the message need not repeat it
        merged = _merge(merged, _parse_override(override), f"override {override}: ", key=False)

    def origin(key: str) -> str | None:
        """The override that set `key` last, if any."""
        for override in reversed(overrides):
            if override.split("=", 1)[0].strip() == key:
                return f"override {override}"
        return None

    return _validate(_to_config(merged, prefix, origin), prefix, origin)


def config_from_dict(d: dict) -> Config:
    """Rebuild a Config from `Config.to_dict()` output (as stored in checkpoints).

    InputError (without a file name; the caller adds it) if `d` does not fit the schema.
    """
    from omegaconf import OmegaConf

    if not isinstance(d, dict):
        raise InputError(f"config: expected a mapping, got a {type(d).__name__}")
    merged = _merge(OmegaConf.structured(Config), d, "config: ")
    return _validate(_to_config(merged, "config: ", lambda key: None), "config: ")


def save_config(cfg: Config, path: str | Path) -> None:
    from omegaconf import OmegaConf

    Path(path).write_text(OmegaConf.to_yaml(OmegaConf.structured(cfg)))
