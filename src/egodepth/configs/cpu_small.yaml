# cpu_small: the recommended preset on a CPU. The attention variant at half width and 64x208
# (half the paper's 128x416), 5-frame snippets, Adam lr 5e-4, and a PoseNet that reads every
# snippet mirrored, as local contrast, in two passes. The same losses as the paper; another
# variant is variant=bf_attention etc. `make demo` trains it for 2500 steps (README).
# What each setting bought is measured in docs/learning.md (the section beside it).
variant: attention
model:
  width: 0.5
  rotation: euler
  # translations in units of the mean depth; rotations not traded for sideways motion (s. 1-2)
  pose_translation_scale: 0.1
  pose_rotation_scale: 0.2
  # read as it is and flipped left-right, the two averaged: no side preferred (s. 20-22)
  pose_mirrored: true
  # local contrast over 25 pixels: the sun's shading is less of a cue to a turn (s. 23-25)
  pose_input_norm: local_contrast
  pose_contrast_window: 25
  # a second pass on the sources turned back by the first's rotation (s. 28)
  pose_passes: 2
loss:
  smooth_weight: 0.1
  mask_reg_weight: 0.1
  bf_weight: 0.1
  ssim_weight: 0.0
  num_scales: 4
  # warp with depth / its mean: raw depth collapses to a constant (s. 1)
  normalize_depth: true
  # the mean disparity held at a quarter of DispNet's range, so the nearest road rows keep
  # room below the cap (s. 10)
  disparity_anchor: 0.1
  disparity_anchor_level: 0.25
  # the plain and mirrored readings kept together (s. 21)
  mirror_consistency: 0.3
  # the loss trains through both passes (s. 28)
  pose_passes: 2
data:
  height: 64
  width: 208
  snippet_length: 5
  num_workers: 1
  # an extra turn of up to 1.5 deg a frame instead of flip and scale-crop, with which
  # PoseNet recalls the training drives' turns rather than measuring them (s. 6)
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
