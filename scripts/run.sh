#!/usr/bin/env bash
# The README's run command: install, build, then start the main job.
# Until the server lands (issue "Service"), the main job is a demo run of the batch simulator:
# a 10 s open-loop swing/boom/stick motion with the paper's 22.5 kg payload, written to out/demo/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh
rm -rf out/demo
./build/tools/hydroarm-sim openloop --valves experiments/openloop_demo.csv --duration 10 \
  --payload-kg 22.5 --out out/demo "$@"
echo "demo: $(($(wc -l < out/demo/samples.csv) - 1)) samples at 1 kHz in out/demo/samples.csv"
head -c 400 out/demo/samples.csv | head -2
