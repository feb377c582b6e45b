# bf: the baseline plus the backward-forward SE(3) consistency loss (paper III-B).
# The paper's settings: lambda_smo = lambda_reg = lambda_bf = 0.1 (eq. full) and the SfMLearner
# training it builds on (Adam lr 2e-4, beta1 0.9, batch 4, 128x416, 3-frame snippets).
# Where the paper is silent, four details keep the depth from collapsing; every one is
# documented in docs/configuration.md and measured in docs/learning.md. SfMLearner's exact
# recipe: loss.normalize_depth=false model.pose_translation_scale=0.01
# model.pose_rotation_scale=0.01 loss.disparity_ceiling=0 loss.logit_barrier=0
# optim.grad_clip_disp=0 data.augment.yaw_rate_deg=0 data.augment.flip=true
# data.augment.scale_crop=true
variant: bf
model:
  width: 1.0
  rotation: euler
  # output scales for translations in units of the mean depth (loss.normalize_depth) and
  # rotations that are not traded for sideways motion (docs/learning.md sections 1-2)
  pose_translation_scale: 0.1
  pose_rotation_scale: 0.2
loss:
  # warp with depth / its mean: with raw depth the disparities run into DispNet's cap within
  # a few hundred steps and the depth collapses to a constant (docs/learning.md section 1)
  normalize_depth: true
  smooth_weight: 0.1
  mask_reg_weight: 0.1
  bf_weight: 0.1
  ssim_weight: 0.0
  num_scales: 4
  # the disparity's free level held below the cap only where an image's nearest pixels
  # reach it (docs/learning.md sections 35-36)
  disparity_ceiling: 1.0
  disparity_ceiling_level: 0.97
  # DispNet's sigmoid inputs held inside +-12 by a term that is zero there: undoes a fall to
  # the floor (docs/learning.md section 39)
  logit_barrier: 1.0
data:
  height: 128
  width: 416
  snippet_length: 3
  num_workers: 4
  # an extra turn of up to 1.5 deg a frame instead of SfMLearner's flip and scale-crop, with
  # which PoseNet recalls the training drives' turns (docs/learning.md sections 6, 36)
  augment:
    flip: false
    scale_crop: false
    yaw_rate_deg: 1.5
optim:
  lr: 2.0e-4
  beta1: 0.9
  beta2: 0.999
  batch_size: 4
  # DispNet's gradient clipped at norm 1, above its usual 0.03-0.4: only spikes are cut, the
  # ones that can blow up its decoder (docs/learning.md sections 38-39)
  grad_clip_disp: 1.0
train:
  max_steps: 200000
  val_every: 1000
  val_batches: 50
  log_every: 50
  image_every: 1000
  checkpoint_every: 1000
