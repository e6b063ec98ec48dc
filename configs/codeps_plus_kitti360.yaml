# CoDEPS(+) baseline on KITTI-360 (paper "Baselines", Table I): CoDEPS's ResNet-101 encoder over
# each of the past five frames, a spatio-temporal convolutional forecasting block
# (src/model/st_conv.rs, docs/architecture.md "Baselines"), and the CoDEPS depth / semantic /
# instance decoders. Encoder, decoders and PoseNet start from a converted CoDEPS checkpoint; the
# forecasting block is new:
#   python tools/convert_weights.py codeps --input cityscapes_pretrain.pth --trust-pickle --output checkpoints/pretrained/codeps.safetensors
name: codeps_plus_kitti360
seed: 0
device: auto
precision: fp32
model:
  name: codeps_plus
  codeps_plus:
    past_frames: 5
  init:
    - file: checkpoints/pretrained/codeps.safetensors
      prefix: ""
      allow_missing: [forecast.]
  # CoDEPS's PoseNet was trained on ImageNet-normalised pairs
  pose_input: imagenet
data:
  kind: kitti360
  root: data/KITTI-360
  cache_dir: checkpoints/cache   # LiDAR depth cache outside the (often read-only) dataset
  resize: [192, 704]
  label_set: codeps14
  past_frames: 5
  horizons: [0, 1, 3, 5]
  batch_size: 4
  workers: 8
  prefetch: 8
optim:
  kind: adam
  lr: 1.0e-4
schedule:
  kind: constant
train:
  steps: 100000
  checkpoint_every: 2000
  keep_last: 3
  log_every: 50
  image_every: 1000
