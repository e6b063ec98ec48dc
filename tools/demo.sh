#!/usr/bin/env bash
# make demo: the main job on the embedded default. Synthetic KITTI-360 tree (made by the Makefile's
# smoke-data target), the small PDCast config trained on CPU from random weights, then forecast
# pictures, a streamed video, and the evaluation table, said before and after to be a pipeline
# check. `bash tools/demo.sh --note` prints the closing note alone.
set -euo pipefail
BIN=target/release/pdcast
OUT=${DEMO_OUT:-out/demo}
RUN=$OUT/run
STEPS=${DEMO_STEPS:-40}

# What the demo's numbers are, and where trained numbers are; $1 places the table.
note() {
  echo "demo: NOTE: the table $1 scores a model trained for $STEPS steps from random weights on a tiny synthetic tree:"
  echo "demo: NOTE: a pipeline check, not a result (PDCast below the Last seen frame is expected here)."
  echo "demo: NOTE: trained numbers come from \`make benchmark\` and are in docs/results.md."
}
if [[ "${1:-}" == "--note" ]]; then
  note above
  exit 0
fi

mkdir -p "$OUT"
$BIN doctor
$BIN check-data --config configs/smoke.yaml
echo "demo: training PDCast from random weights (configs/smoke.yaml, $STEPS steps) into $RUN"
$BIN train --config configs/smoke.yaml --run-dir "$RUN" --set train.steps="$STEPS" --resume auto
CKPT=$(ls "$RUN"/step-*.safetensors | sort | tail -n 1)
echo "demo: checkpoint $CKPT"
echo "demo: metrics per step in $RUN/metrics.jsonl, TensorBoard events in $RUN/tb"
# --- forecast pictures of one validation sequence (the 4 frames before the first val anchor)
PRED=$OUT/predict
FRAMES_DIR=$(ls -d data/synthetic/kitti360/data_2d_raw/*/image_00/data_rect | head -n 1)
mapfile -t FRAMES < <(ls "$FRAMES_DIR"/*.png | sort | sed -n '11,14p')
$BIN predict --config configs/smoke.yaml --checkpoint "$CKPT" --frames "${FRAMES[@]}" --out "$PRED"
# --- streaming (issue 14): the first 16 frames of the validation sequence as a video, each
# frame encoded once; the GIF shows the tree's GT next to every forecast.
STREAM=$OUT/stream
VAL_DIR=$(ls -d data/synthetic/kitti360/data_2d_raw/*/image_00/data_rect | tail -n 1)
mapfile -t VIDEO < <(ls "$VAL_DIR"/*.png | sort | head -n 16)
$BIN stream --config configs/smoke.yaml --checkpoint "$CKPT" --frames "${VIDEO[@]}" --out "$STREAM"
echo "demo: pictures  $PRED/grid.png (per-horizon PNGs in $PRED/t+*/)"
echo "demo: video     $STREAM/stream.gif (per-step PNGs in $STREAM/t+*/)"
# --- evaluation (issue 6): PDC-Q / PQ / depth tables with the last-seen-frame baseline
EVAL=$OUT/eval
echo "demo: evaluating $CKPT on the validation split"
note below
$BIN eval --config configs/smoke.yaml --checkpoint "$CKPT" --out "$EVAL"
echo "demo: report    $EVAL/report.md (metrics in $EVAL/metrics.json)"
note above
