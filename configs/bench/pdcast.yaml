# `make benchmark` (tools/benchmark.py): PDCast on the synthetic KITTI-360 benchmark tree, the
# budget shared by every configs/bench/*.yaml: 64×192, batch 2, k = 4 past frames,
# trained on Δ ∈ {0, 1} (CoDEPS(+) and the Oracle on {0, 1, 3, 5}), scored on {0, 1, 3, 5},
# Adam 3e-4 with a cosine decay, one loss (plain CE), `train.steps` × BENCH_SCALE fine-tuning steps
# from the pretrained files of stage 0 (configs/bench/pretrain_*.yaml), loaded through the same
# `model.init` blocks as configs/pdcast_kitti360.yaml (paths relative to the benchmark's work
# folder, where the benchmark runs). Decoders (CoDEPS depth / semantic / instance heads) and
# PoseNet at full width, the same in every model; the Swin trunk narrow (embed 24), as in
# configs/smoke.yaml. PoseNet is fed Monodepth2's inputs (the default `pose_input`), as stage 0
# trained it, not the `imagenet` inputs of CoDEPS's released PoseNet.
name: bench_pdcast
seed: 0
device: auto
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
  # cosine decay to 0 over the fine-tuning, every bench model: at a constant 3e-4 the last
  # iterate's depth RMSE jumps by up to 1.3 m between checkpoints 25 steps apart, more than any
  # difference the benchmark measures (docs/results.md, variants `cosine`, `constant_steps`)
  kind: cosine
train:
  steps: 250
  checkpoint_every: 50
  keep_last: 1
  keep_best: false
  log_every: 10
  image_every: 0
  progress: false
