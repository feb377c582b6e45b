# cpu_small: the full model (bf_attention) sized for a 2-core CPU: half-width networks,
# 64x208 inputs (half the paper's 128x416), a short schedule. Same losses and optimizer as
# the paper; override the variant with variant=baseline etc.
variant: bf_attention
model:
  width: 0.5
  rotation: euler
loss:
  smooth_weight: 0.1
  mask_reg_weight: 0.1
  bf_weight: 0.1
  ssim_weight: 0.0
  num_scales: 4
data:
  height: 64
  width: 208
  snippet_length: 3
  num_workers: 1
optim:
  lr: 2.0e-4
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
