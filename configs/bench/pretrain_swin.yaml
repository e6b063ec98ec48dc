# Stage 0 of `make benchmark` (tools/benchmark.py): the single-frame Swin model whose encoder
# stands in for the paper's Swin-T ImageNet weights (§IV-A), which do not exist here. The
# Oracle's architecture (Swin trunk, adapter, CoDEPS decoders, PoseNet) trained on frame t alone
# (Δ = 0) of its own pretraining tree (another seed: never the benchmark's validation sequences
# nor the second tree), with the benchmark's loss. Its `encoder.*` is written as a plain Swin
# state dict and converted by `tools/convert_weights.py swin` into swin_tiny; by default
# (`--decoders-from swin`, the simpler reading) its adapter, decoders and PoseNet also make the
# codeps_decoders / codeps_pose / codeps_depth_head / codeps_panoptic files the Swin models start
# from (tools/pretrained_files.py); with `--decoders-from codeps` (the paper's reading) those come
# from configs/bench/pretrain_codeps.yaml (docs/results.md, variant `decoders_from_swin`).
# Photometric sources t±3, not Monodepth2's t±1: at 64×192 a far point moves under a pixel
# between t and t±1, the auto-mask drops it and depth stalls at the far bound. With t±3 this
# stage's model reaches 5.80 m t+0 RMSE on the benchmark tree's held-out sequences (t±1: 17.88 m,
# worse than a constant; PQ 47.9 vs 47.8), docs/results.md, variant `depth_threads`. The
# fine-tuning configs use t±3 too, so their samples need frames t−3..t+8 (58 held-out anchors).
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
