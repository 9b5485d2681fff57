data:
  image_size: 128
  margin_px: 30.0
  square: true
  scale_invariant_z: true
  allocentric: true
  root: data/ablation
  tool: LND
  train_split: TRAIN
  val_fraction: 0.1
  split_seed: 0
  max_frames: null
  n_model_points: 512
  model_points_seed: 0
  num_workers: 0
  cache_dir: /work/lw/cache
  augment:
    photometric: false
    brightness: 0.3
    contrast: 0.3
    saturation: 0.3
    hue: 0.03
    noise_std: 0.02
    blur_probability: 0.2
    box_shift: 0.0
    box_scale: 0.0
    roll_deg: 0.0
    occlusion_probability: 0.0
    occlusion_min: 0.2
    occlusion_max: 0.6
  pseudo_depth:
    n_points: null
    fill_iterations: 8
    support_kernel_px: 7
    seed: 0
  frame_cache:
    enabled: true
    context: 1.0
model:
  encoder: resnet18
  encoder_weights: null
  rotation: 9d
  rotation_init: random
loss:
  preset: full
  weights:
    rotation: 0.5338528208876637
    translation_xy: 1.3816356822574796
    translation_z: 0.7537078298264386
    seg: 9.47867594863468
    depth: 0.159988814926315
    points: 0.26166974560854467
    projection: 0.21019338091154413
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
  lr_schedule: cosine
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
  output_dir: runs/ablation
  max_steps_per_epoch: null
  log_every_steps: 10
eval:
  at_end: false
  splits:
  - TEST
  - TEST_OCC
  box_source: detector
  detector: null
  batch_size: 16
  checkpoint: best
tracking:
  enabled: true
  tracking_uri: null
  experiment: pico-ablation
  run_name: null
  log_checkpoint: true
  parent_run_id: null
  tags: {}
  system_metrics: null
  system_metrics_interval_s: null
  pose_images_every: 0
  pose_images_count: 8
