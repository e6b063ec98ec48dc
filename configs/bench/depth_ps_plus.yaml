# `make benchmark` (tools/benchmark.py): [Depth + PS](+) under the budget of
# configs/bench/pdcast.yaml (same data, resolution, batch, steps, optimiser, loss preset, decoders
# and PoseNet): two PDCast trunks of the same narrow width, one for depth, one for the panoptic
# heads, trained together; initialised as configs/depth_ps_plus_kitti360.yaml from stage 0's files.
name: bench_depth_ps_plus
seed: 0
device: auto
model:
  name: depth_ps_plus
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
  temporal:
    init: copy
  encoder:
    embed_dim: 24
    num_heads: [1, 2, 4, 8]
    drop_path_rate: 0.1
  forecast:
    # an untrained forecaster returns F_t: the model starts as its own t+0 copy, like CoDEPS(+)
    # (whose forecasting block ends in a zero-initialised convolution); docs/results.md, variant `decoders_from_swin`
    init: copy
    embed_dim: 24
    num_heads: [1, 2, 4, 8]
data:
  kind: kitti360
  root: data/synthetic/bench_kitti360
  resize: [64, 192]
  past_frames: 4
  # trained on Δ ∈ {0, 1}, the recursion unrolled to t+3 / t+5 at evaluation (tools/benchmark.py
  # scores Δ ∈ {0, 1, 3, 5}); chosen over the paper's {0, 1, 3, 5} on the pretraining tree's
  # validation split (docs/results.md, variant `horizons_01`); CoDEPS(+) keeps {0, 1, 3, 5}
  horizons: [0, 1]
  # sources t±3, as in stage 0 (configs/bench/pretrain_swin.yaml says why)
  photometric_offsets: [-3, 3]
  batch_size: 2
  workers: 2
  prefetch: 4
loss:
  # the paper's weights and terms, but the semantic cross-entropy over all pixels: the paper's
  # bootstrapped CE (hardest 20 %) drives every forecaster below its own copy at t+3 / t+5 in this
  # budget (docs/results.md, variant `plain_ce`); one loss for all models
  preset: paper
  hard_pixel_mining:
    top_k_ratio: 1.0
optim:
  kind: adam
  lr: 3.0e-4
schedule:
  # cosine decay to 0, as every bench model (configs/bench/pdcast.yaml says why)
  kind: cosine
train:
  steps: 250
  checkpoint_every: 50
  keep_last: 1
  keep_best: false
  log_every: 10
  image_every: 0
  progress: false
