# `make demo`: small enough for a CPU, on the synthetic data set (surgripe pose prior) that `make demo` writes to
# data/demo. Configurable improvements over the paper's settings, all off in paper.yaml: square crops,
# scale-invariant z, allocentric rotation (why: docs/design/geometry.md, "What the network predicts"), rotation
# weight 3, a 128 px crop, bf16 on a CPU with native bf16 (fp32 elsewhere, slower) and channels-last
# (docs/training.md, "The training loop").
data:
  root: data/demo
  tool: LND
  image_size: 128
  square: true             # square crops: no aspect distortion (a limitation the paper names)
  scale_invariant_z: true  # z divided by the crop's resize ratio, so z is learnable from the crop alone
  allocentric: true        # rotation relative to the crop's viewing ray: the same picture, the same target
  num_workers: 1
  n_model_points: 512
model:
  encoder: resnet18
  encoder_weights: null
loss:
  preset: full
  weights:
    rotation: 3.0          # the rotation term weighted 3x: on a short schedule rotation is the slowest to learn
train:
  epochs: 10
  batch_size: 8
  optimizer:
    lr: 1.0e-3
  schedule:
    name: cosine
  precision:
    mixed_precision: bf16    # CPU autocast where the CPU has native bf16 (AVX512-BF16/AMX): faster steps, more of them
    channels_last: true
  early_stopping:
    patience: 10
  output:
    dir: runs/demo
eval:
  splits: [TEST, TEST_OCC]
  box_source: detector     # the paper's test-time protocol; mask boxes beside it as an upper bound
  detector: null           # `make demo` trains one first and passes eval.detector=runs/demo/detector
tracking:
  experiment: pico-demo
