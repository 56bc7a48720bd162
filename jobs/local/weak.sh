#!/usr/bin/env bash
# Weak scaling under mpirun: the image grows with P so that pixels per rank
# stay fixed: resolution round(B*sqrt(P)) (even) for --base-resolution B
# (default 512) and each P in --ranks (default "1 2 4"). The data set does not
# grow, so this is weak scaling in the image (ray-casting and compositing
# work), not in the volume. Writes OUT/weak-P{P}-T{T}-R{N}.jsonl and .log,
# weak.log, weak-runs.tsv.
#   bash jobs/local/weak.sh [--bin PATH] [--ranks "1 2 4"] [--base-resolution 512] [--threads 1] [--out DIR]   (--help)
set -euo pipefail
BC_REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"; BC_SCRIPT="jobs/local/weak.sh"
# shellcheck source=../ensure-deps.sh
source "$BC_REPO/jobs/ensure-deps.sh"
brickcast_mpi_env
source "$BC_REPO/jobs/common.sh"
bc_parse_args weak "$@"
bc_provenance
T=$THREADS
for REP in $(seq "$REPEAT"); do
  for P in $RANKS; do
    R=$(bc_weak_res "$BASE_RES" "$P")
    N=$(bc_name "weak-P$P-T$T-R$R")
    bc_run "$N" "$P" "$T" "$R" -- mpirun -np "$P" --bind-to "$BIND" "$BIN" render "$DATASET" --resolution "$R" --threads "$T" -o "$IMAGES/$N.png" --metrics "$OUT/$N.jsonl" "${EXTRA[@]}"
  done
done
bc_finish
