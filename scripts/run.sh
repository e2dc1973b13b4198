#!/usr/bin/env bash
# The README's run command: install, build, then start the main job.
# Until the server lands (issue "Service"), the main job is a demo of the batch simulator: the
# paper's swing experiment (DIARC + least squares, 22.5 kg payload, 10 cycles) written to out/demo/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh
rm -rf out/demo
./build/tools/hydroarm-sim run --config experiments/swing_diarc_ls.json --out out/demo "$@"
echo "demo: samples at 1 kHz in out/demo/samples.csv, summary in out/demo/summary.json"
