# `make ablation` (benchmarks/ablation.py): the paper's Table 2 grid (6 presets x 3 seeds, LND) on the synthetic
# benchmark, sized by benchmarks/ablation_budget.py (benchmarks/results/ablation_budget.json) to fit 100 minutes
# on a 2-core CPU with two trials at once.
# The same deviations from the paper as configs/demo.yaml (configurable, all off in paper.yaml): square crops,
# scale-invariant z, allocentric rotation, rotation weight 3, bf16 where the CPU has it natively, channels-last.
data:
  root: data/ablation
  tool: LND
  image_size: 128
  square: true
  scale_invariant_z: true
  allocentric: true
  num_workers: 0           # one core per trial: a loader process would take it from the trial beside it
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
    dir: runs/ablation
eval:
  splits: [TEST, TEST_OCC]
tracking:
  experiment: pico-ablation
  pose_images_every: 0
