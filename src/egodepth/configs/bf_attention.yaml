# bf_attention: attention gates + backward-forward consistency: the paper's full model.
# lambda_smo = lambda_reg = lambda_bf = 0.1 (paper Sec. III, eq. full), and the SfMLearner
# training the paper builds on: Adam lr 2e-4, beta1 0.9, batch 4, 128x416, 3-frame snippets.
variant: bf_attention
model:
  width: 1.0
  rotation: euler
  # Not the paper's choices but details it leaves open (SfMLearner: 0.01 and 0.01, raw depth):
  # with raw depth the disparities run into DispNet's sigmoid cap in the first few hundred
  # steps and the depth collapses to a constant; see loss.normalize_depth and README
  # "What the learning study found". SfMLearner's exact recipe: loss.normalize_depth=false
  # model.pose_translation_scale=0.01 model.pose_rotation_scale=0.01.
  pose_translation_scale: 0.1
  pose_rotation_scale: 0.2
loss:
  normalize_depth: true
  smooth_weight: 0.1
  mask_reg_weight: 0.1
  bf_weight: 0.1
  ssim_weight: 0.0
  num_scales: 4
  # Not the paper's either (it leaves the level of the disparity open): under normalize_depth
  # that level is free, and at 128x416 it drifts until the nearest road rows sit at the cap
  # (4.3 % of the pixels by step 3000). A hinge on each image's 99th-percentile disparity
  # over 0.97 of the range scales the map down only then (docs/learning.md sections 35-36)
  disparity_ceiling: 1.0
  disparity_ceiling_level: 0.97
  # Not the paper's either: DispNet's sigmoid inputs held within +-12 by a barrier that is
  # exactly zero inside. A fall to the floor (a few spiky steps blow up the decoder's gain,
  # every logit runs into the thousands) leaves the photometric loss no gradient, and the
  # run ends at constant depth for good: bf's seed 0 did at 64x208 despite the clip. With
  # the barrier such a constructed fall comes back within 10 steps; a healthy run is the
  # same run bit for bit until a batch's logits leave the band (attention seed 0: never;
  # bf seed 0: 2 steps of 1200; train/barrier_steps counts them; docs/learning.md section
  # 39). Without it: loss.logit_barrier=0
  logit_barrier: 1.0
data:
  height: 128
  width: 416
  snippet_length: 3
  num_workers: 4
  # The paper names no augmentation; SfMLearner's flip and scale-crop let PoseNet recall the
  # training drives' turns instead of measuring them (docs/learning.md section 6). Instead
  # each source is re-rendered as if the camera had turned at up to 1.5 deg a frame more
  # (exact for any depth). With the ceiling, at 64x208 over five seeds: AbsRel 0.222 ->
  # 0.212, snippet ATE 0.0333 -> 0.0275 (SfmLearner-Pytorch 0.277 / 0.041); at 128x416 no
  # pixel at the cap through step 3000, but a yaw bias without the flip (section 36).
  # SfMLearner's: data.augment.flip=true data.augment.scale_crop=true
  # data.augment.yaw_rate_deg=0 loss.disparity_ceiling=0
  augment:
    flip: false
    scale_crop: false
    yaw_rate_deg: 1.5
optim:
  lr: 2.0e-4
  beta1: 0.9
  beta2: 0.999
  batch_size: 4
  # Not the paper's either (it names no clipping): DispNet's gradient clipped at norm 1, above
  # its usual 0.03-0.4, so only spikes are cut. Without it bf_attention's seed 1 at 64x208
  # breaks at step ~1010: batches with a close, uniform car give DispNet gradients 15-50x the
  # usual, Adam steps every weight their way for ~10 steps, the decoder's gain blows up and
  # the disparities fall to the sigmoid's floor for good. PoseNet's (usually 1-3) is left
  # alone: clipped at 1 too, the baseline lost depth on two seeds. On one machine the clip
  # moves the baseline's AbsRel by at most 0.004 over four seeds (docs/learning.md section
  # 39: section 38's larger cost was another CPU's). It does not stop every fall to the
  # floor (loss.logit_barrier undoes one). Unclipped: optim.grad_clip_disp=0
  grad_clip_disp: 1.0
train:
  max_steps: 200000
  val_every: 1000
  val_batches: 50
  log_every: 50
  image_every: 1000
  checkpoint_every: 1000
