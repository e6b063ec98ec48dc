# PDCast for panoptic forecasting on Cityscapes (the paper's Tab. II), with the protocol of
# Graber et al. (CVPR 2021): the 20th frame (snippet index 19) of each 30-frame snippet is the
# target; the inputs are every 3rd frame before it. One plan step is 3 video frames
# (`frame_stride: 3`), so horizon 1 is the short term (Δt = 3: inputs 7, 10, 13, 16 -> 19 with
# four past frames) and horizon 3 the mid term (Δt = 9: inputs 1, 4, 7, 10 -> 19). Only the
# annotated frame is labelled, so `entry_frame: each-target` gives one batch group per horizon,
# all anchored so that the target is that frame (docs/datasets.md "Cityscapes"); horizon 0
# (t = 19) trains the decoders on the current frame and is the Last-seen-frame row's source.
# Depth is self-supervised (photometric loss on frames 16/22 around the target); the disparity
# maps, when present, give the depth metrics. Weights as for KITTI-360, from CoDEPS's
# Cityscapes checkpoint:
#   python tools/convert_weights.py swin --input swin_tiny_patch4_window7_224.pth --output checkpoints/pretrained/swin_tiny.safetensors
#   python tools/convert_weights.py codeps --input cityscapes_pretrain.pth --trust-pickle --only decoders --output checkpoints/pretrained/codeps_decoders.safetensors
#   python tools/convert_weights.py codeps --input cityscapes_pretrain.pth --trust-pickle --only pose --output checkpoints/pretrained/codeps_pose.safetensors
# Evaluate: pdcast eval --config configs/pdcast_cityscapes.yaml --checkpoint RUN/step-*.safetensors
# (the report leads with Tab. II: PQ / SQ / RQ of All / Things / Stuff at Δt = 3 and 9).
name: pdcast_cityscapes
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
  kind: cityscapes
  root: data/cityscapes
  split: train
  val_split: val
  # the paper does not give its Cityscapes feed size (the images are 1024×2048); half
  # resolution here, scored at that size (Graber et al. score at full resolution)
  resize: [512, 1024]
  label_set: cityscapes19
  past_frames: 4
  frame_stride: 3
  horizons: [0, 1, 3]
  photometric_offsets: [-1, 1]
  entry_frame: each-target
  batch_size: 2
  workers: 8
  prefetch: 8
optim:
  kind: adam
  lr: 1.0e-4
schedule:
  kind: constant
train:
  steps: 50000
  checkpoint_every: 2000
  keep_last: 3
  log_every: 50
  image_every: 1000
