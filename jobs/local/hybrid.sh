#!/usr/bin/env bash
# Hybrid sweep under mpirun: ranks x threads pairs (--configs, default
# "1x1 1x2 2x1 2x2 4x1") on a fixed image (--resolution, default 1024).
# --bind-to none (default) so that a rank's threads may use every core: Open
# MPI otherwise binds each of 1-2 ranks to a single core. Writes
# OUT/hybrid-P{P}-T{T}.jsonl and .log, hybrid.log, hybrid-runs.tsv.
#   bash jobs/local/hybrid.sh [--bin PATH] [--configs "1x1 1x2 2x1 2x2 4x1"] [--resolution 1024] [--out DIR]   (--help)
set -euo pipefail
BC_REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"; BC_SCRIPT="jobs/local/hybrid.sh"
# shellcheck source=../ensure-deps.sh
source "$BC_REPO/jobs/ensure-deps.sh"
brickcast_mpi_env
source "$BC_REPO/jobs/common.sh"
bc_parse_args hybrid "$@"
bc_provenance
for REP in $(seq "$REPEAT"); do
  for C in $CONFIGS; do
    P=${C%x*}; T=${C#*x}
    N=$(bc_name "hybrid-P$P-T$T")
    bc_run "$N" "$P" "$T" "$RES" -- mpirun -np "$P" --bind-to "$BIND" "$BIN" render "$DATASET" --resolution "$RES" --threads "$T" -o "$IMAGES/$N.png" --metrics "$OUT/$N.jsonl" "${EXTRA[@]}"
  done
done
bc_finish
