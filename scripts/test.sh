#!/usr/bin/env bash
# The README's test command: install, build, run every test (ctest: unit, integration, browser,
# the compose file). Exits non-zero on failure.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh --test
cd build
ctest --output-on-failure -j"$(nproc)" "$@"
