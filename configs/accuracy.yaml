# benchmarks/accuracy.py: `rt` against `full` on one synthetic LND set (surgripe prior); its wall time is in
# benchmarks/results/accuracy.json. The same settings as configs/demo.yaml, trained longer on more frames.
# Deviations from the paper
# (configurable, all off in paper.yaml): square crops, scale-invariant z, allocentric rotation, rotation weight 3,
# bf16 on a CPU with native bf16 (fp32 elsewhere), channels-last.
data:
  root: data/accuracy
  tool: LND
  image_size: 128
  square: true
  scale_invariant_z: true
  allocentric: true
  num_workers: 1
  n_model_points: 512
model:
  encoder: resnet18
  encoder_weights: null
loss:
  preset: full
  weights:
    rotation: 3.0
train:
  epochs: 16
  batch_size: 8
  optimizer:
    lr: 1.0e-3
  schedule:
    name: cosine
  precision:
    mixed_precision: bf16
    channels_last: true
  early_stopping:
    patience: 10
  output:
    dir: runs/accuracy
eval:
  splits: [TEST, TEST_OCC]
  box_source: detector     # with eval.detector=<detector.pt>; unset: mask boxes (the upper bound), with a warning
tracking:
  enabled: false
  experiment: pico-accuracy
