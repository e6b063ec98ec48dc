# Stage 0 of `make benchmark` (tools/benchmark.py): the single-frame CoDEPS model (ResNet-101
# encoder, CoDEPS decoders, PoseNet) whose weights stand in for the converted CoDEPS checkpoint
# (`codeps.safetensors`) that CoDEPS(+) starts from in configs/codeps_plus_kitti360.yaml. It is
# CoDEPS(+) reading one past frame at Δ = 0 only (its forecasting block passes frame t through
# there, so it is CoDEPS itself and the block gets no gradient), trained on the pretraining tree
# with the same loss and photometric sources (t±3) as configs/bench/pretrain_swin.yaml.
# zero_init_residual (torchvision's option: every block starts as its shortcut) and 500 steps:
# with the default init and 250 steps the depth map collapsed to one constant; with both it
# learns depth between steps 250 and 400 (docs/results.md, variant `codeps_zir`).
name: bench_pretrain_codeps
seed: 0
device: auto
model:
  name: codeps_plus
  codeps_plus:
    past_frames: 1
    zero_init_residual: true
data:
  kind: kitti360
  root: data/synthetic/pretrain_kitti360
  resize: [64, 192]
  past_frames: 4
  horizons: [0]
  photometric_offsets: [-3, 3]
  batch_size: 4
  workers: 2
  prefetch: 4
loss:
  preset: paper
  hard_pixel_mining:
    top_k_ratio: 1.0
optim:
  kind: adam
  lr: 3.0e-4
schedule:
  kind: constant
train:
  steps: 500
  checkpoint_every: 50
  keep_last: 1
  keep_best: false
  log_every: 10
  image_every: 0
  progress: false
