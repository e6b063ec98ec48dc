# Stage 0 of `make benchmark` (tools/benchmark.py): the single-frame Swin model whose encoder
# stands in for the paper's Swin-T ImageNet weights (§IV-A), which do not exist here. The
# Oracle's architecture (Swin trunk, adapter, CoDEPS decoders, PoseNet) trained on frame t alone
# (Δ = 0) of its own pretraining tree (another seed: never the benchmark's validation sequences
# nor the second tree), with the benchmark's loss. Only its `encoder.*` is kept: written as a
# plain Swin state dict and converted by `tools/convert_weights.py swin` into swin_tiny
# (tools/pretrained_files.py); the decoders and PoseNet every model starts from come from the
# CoDEPS model of configs/bench/pretrain_codeps.yaml (docs/results.md "Stage 0").
# Photometric sources t±2: at 64×192 t±1 leaves the far field without parallax (docs/results.md,
# "Self-supervised depth: the far field and the photometric sources").
name: bench_pretrain_swin
seed: 0
device: auto
model:
  name: oracle
  encoder:
    embed_dim: 24
    num_heads: [1, 2, 4, 8]
    drop_path_rate: 0.1
data:
  kind: kitti360
  root: data/synthetic/pretrain_kitti360
  resize: [64, 192]
  past_frames: 4
  horizons: [0]
  photometric_offsets: [-2, 2]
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
