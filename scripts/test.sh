#!/usr/bin/env bash
# The README's test command: install, build, run every test (ctest: unit, integration, browser,
# the compose file), then the test suite again under ASan + UBSan (scripts/test-sanitizers.sh,
# build-asan/) and the fuzz targets for a fixed number of runs (scripts/fuzz.sh, build-fuzz/).
# Every step runs even if an earlier one failed; exits non-zero if any failed. Extra arguments
# go to the first ctest only.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh --test
failed=()
(cd build && ctest --output-on-failure -j"$(nproc)" "$@") || failed+=("ctest")
bash scripts/test-sanitizers.sh || failed+=("test-sanitizers.sh")
bash scripts/fuzz.sh || failed+=("fuzz.sh")
if ((${#failed[@]})); then
  echo "test: FAILED: ${failed[*]}" >&2
  exit 1
fi
echo "test: all passed"
