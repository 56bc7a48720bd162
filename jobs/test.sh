#!/usr/bin/env bash
# The test command (README): installs missing system packages, then runs the
# whole suite (unit, integration, CLI and real-MPI tests) in release mode.
set -euo pipefail
cd "$(dirname "$0")/.."
source jobs/ensure-deps.sh
brickcast_ensure_deps
brickcast_mpi_env
cargo build --release --bins
cargo test --release "$@"
