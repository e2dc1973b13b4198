#!/usr/bin/env bash
# The fuzz step of the README's test command (scripts/test.sh runs it after ctest): installs
# clang 16 and its sanitizer runtimes if missing, builds the libFuzzer targets of fuzz/ in
# ./build-fuzz (ASan + UBSan on every target, RelWithDebInfo), then runs each target for a fixed
# number of inputs on a copy of its seed corpus (fuzz/corpus/<target>/) together with its
# regressions (fuzz/regressions/<target>/: inputs that once crashed; every one must pass).
#   fuzz.sh                      all six targets, the fixed runs below (~7 min on 2 cores)
#   fuzz.sh fuzz_http ...        only these targets
#   FUZZ_RUNS=1000000 fuzz.sh    another number of runs for every target (a longer session)
# Exits non-zero if any target crashed, leaked, hung, ran out of memory or did not finish;
# keeps the input that did it in build-fuzz/run/<target>/crashes/ and prints how to reproduce.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD

# target  runs  max_len (bytes; the largest seed must fit: libFuzzer truncates longer ones).
# Measured on a 2-core machine like CI: ~1 min, ~40 s and ~3.5 min (seeds first, then mutations).
TARGETS=(
  "fuzz_experiment 300000 32768"   # 3 000-6 000 inputs/s
  "fuzz_ws_message 250000 16384"   # 3 000-6 000 inputs/s
  "fuzz_foxglove   300000 8192"    # ~6 000 inputs/s; first byte: binary frame or text, the rest one message
  "fuzz_http        10000 32768"   # ~45 inputs/s: the Service's rig and batch threads run beside
  "fuzz_health     100000 16384"   # scenarios, health settings, the report over fuzzed summaries
  "fuzz_sweep_spec 150000 16384"   # ~3 500 inputs/s (120 000 in 34 s on the shared 2 cores): specs and their members
)

bash scripts/install-deps.sh --fuzz
# clang 16: clang 14 (Debian's default clang) cannot compile this C++20 code (a lambda capturing
# a structured binding, P1091R3, in server/service.cpp).
CC=clang-16 CXX=clang++-16 cmake -S . -B build-fuzz -DHYDROARM_FUZZ=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo
cmake --build build-fuzz -j"$(nproc)" --target fuzz_experiment fuzz_ws_message fuzz_foxglove fuzz_http fuzz_health fuzz_sweep_spec

SYMBOLIZER=$(command -v llvm-symbolizer-16 || command -v llvm-symbolizer || true)
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
if [ -n "$SYMBOLIZER" ]; then export ASAN_SYMBOLIZER_PATH=$SYMBOLIZER; fi

# Without CAP_SYS_NICE (root has it): the rig thread of fuzz_http then runs at normal priority,
# as in a server without the capability. A SCHED_FIFO rig thread running flat out (a fuzzed
# PATCH target_realtime_factor 0) would otherwise take one of the two cores from the fuzzer.
RUNNER=()
if [ "$(id -u)" -eq 0 ] && command -v setpriv >/dev/null 2>&1; then RUNNER=(setpriv --bounding-set=-sys_nice --); fi

selected=("$@")
failed=()
for spec in "${TARGETS[@]}"; do
  read -r t runs max_len <<<"$spec"
  if ((${#selected[@]})) && [[ ! " ${selected[*]} " =~ " $t " ]]; then continue; fi
  runs=${FUZZ_RUNS:-$runs}
  work=build-fuzz/run/$t
  rm -rf "$work"
  mkdir -p "$work/corpus" "$work/crashes" "$work/tmp"
  cp fuzz/corpus/"$t"/* "$work/corpus/"
  dirs=("$work/corpus")  # new inputs go to the first directory, the copy
  if compgen -G "fuzz/regressions/$t/*" >/dev/null; then dirs+=("fuzz/regressions/$t"); fi
  echo "fuzz: $t, $runs runs (log: $work/fuzz.log)"
  t0=$SECONDS
  rc=0
  # The bound catches a hang outside any one input (libFuzzer's -timeout covers those), e.g. at exit.
  TMPDIR=$ROOT/$work/tmp timeout -k 10 900 "${RUNNER[@]}" "build-fuzz/fuzz/$t" -runs="$runs" -max_len="$max_len" -timeout=10 \
    -rss_limit_mb=4096 -print_final_stats=1 -artifact_prefix="$work/crashes/" "${dirs[@]}" >"$work/fuzz.log" 2>&1 || rc=$?
  executed=$(sed -n 's/^stat::number_of_executed_units: *//p' "$work/fuzz.log" | tail -1)
  found=()
  for f in "$work"/crashes/*; do
    [ -e "$f" ] || continue
    case "$(basename "$f")" in slow-unit-*) ;; *) found+=("$f") ;; esac
  done
  if [ "$rc" -eq 0 ] && ((${#found[@]} == 0)); then
    echo "fuzz: $t: ${executed:-?} runs executed in $((SECONDS - t0)) s, 0 crashes"
    continue
  fi
  failed+=("$t")
  echo "fuzz: $t: FAILED (exit status $rc) after ${executed:-?} runs in $((SECONDS - t0)) s" >&2
  if [ "$rc" -eq 124 ] || [ "$rc" -eq 137 ]; then echo "fuzz: $t did not finish within 900 s" >&2; fi
  # The report: the check or sanitizer message and its stack.
  sed -n '/^==== fuzz finding\|ERROR: \(AddressSanitizer\|LeakSanitizer\|libFuzzer\)\|runtime error:/,/^SUMMARY/p' "$work/fuzz.log" | head -80 >&2
  for f in "${found[@]}"; do
    echo "fuzz: $t: the input is kept in $f; reproduce it with" >&2
    echo "  ASAN_OPTIONS=$ASAN_OPTIONS UBSAN_OPTIONS=$UBSAN_OPTIONS build-fuzz/fuzz/$t $f" >&2
    echo "  and keep it as a regression: cp $f fuzz/regressions/$t/<what-it-shows>" >&2
  done
  if ((${#found[@]} == 0)); then echo "fuzz: $t: no input was written; see $work/fuzz.log" >&2; fi
done

if ((${#failed[@]})); then
  echo "fuzz: FAILED: ${failed[*]}" >&2
  exit 1
fi
echo "fuzz: all targets passed"
