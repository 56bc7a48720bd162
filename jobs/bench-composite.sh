#!/usr/bin/env bash
# Compositing benchmark at P = 2, 4, 8 ranks (oversubscribed beyond the core
# count); prints one table per P. Usage: bash jobs/bench-composite.sh [P...]
set -euo pipefail
cd "$(dirname "$0")/.."
source jobs/ensure-deps.sh
brickcast_ensure_deps
brickcast_mpi_env
cargo build --release --bins
echo "# git $(git rev-parse --short HEAD), $(nproc) cores, $(mpirun --version | head -1)"
PS=("$@"); [ ${#PS[@]} -gt 0 ] || PS=(2 4 8)
for P in "${PS[@]}"; do
  mpirun -np "$P" target/release/brickcast-composite-bench
done
