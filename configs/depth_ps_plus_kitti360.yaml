# [Depth + PS](+) baseline on KITTI-360 (paper "Baselines", Table I): a depth forecaster
# (`depth.*`: Swin-T, spatio-temporal and forecasting modules, CoDEPS depth decoder) and a panoptic
# forecaster (`panoptic.*`: the same trunk, CoDEPS semantic + instance heads), no shared weights.
# Both encoders start from Swin-T, the decoders and PoseNet from CoDEPS (PoseNet fed
# ImageNet-normalised pairs, as CoDEPS trained it):
#   python tools/convert_weights.py swin --input swin_tiny_patch4_window7_224.pth --output checkpoints/pretrained/swin_tiny.safetensors
#   python tools/convert_weights.py codeps --input cityscapes_pretrain.pth --trust-pickle --only depth_head --output checkpoints/pretrained/codeps_depth_head.safetensors
#   python tools/convert_weights.py codeps --input cityscapes_pretrain.pth --trust-pickle --only semantic_head,instance_head --output checkpoints/pretrained/codeps_panoptic.safetensors
#   python tools/convert_weights.py codeps --input cityscapes_pretrain.pth --trust-pickle --only pose --output checkpoints/pretrained/codeps_pose.safetensors
# Together (default) or apart: `--set model.depth_ps_plus.train=depth`, then a second run with
# `train=panoptic` whose `model.init` adds the first run's checkpoint at prefix `depth.`
# (src/model/depth_ps_plus.rs).
name: depth_ps_plus_kitti360
seed: 0
device: auto
precision: fp32
model:
  name: depth_ps_plus
  depth_ps_plus:
    train: both
  init:
    - file: checkpoints/pretrained/swin_tiny.safetensors
      prefix: depth.encoder.
      allow_missing: [norm0., norm1., norm2., norm3.]
    - file: checkpoints/pretrained/swin_tiny.safetensors
      prefix: panoptic.encoder.
      allow_missing: [norm0., norm1., norm2., norm3.]
    - file: checkpoints/pretrained/codeps_depth_head.safetensors
      prefix: depth.
      allow_missing: [encoder., temporal., forecast., adapter.]
    - file: checkpoints/pretrained/codeps_panoptic.safetensors
      prefix: panoptic.
      allow_missing: [encoder., temporal., forecast., adapter.]
    - file: checkpoints/pretrained/codeps_pose.safetensors
      prefix: ""
      allow_missing: [depth., panoptic.]
  pose_input: imagenet
data:
  kind: kitti360
  root: data/KITTI-360
  cache_dir: checkpoints/cache   # LiDAR depth cache outside the (often read-only) dataset
  resize: [192, 704]
  label_set: codeps14
  past_frames: 4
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
