# bf_attention: attention gates + backward-forward consistency: the paper's full model.
# lambda_smo = lambda_reg = lambda_bf = 0.1 (paper Sec. III, eq. full), and the SfMLearner
# training the paper builds on: Adam lr 2e-4, beta1 0.9, batch 4, 128x416, 3-frame snippets.
variant: bf_attention
model:
  width: 1.0
  rotation: euler
loss:
  smooth_weight: 0.1
  mask_reg_weight: 0.1
  bf_weight: 0.1
  ssim_weight: 0.0
  num_scales: 4
data:
  height: 128
  width: 416
  snippet_length: 3
  num_workers: 4
optim:
  lr: 2.0e-4
  beta1: 0.9
  beta2: 0.999
  batch_size: 4
train:
  max_steps: 200000
  val_every: 1000
  val_batches: 50
  log_every: 50
  image_every: 1000
  checkpoint_every: 1000
