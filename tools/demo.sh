#!/usr/bin/env bash
# make demo: the main job on the embedded default. Synthetic KITTI-360 tree (made by the Makefile's
# smoke-data target), the small PDCast config trained on CPU, then evaluation and pictures.
set -euo pipefail
BIN=target/release/pdcast
OUT=${DEMO_OUT:-out/demo}
RUN=$OUT/run
STEPS=${DEMO_STEPS:-40}
mkdir -p "$OUT"
$BIN doctor
$BIN check-data --config configs/smoke.yaml
echo "demo: training PDCast (configs/smoke.yaml, $STEPS steps) into $RUN"
$BIN train --config configs/smoke.yaml --run-dir "$RUN" --set train.steps="$STEPS" --resume auto
CKPT=$(ls "$RUN"/step-*.safetensors | sort | tail -n 1)
echo "demo: checkpoint $CKPT"
echo "demo: metrics per step in $RUN/metrics.jsonl, TensorBoard events in $RUN/tb"
# --- evaluation (issue 6): PDC-Q / PQ / depth tables with the last-seen-frame baseline, and the
# forecast pictures of one validation sequence (the 4 frames before the first val anchor).
EVAL=$OUT/eval
PRED=$OUT/predict
echo "demo: evaluating $CKPT on the validation split"
$BIN eval --config configs/smoke.yaml --checkpoint "$CKPT" --out "$EVAL"
FRAMES_DIR=$(ls -d data/synthetic/kitti360/data_2d_raw/*/image_00/data_rect | head -n 1)
mapfile -t FRAMES < <(ls "$FRAMES_DIR"/*.png | sort | sed -n '11,14p')
$BIN predict --config configs/smoke.yaml --checkpoint "$CKPT" --frames "${FRAMES[@]}" --out "$PRED"
# --- streaming (issue 14): the first 16 frames of the validation sequence as a video, each
# frame encoded once; the GIF shows the tree's GT next to every forecast.
STREAM=$OUT/stream
VAL_DIR=$(ls -d data/synthetic/kitti360/data_2d_raw/*/image_00/data_rect | tail -n 1)
mapfile -t VIDEO < <(ls "$VAL_DIR"/*.png | sort | head -n 16)
$BIN stream --config configs/smoke.yaml --checkpoint "$CKPT" --frames "${VIDEO[@]}" --out "$STREAM"
echo "demo: report    $EVAL/report.md (metrics in $EVAL/metrics.json)"
echo "demo: pictures  $PRED/grid.png (per-horizon PNGs in $PRED/t+*/)"
echo "demo: video     $STREAM/stream.gif (per-step PNGs in $STREAM/t+*/)"
