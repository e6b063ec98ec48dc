# `make benchmark` (tools/benchmark.py): the Oracle under the budget of configs/bench/pdcast.yaml
# (same data, resolution, batch, steps, optimiser, loss preset, decoders and PoseNet): PDCast's
# narrow Swin encoder, adapter and decoders fed the target frame t+Δ itself, initialised as
# configs/oracle_kitti360.yaml from stage 0's files. Its prediction of frame t is the benchmark's
# Last-seen row, so it gets the same fine-tuning steps as each forecaster.
name: bench_oracle
seed: 0
device: auto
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
  encoder:
    embed_dim: 24
    num_heads: [1, 2, 4, 8]
    drop_path_rate: 0.1
data:
  kind: kitti360
  root: data/synthetic/bench_kitti360
  resize: [64, 192]
  past_frames: 4
  # the paper's four horizons: the Oracle reads each target frame, so it keeps four reading
  # targets per sample (the forecasters train on {0, 1}; fewer would weaken the Last-seen row)
  horizons: [0, 1, 3, 5]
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
