#!/usr/bin/env bash
# make test-isa: the whole test suite twice on this machine — uncapped, then with libtorch's
# three back ends capped one instruction set down (AVX2 on an AVX-512 machine, SSE4/`default`
# on an AVX2 one) — each comparison's measured difference logged (tests/common `measured`),
# then a table of what moved (tools/isa_table.py). Both runs must pass. TESTS / RUNS narrow it
# (e.g. `make test-isa TESTS="parity_pdcast stream" RUNS=capped`).
set -uo pipefail
cargo_cmd=("$@")   # the cargo invocation with its environment, from the Makefile
out=out/test-isa
mkdir -p "$out"
if grep -qw avx512f /proc/cpuinfo; then
  caps=(ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 MKL_ENABLE_INSTRUCTIONS=AVX2)
else
  caps=(ATEN_CPU_CAPABILITY=default ONEDNN_MAX_CPU_ISA=SSE41 MKL_ENABLE_INSTRUCTIONS=SSE4_2)
fi
# TESTS="a b": only those test binaries (tests/a.rs, tests/b.rs); RUNS="capped": only that run
targets=()
for t in ${TESTS:-}; do targets+=(--test "$t"); done
rc=0
for run in ${RUNS:-uncapped capped}; do
  log="$out/$run.log"
  rm -f "$log"
  env_caps=()
  [ "$run" = capped ] && env_caps=("${caps[@]}")
  echo "test-isa: $run ${env_caps[*]:-} (log $log)"
  start=$(date +%s)
  if ! env -u ATEN_CPU_CAPABILITY -u ONEDNN_MAX_CPU_ISA -u MKL_ENABLE_INSTRUCTIONS \
      "${env_caps[@]}" PDCAST_MEASURE_LOG="$PWD/$log" \
      "${cargo_cmd[@]}" test --release --no-fail-fast "${targets[@]}" -- --test-threads=1 > "$out/$run.out" 2>&1; then
    echo "test-isa: $run FAILED (see $out/$run.out)"; rc=1
  fi
  grep -E "^test result|FAILED|panicked" "$out/$run.out" | sort | uniq -c | sort -rn | head -5
  echo "test-isa: $run took $(( $(date +%s) - start )) s"
done
python3 tools/isa_table.py "$out/uncapped.log" "$out/capped.log" "${caps[*]}" | tee "$out/table.md"
exit $rc
