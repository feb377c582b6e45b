# cpu_small: the recommended preset, sized for a 2-core CPU: the attention variant with a
# mirrored PoseNet that reads local contrast in two passes (`egodepth reproduce --seeds 0 1
# 2`, 1500 steps: AbsRel 0.239 +- 0.013, the best depth of the four, snippet ATE 0.019 +-
# 0.001; bf_attention 0.242 and 0.017, bf 0.259 and 0.017, at 1.5-1.6x the time a step,
# baseline 0.247 and 0.021; reading once, attention 0.230 and 0.022),
# half-width networks, 64x208 inputs (half the
# paper's 128x416), a short schedule. Same losses as the paper; override the variant with
# variant=bf_attention etc. Measured on the
# `make demo` world after 1000 steps (snippet ATE on its held-out drive; straight ahead at
# constant velocity scores 0.042), README "What the learning study found":
# - loss.normalize_depth (Wang et al. 2018), translation output scale 0.1: with SfMLearner's
#   raw depth every disparity runs into the sigmoid's cap in the first few hundred steps
#   (explainability variants: 100 % of pixels, AbsRel = constant depth). Warping with
#   depth / its mean leaves nothing that rewards shrinking depth: baseline AbsRel 0.459 ->
#   0.317 / 0.344, ATE 0.049-0.136 -> 0.031 / 0.028 (seeds 0 / 1). Translations are then in units
#   of the mean scene depth (~0.1 a frame), hence scale 0.1.
# - PoseNet rotation output scale 0.2 instead of 0.01: with equal scales the network fakes
#   yaw with sideways motion, which moves pixels far more per unit of output.
# - 5-frame snippets (SfMLearner's pose setting): the four poses of an evaluation snippet
#   come from one PoseNet pass and share one scale.
# - Adam lr 5e-4 instead of 2e-4 (the earlier study: 0.124 -> 0.096; 1e-3: 0.117).
# - Augmentation: an extra turn of up to 1.5 deg a frame instead of flip and scale-crop.
#   On a few short drives PoseNet learns which place turns how much: yaw gain ~1 on the
#   training drives, 0.1-0.25 on the held-out one. Re-rendering the sources as if the camera
#   had turned more or less (a homography, exact for any depth) leaves comparing the frames
#   as the only way to the turn: held-out yaw gain 0.25 / 0.09 -> 0.37 / 0.71, snippet ATE
#   0.032 / 0.040 -> 0.030 / 0.024 (baseline, seeds 0 / 1). Flip and scale-crop off: AbsRel
#   0.299 +- 0.034 (3 seeds) -> 0.257 / 0.249. docs/learning.md, section 6.
variant: attention
model:
  width: 0.5
  rotation: euler
  pose_translation_scale: 0.1
  pose_rotation_scale: 0.2
  # PoseNet reads every snippet as it is and flipped left-right and averages the two, the
  # mirrored one mapped back (tx, turn and roll change sign): it cannot prefer one side, and
  # a left turn teaches the mirrored right turn. With loss.mirror_consistency (below), on
  # the demo world, attention seeds 0 / 1 / 2: raw snippet ATE 0.0268 / 0.0300 / 0.0301 ->
  # 0.0235 / 0.0254 / 0.0225, held-out yaw correlation 0.90 / 0.81 / 0.90 -> 0.98 / 0.97 /
  # 0.98; every variant's mean raw ATE better (3 seeds each); worlds 2 and 3 better seed for
  # seed. What it leaves on the demo drive is a bias, -0.16 to -0.29 deg a frame in every
  # variant and seed (heading 28-33 deg of 51.4); `eval-pose --pose-passes 5` comes to 46-49
  # deg by over-reading the sharp turn. Costs 1.01-1.15x a step. docs/learning.md 20-22. The
  # bias is the right lane's parallax read as a left turn, discounted on the training drives
  # and, under a sun the network has not seen there, too little (section 23).
  pose_mirrored: true
  # PoseNet reads each frame as local contrast, (I - mean) / std over a 25-pixel window,
  # instead of SfMLearner's (I - 0.5) / 0.5: the sun's shading of a street is then less of
  # a cue to a turn. Demo world, attention seeds 0 / 1 / 2: yaw bias -0.20 to -0.21 ->
  # -0.058 / -0.111 / -0.122 deg a frame, heading 28-33 -> 39-41 deg of 51.4; the mean raw
  # snippet ATE better on all three worlds (docs/learning.md section 24). Adopted with all
  # four variants x 3 seeds run again (section 25): every variant's mean AbsRel, raw ATE and
  # heading better, the bias -0.19..-0.23 -> -0.05..-0.10 deg a frame. A 9-pixel window
  # halves the bias but adds noise (section 23).
  pose_input_norm: local_contrast
  pose_contrast_window: 25
  # PoseNet reads every snippet in two passes, the second on the sources turned back by the
  # rotation of the first (a homography, exact for any depth), and the loss trains through
  # both (loss.pose_passes below). A single reading left the held-out drive's turns short by
  # a bias and a slope below 1; the second pass reads what is left. Attention, seeds 0 / 1,
  # one pass -> two (docs/learning.md section 28): demo world raw snippet ATE 0.0245 / 0.0194
  # -> 0.0212 / 0.0182, heading 34.6 / 41.5 -> 43.8 / 55.0 deg of 51.4, yaw bias -0.11 /
  # -0.12 -> -0.02 / -0.00 deg a frame; world 3 ATE 0.97x / 1.15x -> 0.87x / 1.00x constant
  # velocity, yaw correlation 0.47 / 0.44 -> 0.69 / 0.81. Costs 1.2-1.3x a training step.
  # eval-pose --pose-passes 1 scores the single reading (the paper's protocol).
  pose_passes: 2
loss:
  smooth_weight: 0.1
  mask_reg_weight: 0.1
  bf_weight: 0.1
  ssim_weight: 0.0
  num_scales: 4
  normalize_depth: true
  # Hold the mean disparity at a quarter of the sigmoid's range. Under normalize_depth its
  # level is free and drifts; the nearest road rows (2.8x the mean disparity) then reach the
  # cap, where the sigmoid has no gradient (baseline: 8-12 % of pixels there after 1500
  # steps). Baseline seeds 0 / 1: cap 11.5 / 12.0 % -> 0 / 0 %, AbsRel 0.293 / 0.289 ->
  # 0.278 / 0.276, snippet ATE 0.032 / 0.028 -> 0.035 / 0.026 (docs/learning.md section 10).
  disparity_anchor: 0.1
  disparity_anchor_level: 0.25
  # Half the difference of the plain and the mirrored reading, charged: the mean alone
  # leaves it free and PoseNet fills it with +-1.8 deg a frame of yaw that tells a mirrored
  # image by its traffic side and cancels on the training drives only. 0.3 rather than 1:
  # depth AbsRel 0.242 / 0.267 / 0.284 at 1 -> 0.245 / 0.216 / 0.237 (docs/learning.md s. 21).
  mirror_consistency: 0.3
  # the loss sees PoseNet's two-pass reading (model.pose_passes) and trains both passes; read
  # twice but trained on one, the demo drive's heading still comes to 46.9-48.2 deg on seeds
  # 0-2, and the bias stays (-0.06 to -0.11 deg a frame; section 28)
  pose_passes: 2
data:
  height: 64
  width: 208
  snippet_length: 5
  num_workers: 1
  augment:
    flip: false
    scale_crop: false
    yaw_rate_deg: 1.5
optim:
  lr: 5.0e-4
  beta1: 0.9
  beta2: 0.999
  batch_size: 4
train:
  max_steps: 2000
  val_every: 250
  val_batches: 10
  log_every: 10
  image_every: 250
  checkpoint_every: 250
