# PDCast for depth forecasting on KITTI raw with the Eigen split (the paper's Tab. III: Δt = 1, 3
# and 5 frames at 10 Hz). The whole PDCast model is trained, as in the other two tasks (same
# architecture, initialisation and checkpoint layout); KITTI raw has no panoptic labels, so its
# batches carry none and only the photometric and smoothness terms train it — the panoptic
# decoder keeps its CoDEPS initialisation and is not scored. Training uses Monodepth2's
# `eigen_zhou` split; evaluation the Eigen test list (`--set data.val_split=test`), where
# `entry_frame: each-target` makes every listed frame the target of every horizon
# (t = entry − Δ; entries without their past frames are dropped and counted, none for a
# missing future frame), scored with the Garg crop, the 80 m cap and per-image median scaling
# (docs/datasets.md "KITTI raw / Eigen", docs/metrics.md).
#   python tools/convert_weights.py swin --input swin_tiny_patch4_window7_224.pth --output checkpoints/pretrained/swin_tiny.safetensors
#   python tools/convert_weights.py codeps --input codeps_kitti360.pth --trust-pickle --only decoders --output checkpoints/pretrained/codeps_decoders.safetensors
#   python tools/convert_weights.py codeps --input codeps_kitti360.pth --trust-pickle --only pose --output checkpoints/pretrained/codeps_pose.safetensors
# Evaluate: pdcast eval --config configs/pdcast_kitti_eigen.yaml --set data.val_split=test --checkpoint RUN/step-*.safetensors
name: pdcast_kitti_eigen
seed: 0
device: auto
precision: fp32
model:
  name: pdcast
  init:
    - file: checkpoints/pretrained/swin_tiny.safetensors
      prefix: encoder.
      allow_missing: [norm0., norm1., norm2., norm3.]
    - file: checkpoints/pretrained/codeps_decoders.safetensors
      prefix: ""
      allow_missing: [encoder., temporal., forecast., adapter., pose.]
    - file: checkpoints/pretrained/codeps_pose.safetensors
      prefix: ""
      allow_missing: [encoder., temporal., forecast., adapter., depth_head., semantic_head., instance_head.]
  pose_input: imagenet
data:
  kind: kitti-raw
  root: data/kitti_raw
  cache_dir: checkpoints/cache
  split: train
  val_split: val
  resize: [192, 640]
  label_set: codeps14
  past_frames: 4
  horizons: [0, 1, 3, 5]
  photometric_offsets: [-1, 1]
  entry_frame: each-target
  velodyne_x_depth: true
  max_depth: 80.0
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
