# PDCast on KITTI-360, the paper's setting (§IV): 192×704 feed, k = 4 past frames,
# Δ ∈ {0, 1, 3, 5}, Adam at lr 1e-4, Swin-T encoder initialised from the converted official
# weights, the decoders and PoseNet from a converted CoDEPS checkpoint (PoseNet fed
# ImageNet-normalised pairs, as CoDEPS trained it):
#   python tools/convert_weights.py swin --input swin_tiny_patch4_window7_224.pth --output checkpoints/pretrained/swin_tiny.safetensors
#   python tools/convert_weights.py codeps --input codeps_kitti360.pth --trust-pickle --only decoders --output checkpoints/pretrained/codeps_decoders.safetensors
#   python tools/convert_weights.py codeps --input codeps_kitti360.pth --trust-pickle --only pose --output checkpoints/pretrained/codeps_pose.safetensors
# (--trust-pickle: CoDEPS checkpoints pickle non-tensor training state.)
# Run with `make train-kitti` (data root from $KITTI360_ROOT). To train without the CoDEPS
# decoders, drop the second `model.init` entry.
name: pdcast_kitti360
seed: 0
device: auto
precision: fp32
model:
  name: pdcast
  init:
    - file: checkpoints/pretrained/swin_tiny.safetensors
      prefix: encoder.
      allow_missing: [norm0., norm1., norm2., norm3.]
    # CoDEPS's depth / semantic / instance decoders; the file's names are already pdcast's
    # (depth_head., semantic_head., instance_head.), hence the empty prefix
    - file: checkpoints/pretrained/codeps_decoders.safetensors
      prefix: ""
      allow_missing: [encoder., temporal., forecast., adapter., pose.]
    # CoDEPS's PoseNet (pose.encoder.*, pose.decoder.*)
    - file: checkpoints/pretrained/codeps_pose.safetensors
      prefix: ""
      allow_missing: [encoder., temporal., forecast., adapter., depth_head., semantic_head., instance_head.]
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
