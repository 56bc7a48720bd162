#!/usr/bin/env bash
# Smoke render under mpirun: one small run (default 2 ranks x 1 thread, 256^2
# of the demo) that checks the launch, MPI, the PNG and one metrics record per
# rank. Writes OUT/smoke-P2-T1.jsonl, .log, smoke.log, smoke-runs.tsv.
#   bash jobs/local/smoke.sh [--bin PATH] [--ranks 2] [--resolution 256] [--out DIR]   (--help)
set -euo pipefail
BC_REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"; BC_SCRIPT="jobs/local/smoke.sh"
# shellcheck source=../ensure-deps.sh
source "$BC_REPO/jobs/ensure-deps.sh"
brickcast_mpi_env                     # root flags, oversubscribe, shared-memory/loopback transports
source "$BC_REPO/jobs/common.sh"
RANKS=2 RES=256
bc_parse_args smoke "$@"
bc_provenance
P=${RANKS%% *}; T=$THREADS; N="smoke-P$P-T$T"
[ "$DRY_RUN" = 1 ] || rm -f "$IMAGES/$N.png"     # so the check below sees this run's image
bc_run "$N" "$P" "$T" "$RES" -- mpirun -np "$P" --bind-to "$BIND" "$BIN" render "$DATASET" --resolution "$RES" --threads "$T" -o "$IMAGES/$N.png" --metrics "$OUT/$N.jsonl" "${EXTRA[@]}"
if [ "$DRY_RUN" = 0 ] && [ "$BC_FAILED" = 0 ] && [ ! -s "$IMAGES/$N.png" ]; then echo "smoke: no image $IMAGES/$N.png" | tee -a "$LOG"; BC_FAILED=$((BC_FAILED + 1)); fi
bc_finish
