# cpu_small: the full model (bf_attention) sized for a 2-core CPU: half-width networks,
# 64x208 inputs (half the paper's 128x416), a short schedule. Same losses as the paper;
# override the variant with variant=baseline etc. Three changes make a schedule of ~1/100
# of the paper's learn pose at all (measured on the `make demo` world after 1000 steps, as
# snippet ATE on its held-out drive; straight ahead at constant velocity scores 0.042):
# - PoseNet rotation output scale 0.2 instead of SfMLearner's 0.01 (translation keeps 0.01).
#   Monocular depth takes the scale of the translations; with equal scales the network
#   fakes yaw with sideways motion (predicted yaw 37x too small, lateral translation 20x
#   too large). Scale 0.1 alone: ATE 0.124 (SfMLearner's scales with SSIM 0.85 instead:
#   0.193); with the two below, 0.2 gives 0.050 and 0.036 (seeds 0, 1). Scale 1.0 (ATE
#   0.054), or translation scale 0.05 with rotation 1.0, let the disparity run into the
#   sigmoid's cap everywhere: the depth collapses to a constant.
# - 5-frame snippets (SfMLearner's pose setting): the four poses of an evaluation snippet
#   come from one PoseNet pass and share one scale (0.096 -> 0.058 at rotation scale 0.1).
# - Adam lr 5e-4 instead of 2e-4 (0.124 -> 0.096 at rotation scale 0.1; 1e-3: 0.117).
variant: bf_attention
model:
  width: 0.5
  rotation: euler
  pose_rotation_scale: 0.2
loss:
  smooth_weight: 0.1
  mask_reg_weight: 0.1
  bf_weight: 0.1
  ssim_weight: 0.0
  num_scales: 4
data:
  height: 64
  width: 208
  snippet_length: 5
  num_workers: 1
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
