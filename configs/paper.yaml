# The paper's settings (PICO, Methodology and Experiments). Set data.root and data.tool on the command line:
#   accelerate launch train.py --config configs/paper.yaml data.root=/data/SurgRIPE data.tool=LND
data:
  root: /data/SurgRIPE
  tool: LND
  val_fraction: 0.1        # TRAIN split 90:10 into train/val
  image_size: 224          # crop = mask bbox + 30 px each side, resized to 224x224
  margin_px: 30
  square: false            # the paper resizes non-square crops (a limitation it names)
  scale_invariant_z: false
  num_workers: 4
model:
  encoder: resnet50
  encoder_weights: imagenet  # torchvision weights (downloaded into the torch hub cache when absent); `none`: random init
  rotation: 9d               # 9 values (tanh) projected to SO(3) by SVD
loss:
  preset: full               # seg + depth + projection (hull) + points + rotation + translation xy + z
train:
  epochs: 50
  batch_size: 8
  optimizer:
    lr: 1.0e-4
  early_stopping:
    patience: 10           # stop after 10 epochs without improvement of the validation loss
    monitor: val/loss
    mode: min
  output:
    dir: runs/paper
eval:
  splits: [TEST, TEST_OCC]
  box_source: detector     # the paper crops with its detector's boxes at test time; mask boxes: the upper bound
  detector: null           # eval.detector=<detector.pt> (pico-dist train-detector); unset: mask boxes, with a warning
tracking:
  experiment: pico-paper
