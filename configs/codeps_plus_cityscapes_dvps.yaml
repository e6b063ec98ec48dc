# codeps_plus on Cityscapes-DVPS (the paper's Tab. I Cityscapes rows): the KITTI-360 config
# (configs/codeps_plus_kitti360.yaml) with the Cityscapes-DVPS data section; its comments apply.
name: codeps_plus_cityscapes_dvps
seed: 0
device: auto
precision: fp32
model:
  name: codeps_plus
  codeps_plus:
    past_frames: 4  # a DVPS sequence holds four frames up to t
  init:
    - file: checkpoints/pretrained/codeps.safetensors
      prefix: ""
      allow_missing: [forecast.]
  # CoDEPS's PoseNet was trained on ImageNet-normalised pairs
  pose_input: imagenet
data:
  kind: cityscapes-dvps
  root: data/cityscapes-dvps
  split: train
  val_split: val
  # per-snippet intrinsics from Cityscapes' camera/ folder (camera_trainvaltest), relative to
  # the root or absolute; `camera_dir: ''` falls back to `intrinsics` for every city
  camera_dir: camera
  # the paper's images are 1024×2048; half resolution here (the paper gives no feed size)
  resize: [512, 1024]
  label_set: codeps14
  # 6-frame sequences: three past frames and the current one (t = frame 3), then the two
  # future labelled frames t+1 / t+2 (5 and 10 video frames ahead: the paper's Tab. I
  # Cityscapes columns "Δt = 3" / "Δt = 5")
  past_frames: 4
  horizons: [0, 1, 2]
  photometric_offsets: [-1]
  batch_size: 2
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
