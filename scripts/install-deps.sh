#!/usr/bin/env bash
# Installs every Debian package hydroarm needs to build, test and run.
# Used by the README's two commands, .ci/run and docker/Dockerfile: keep it the one list.
#   install-deps.sh          build and run (the server, the dashboard's uPlot through npm)
#   install-deps.sh --test   also what only the tests need (Chromium, docker-compose, podman-compose, promtool,
#                            Slurm with slurmdbd and MariaDB, munge)
#   install-deps.sh --runtime only the shared libraries the built server needs (docker runtime)
#   install-deps.sh --fuzz   also the fuzzing toolchain (clang 16, libFuzzer and sanitizer runtimes)
# Idempotent: installs only what is missing. Needs root (or sudo) on Debian 12.
set -euo pipefail

BUILD_PKGS=(
  build-essential cmake pkg-config git
  libeigen3-dev           # linear algebra, AutoDiff (header-only)
  libboost1.81-dev        # Beast/Asio (header-only). Never libboost-dev: it conflicts (1.74).
  nlohmann-json3-dev      # JSON parameter and experiment files
  libode-dev              # Open Dynamics Engine 0.16, double precision (pkg-config: ode)
  libsqlite3-dev          # run store
  libzstd-dev zlib1g-dev  # MCAP export: zstd chunks, CRC-32 (pkg-config: libzstd, zlib)
  libgtest-dev libgmock-dev
  libbenchmark-dev
  libcli11-dev            # command-line parsing
  libspdlog-dev           # logging
  prometheus-cpp-dev      # GET /metrics: the Prometheus client's core library (server/metrics.cpp)
  python3-websockets      # the integration tests' WebSocket client (/usr/bin/python3)
  sqlite3                 # integrity checks in the integration tests
)
TEST_PKGS=(
  chromium                # the browser tests' browser (/usr/bin/chromium, driven by playwright-core)
  docker-compose          # renders docker/docker-compose.yml (no Docker engine is needed for that)
  podman-compose          # renders it the podman way (python module only; podman is not installed)
  prometheus              # promtool: checks GET /metrics and docker/prometheus.yml (ctest server_metrics)
  slurmctld slurmd slurm-client munge  # a single-node Slurm cluster for ctest sweep_slurm
  slurmdbd mariadb-server  # its accounting (sacct): slurmdbd on a MariaDB server the test starts
  python3-numpy           # test_cli reads samples.npy with numpy.load, as a user does
)
FUZZ_PKGS=(               # scripts/fuzz.sh (clang 14, Debian's default, cannot compile server/service.cpp)
  clang-16
  libclang-rt-16-dev      # libFuzzer, ASan, UBSan runtimes
  llvm-16                 # llvm-symbolizer-16: function names and lines in sanitizer reports
)
RUNTIME_PKGS=(
  libode8 libccd2 libsqlite3-0 libspdlog1.10 libfmt9  # what hydroarm-server links (ldd)
  libprometheus-cpp-core1.0                           # its /metrics (prometheus-cpp-dev's runtime)
  libzstd1 zlib1g                                     # the MCAP export (in every Debian image; named for ldd's sake)
  curl                                                # the container's health check
)
case "${1:-}" in
  --test) BUILD_PKGS+=("${TEST_PKGS[@]}") ;;
  --runtime) BUILD_PKGS=("${RUNTIME_PKGS[@]}") ;;
  --fuzz) BUILD_PKGS+=("${FUZZ_PKGS[@]}") ;;
  "") ;;
  *) echo "install-deps: unknown option $1 (allowed: --test, --runtime, --fuzz)" >&2; exit 2 ;;
esac
# Node.js and npm install the dashboard's uPlot (web/package-lock.json): Debian's, unless present.
if [ "${1:-}" != "--runtime" ] && ! command -v npm >/dev/null 2>&1; then BUILD_PKGS+=(nodejs npm); fi

missing=()
for p in "${BUILD_PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if ((${#missing[@]})); then
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  echo "install-deps: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
  if [ "${1:-}" = "--runtime" ]; then $SUDO rm -rf /var/lib/apt/lists/*; fi  # keep the image slim
else
  echo "install-deps: all packages present"
fi
