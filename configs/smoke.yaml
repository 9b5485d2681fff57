# Seconds on a CPU: for tests. Point data.root at a (synthetic) data set.
data:
  root: data/smoke
  tool: LND
  image_size: 64
  max_frames: 16
  val_fraction: 0.25
  num_workers: 0
  n_model_points: 256
model:
  encoder: resnet18
  encoder_weights: null
loss:
  preset: full
  projection_hull_points: 128
train:
  epochs: 2
  batch_size: 4
  optimizer:
    lr: 1.0e-3
  early_stopping:
    patience: 10
  output:
    dir: runs/smoke
eval:
  at_end: true
  splits: [TEST]
  box_source: mask  # no detector in a smoke run (tests pass eval.box_source=detector eval.detector=...)
  batch_size: 8
tracking:
  enabled: false
  experiment: pico-smoke
  pose_images_every: 0  # no validation pose grids (tests turn them on)
