data:
  root: data/accuracy
  tool: LND
  train_split: TRAIN
  val_fraction: 0.1
  split_seed: 0
  max_frames: null
  image_size: 128
  margin_px: 30.0
  square: true
  scale_invariant_z: true
  allocentric: true
  n_model_points: 512
  num_workers: 1
  cache_dir: null
  augment:
    photometric: true
    box_shift: 0.0
    box_scale: 0.0
    roll_deg: 15.0
model:
  encoder: resnet18
  encoder_weights: null
  rotation: 9d
  rotation_init: random
loss:
  preset: full
  weights:
    rotation: 3.0
    seg: 2.0
  depth_si_lambda: 1.0
  projection_hull: concave
  projection_hull_ratio: 0.3
  projection_hull_points: 256
  soft_points: 512
  soft_grid_px: 56
  soft_sigma_px: 1.0
train:
  epochs: 16
  batch_size: 8
  lr: 0.001
  weight_decay: 0.0
  grad_accum_steps: 1
  clip_grad_norm: null
  lr_schedule: step
  lr_step_epochs: 20
  lr_gamma: 0.1
  warmup_epochs: 0
  seed: 0
  mixed_precision: bf16
  sync_batchnorm: false
  channels_last: true
  patience: 10
  monitor: val/loss
  monitor_mode: min
  min_delta: 0.0
  resume: none
  output_dir: runs/accuracy
  max_steps_per_epoch: null
  log_every_steps: 10
eval:
  at_end: true
  splits:
  - TEST
  - TEST_OCC
  box_source: mask
  batch_size: 16
  checkpoint: best
tracking:
  enabled: false
  tracking_uri: null
  experiment: pico-accuracy
  run_name: null
  log_checkpoint: true
