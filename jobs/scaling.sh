#!/usr/bin/env bash
# Strong-scaling sweep on one machine: P = 1, 2, 4 ranks (oversubscribed past
# the core count), one thread per rank; the per-rank phase table goes to
# scaling-P.log. Usage: bash jobs/scaling.sh [DATASET] [RESOLUTION]
set -euo pipefail
cd "$(dirname "$0")/.."
source jobs/ensure-deps.sh
brickcast_mpi_env
DS="${1:-demo}"; RES="${2:-1024}"
cargo build --release --bins
for P in 1 2 4; do
  echo "git $(git rev-parse --short HEAD) P=$P threads=1 $(mpirun --version | head -1)" > "scaling-$P.log"
  mpirun -np "$P" target/release/brickcast render "$DS" --resolution "$RES" --threads 1 -o "scaling-$P.png" 2>> "scaling-$P.log"
done
tail -n +1 scaling-*.log
