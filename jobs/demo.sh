#!/usr/bin/env bash
# The main job (README): build, then render the embedded demo dataset through
# mpirun on 2 ranks, threads per rank from the cores left. Writes demo.png.
# Also installs ffmpeg, which `brickcast movie` uses for its MP4.
# Usage: bash jobs/demo.sh [RANKS] [extra brickcast render flags...]
set -euo pipefail
cd "$(dirname "$0")/.."
source jobs/ensure-deps.sh
brickcast_ensure_deps ffmpeg
brickcast_mpi_env
RANKS="${1:-2}"; shift || true
cargo build --release --bins
CORES=$(nproc)
THREADS=$(( CORES / RANKS )); [ "$THREADS" -ge 1 ] || THREADS=1
echo "git $(git rev-parse --short HEAD 2>/dev/null || echo unknown), $RANKS ranks x $THREADS threads" >&2
mpirun -np "$RANKS" target/release/brickcast render demo --threads "$THREADS" \
  --resolution 1024 -o demo.png --raw demo.npy "$@"
