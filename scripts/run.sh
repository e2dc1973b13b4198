#!/usr/bin/env bash
# The README's run command: install what is missing, build, then start the main job: the
# hydroarm server on http://127.0.0.1:8080 with the embedded SQLite store data/hydroarm.db.
# Extra arguments go to hydroarm-server (e.g. --port 9000 --realtime-factor 2 --api-token T).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh
mkdir -p data
exec ./build/server/hydroarm-server "$@"
