# `make demo`: a few minutes on a 2-core CPU, on the synthetic data set that `make demo` writes to data/demo.
data:
  root: data/demo
  tool: LND
  image_size: 96
  square: true             # configurable improvements (off in paper.yaml): square crops and a z target
  scale_invariant_z: true  # divided by the crop's resize ratio, so z is learnable from the crop alone
  num_workers: 1
  n_model_points: 512
model:
  encoder: resnet18
  encoder_weights: null
loss:
  preset: full
train:
  epochs: 8
  batch_size: 8
  lr: 1.0e-3
  lr_schedule: cosine
  patience: 10
  output_dir: runs/demo
eval:
  splits: [TEST, TEST_OCC]
tracking:
  experiment: pico-demo
