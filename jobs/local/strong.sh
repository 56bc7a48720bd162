#!/usr/bin/env bash
# Strong scaling under mpirun: the same image (--resolution, default 1024^2 of
# the demo) for each P in --ranks (default "1 2 4"), --threads per rank
# (default 1). Ranks beyond the cores are oversubscribed. Writes
# OUT/strong-P{P}-T{T}.jsonl and .log per run, strong.log, strong-runs.tsv.
#   bash jobs/local/strong.sh [--bin PATH] [--ranks "1 2 4"] [--threads 1] [--resolution 1024] [--out DIR]   (--help)
set -euo pipefail
BC_REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"; BC_SCRIPT="jobs/local/strong.sh"
# shellcheck source=../ensure-deps.sh
source "$BC_REPO/jobs/ensure-deps.sh"
brickcast_mpi_env
source "$BC_REPO/jobs/common.sh"
bc_parse_args strong "$@"
bc_provenance
T=$THREADS
for REP in $(seq "$REPEAT"); do
  for P in $RANKS; do
    N=$(bc_name "strong-P$P-T$T")
    bc_run "$N" "$P" "$T" "$RES" -- mpirun -np "$P" --bind-to "$BIND" "$BIN" render "$DATASET" --resolution "$RES" --threads "$T" -o "$IMAGES/$N.png" --metrics "$OUT/$N.jsonl" "${EXTRA[@]}"
  done
done
bc_finish
