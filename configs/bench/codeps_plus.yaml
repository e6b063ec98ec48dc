# `make benchmark` (tools/benchmark.py): CoDEPS(+) under the budget of configs/bench/pdcast.yaml
# (same data, resolution, batch, steps, optimiser, loss preset, decoders and PoseNet): CoDEPS's
# ResNet-101 per past frame (at full width) and the spatio-temporal convolutional forecasting
# block over the k = 4 past frames; encoder, decoders and PoseNet from stage 0's CoDEPS model
# (`codeps.safetensors`, as configs/codeps_plus_kitti360.yaml), the block new.
name: bench_codeps_plus
seed: 0
device: auto
model:
  name: codeps_plus
  init:
    - file: checkpoints/pretrained/codeps.safetensors
      prefix: ""
      allow_missing: [forecast.]
  codeps_plus:
    past_frames: 4
data:
  kind: kitti360
  root: data/synthetic/bench_kitti360
  resize: [64, 192]
  past_frames: 4
  # the paper's Δ ∈ {0, 1, 3, 5}: trained on {0, 1} (as PDCast and [Depth + PS](+) are), CoDEPS(+)'s
  # residual recursion runs away at t+3 / t+5 (PQ 12.6 at t+5), and on the pretraining tree's
  # validation split it beats the Last seen frame in fewer measures than with {0, 1, 3, 5}
  # (docs/results.md, variant `horizons_01`)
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
