# Oracle on KITTI-360 (paper Table I, "Oracle †"): PDCast's Swin-T encoder, adapter and CoDEPS
# decoders without the temporal and forecasting modules, fed the target frame t+Δ itself
# (src/model/oracle.rs). Same initialisation as PDCast:
#   python tools/convert_weights.py swin --input swin_tiny_patch4_window7_224.pth --output checkpoints/pretrained/swin_tiny.safetensors
#   python tools/convert_weights.py codeps --input cityscapes_pretrain.pth --trust-pickle --only decoders --output checkpoints/pretrained/codeps_decoders.safetensors
#   python tools/convert_weights.py codeps --input cityscapes_pretrain.pth --trust-pickle --only pose --output checkpoints/pretrained/codeps_pose.safetensors
name: oracle_kitti360
seed: 0
device: auto
precision: fp32
model:
  name: oracle
  init:
    - file: checkpoints/pretrained/swin_tiny.safetensors
      prefix: encoder.
      allow_missing: [norm0., norm1., norm2., norm3.]
    - file: checkpoints/pretrained/codeps_decoders.safetensors
      prefix: ""
      allow_missing: [encoder., adapter., pose.]
    - file: checkpoints/pretrained/codeps_pose.safetensors
      prefix: ""
      allow_missing: [encoder., adapter., depth_head., semantic_head., instance_head.]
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
