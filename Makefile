# pdcast — build, test and run targets. Every target does its own set-up (venv, build).
SHELL := /bin/bash
TORCH_VERSION := 2.11.0
TIMM_VERSION := 1.0.31
TORCHVISION_VERSION := 0.26.0
PYTHON ?= python3
PDCAST_VENV ?= $(CURDIR)/.venv
VENV := $(PDCAST_VENV)
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.pdcast-setup-$(TORCH_VERSION)-plots
# The same variables for every cargo call, so torch-sys is never rebuilt (tch-rs#596).
CARGO_ENV := LIBTORCH_USE_PYTORCH=1 VIRTUAL_ENV=$(VENV) PATH=$(VENV)/bin:$$PATH PDCAST_PYTHON=$(VPY)
CARGO := $(CARGO_ENV) cargo
BIN := target/release/pdcast
KITTI360_ROOT ?= data/KITTI-360
# processes for `make train-kitti` (one per GPU); above 1 it runs under torchrun (docs/config.md)
NPROC ?= 1
TORCHRUN := $(VENV)/bin/torchrun --standalone --nproc-per-node $(NPROC) --no-python
RUN ?=

.PHONY: setup build test test-isa test-one gpu-check gpu-bin demo train-kitti train-smoke smoke-data soak bench benchmark protocol-study depth-study lint fmt doctor

setup: $(STAMP)

$(STAMP):
	@bash tools/setup_venv.sh "$(PYTHON)" "$(VENV)" "$(TORCH_VERSION)" "$(TORCHVISION_VERSION)" "$(TIMM_VERSION)"
	@touch $(STAMP)

build: setup
	@bash tools/check_venv.sh "$(VPY)" "$(TORCH_VERSION)"
	$(CARGO) build --release

test: build
	$(CARGO) test --release -- --test-threads=1

# The suite uncapped and with libtorch's instruction sets capped one level down, each
# comparison's measured difference side by side (out/test-isa/table.md; docs/benchmarks.md).
test-isa: build
	bash tools/test_isa.sh $(CARGO_ENV) cargo

# One test target or filter: make test-one T=engine_resume [F=filter]
test-one: build
	$(CARGO) test --release --test $(T) -- --test-threads=1 $(F)

doctor: build
	$(BIN) doctor

# CUDA training, bf16, export, speed and NCCL in one pass on a machine with a GPU, from a built
# binary and that machine's own PyTorch; no cargo there (docs/benchmarks.md, "gpu-check"). No GPU:
# it says so and exits 0; GPU_CHECK_DEVICE=cpu is the dry run that tests/gpu_check.rs runs.
PDCAST_BIN ?= $(BIN)
gpu-check:
	PDCAST_BIN=$(PDCAST_BIN) $(if $(wildcard $(VPY)),PDCAST_PYTHON=$(VPY)) bash tools/gpu_check.sh

# The stripped binary to carry to a GPU machine: out/gpu-bin/pdcast
gpu-bin: build
	mkdir -p out/gpu-bin && strip -o out/gpu-bin/pdcast $(BIN)

demo: smoke-data
	bash tools/demo.sh

SMOKE_DATA := data/synthetic/kitti360

$(SMOKE_DATA)/synthetic_manifest.json: | build
	$(BIN) gen-data kitti360 --out $(SMOKE_DATA) --sequences 2 --frames 40 --height 64 --width 192 --seed 1

smoke-data: build $(SMOKE_DATA)/synthetic_manifest.json

# A fresh smoke run each time (checkpoints/smoke is cleared); RUN=1 resumes the previous one.
train-smoke: smoke-data
	$(if $(RUN),,rm -rf checkpoints/smoke)
	$(BIN) train --config configs/smoke.yaml --run-dir checkpoints/smoke $(if $(RUN),--resume auto,)

# The smoke config trained for SOAK_STEPS steps in the background (nice 15), its resident memory,
# open file descriptors and threads sampled every 50 steps, a SIGTERM + `--resume auto` half-way;
# resumable: run it again after an interruption (docs/benchmarks.md, "Soak"). SOAK_SET="k=v ..."
# adds --set overrides. Progress: $(SOAK_DIR)/soak.log; the curve: $(SOAK_DIR)/summary.md.
SOAK_DIR ?= out/soak
SOAK_STEPS ?= 2000
SOAK_SET ?=
soak: smoke-data
	@mkdir -p $(SOAK_DIR)
	nohup nice -n 15 $(VPY) tools/soak.py --bin $(BIN) --out $(SOAK_DIR) --steps $(SOAK_STEPS) $(foreach s,$(SOAK_SET),--set '$(s)') >> $(SOAK_DIR)/soak.log 2>&1 &
	@echo "soak running in the background: $(SOAK_DIR)/soak.log; the curve: $(SOAK_DIR)/summary.md"

SWIN_WEIGHTS ?= checkpoints/pretrained/swin_tiny.safetensors
CODEPS_DECODERS ?= checkpoints/pretrained/codeps_decoders.safetensors
CODEPS_POSE ?= checkpoints/pretrained/codeps_pose.safetensors

train-kitti: build
	@test -d "$(KITTI360_ROOT)/data_2d_raw" || { echo "error: KITTI-360 not found at $(KITTI360_ROOT) (no data_2d_raw/): set KITTI360_ROOT" >&2; exit 2; }
	@test -f "$(SWIN_WEIGHTS)" || { echo "error: pretrained Swin-T weights $(SWIN_WEIGHTS) missing: download swin_tiny_patch4_window7_224.pth and run '$(VPY) tools/convert_weights.py swin --input swin_tiny_patch4_window7_224.pth --output $(SWIN_WEIGHTS)'" >&2; exit 2; }
	@test -f "$(CODEPS_DECODERS)" || { echo "error: CoDEPS decoder weights $(CODEPS_DECODERS) missing: run '$(VPY) tools/convert_weights.py codeps --input <CoDEPS KITTI-360 checkpoint .pth> --trust-pickle --only decoders --output $(CODEPS_DECODERS)'" >&2; exit 2; }
	@test -f "$(CODEPS_POSE)" || { echo "error: CoDEPS PoseNet weights $(CODEPS_POSE) missing: run '$(VPY) tools/convert_weights.py codeps --input <CoDEPS KITTI-360 checkpoint .pth> --trust-pickle --only pose --output $(CODEPS_POSE)'" >&2; exit 2; }
	$(if $(filter-out 1,$(NPROC)),$(TORCHRUN) )$(BIN) train --config configs/pdcast_kitti360.yaml --set data.root=$(KITTI360_ROOT) --set model.init.0.file=$(SWIN_WEIGHTS) --set model.init.1.file=$(CODEPS_DECODERS) --set model.init.2.file=$(CODEPS_POSE) --run-dir checkpoints/pdcast_kitti360 --resume auto

BENCH_FULL_DATA := data/synthetic/kitti360_192x704

$(BENCH_FULL_DATA)/synthetic_manifest.json: | build
	$(BIN) gen-data kitti360 --out $(BENCH_FULL_DATA) --sequences 1 --frames 20 --height 192 --width 704 --seed 3

# The step at the smoke config and at the paper's 192x704 (batch 1), each with its parts, the
# matmul peak, the PyTorch eager peer and the counted FLOPs; then the loader and the scorer.
bench: smoke-data $(BENCH_FULL_DATA)/synthetic_manifest.json
	$(CARGO) bench --bench throughput
	PDCAST_BENCH_CONFIG=configs/pdcast_kitti360.yaml PDCAST_BENCH_STEPS=1 PDCAST_BENCH_PART_REPS=1 \
	  PDCAST_BENCH_SET="data.root=$(BENCH_FULL_DATA),model.init=[],data.batch_size=1,device=cpu,data.workers=2" \
	  $(CARGO) bench --bench throughput
	$(CARGO) bench --bench data_loader
	$(CARGO) bench --bench score
	$(CARGO) bench --bench stream
	$(CARGO) bench --bench distributed

# The paper's Table I on synthetic KITTI-360 (docs/results.md): trees; stage 0, the paper's
# pretrained weights stood in for by single-frame models trained on their own tree and written
# through tools/convert_weights.py (configs/bench/pretrain_*.yaml); the four models of
# configs/bench/*.yaml fine-tuned from them under one budget (PDCast and the Oracle with
# BENCH_SEEDS training seeds, 3 by default, the baselines with BENCH_BASELINE_SEEDS, 2 by default); eval, tables and plots; resumable (run it again
# after an interruption; a run whose stamp names other settings is trained again). At 250 fine-tuning steps, three seeds
# (two for the baselines), the second tree scored on all its sequences: 88 minutes measured from
# an empty work folder on a 2-core machine at commit 3c9cb58 (2026-12-24; the report's timing
# table), run alone after the build; the same kind of machine has run its training steps up to
# 1.7x faster on other runs. BENCH_SCALE=N trains N times longer.
BENCH_SCALE ?= 1
BENCH_SEEDS ?= 3
BENCH_BASELINE_SEEDS ?=
benchmark: build
	$(VPY) tools/benchmark.py --scale $(BENCH_SCALE) --seeds $(BENCH_SEEDS) $(if $(BENCH_BASELINE_SEEDS),--baseline-seeds $(BENCH_BASELINE_SEEDS))

# Item by item, what the loss and the fine-tuning choices do under the benchmark's protocol:
# PDCast fine-tuned again from `make benchmark`'s stage-0 files with one change each, scored
# beside its Oracle of the same seed on the pretraining tree's validation split (the one to choose
# on) and both held-out splits (docs/results.md); resumable. VARIANTS=paper_horizons,... SEED=1
# (beside the benchmark's seed-1 runs; any of its seeds); VARIANTS=none scores the reference rows alone. 5-10 minutes
# a variant on 2 CPU cores.
protocol-study: build
	$(VPY) tools/protocol_study.py $(if $(VARIANTS),--variants $(VARIANTS)) $(if $(SEED),--seed $(SEED))

# Does self-supervised depth emerge? Depth-and-pose-only runs of the single-frame model, scored
# every 250 steps (docs/results.md); resumable. STEPS= (default 2000), VARIANTS=posenet,exact,...,
# SEED= (training seed), THREADS= (libtorch threads, default 1: runs at 1 and 2 threads diverge)
depth-study: build
	$(VPY) tools/depth_study.py $(if $(STEPS),--steps $(STEPS)) $(if $(VARIANTS),--variants $(VARIANTS)) $(if $(SEED),--seed $(SEED)) $(if $(THREADS),--threads $(THREADS))

lint: setup
	cargo fmt --check
	$(CARGO) clippy --release --all-targets -- -D warnings

fmt:
	cargo fmt
