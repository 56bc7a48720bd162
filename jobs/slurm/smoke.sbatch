#!/bin/bash
# Smoke render through Slurm: one small run (default 2 ranks x 1 thread, 256^2
# of the demo) checking srun + PMIx (or mpirun inside the allocation), the PNG
# and one metrics record per rank.
#   sbatch -o bench/results/slurm/%x-%j.out jobs/slurm/smoke.sbatch [--bin PATH] [--launcher srun|mpirun] [--out DIR]   (--help)
#SBATCH --job-name=bc-smoke
#SBATCH --nodes=1
#SBATCH --ntasks=2
#SBATCH --cpus-per-task=1
#SBATCH --exclusive
#SBATCH --time=00:30:00
#SBATCH --output=%x-%j.out
# Submit from the repository root (or set BRICKCAST_REPO); sbatch runs a copy
# of this file, so the repository is found through SLURM_SUBMIT_DIR. One
# allocation runs the whole sweep, one job step (srun) per configuration, so
# configurations never share the node with each other. Raise --ntasks
# (sbatch -n N) for sweeps beyond 2 CPUs; the script refuses a sweep that
# does not fit before running any of it.
set -euo pipefail
BC_REPO="${BRICKCAST_REPO:-${SLURM_SUBMIT_DIR:-$(pwd)}}"; BC_SCRIPT="jobs/slurm/smoke.sbatch"
[ -f "$BC_REPO/jobs/common.sh" ] || { echo "error: $BC_REPO is not the brickcast repository; submit from its root or set BRICKCAST_REPO" >&2; exit 1; }
# shellcheck source=../ensure-deps.sh
source "$BC_REPO/jobs/ensure-deps.sh"
brickcast_mpi_env                     # root flags, oversubscribe, shared-memory/loopback transports (also used by srun-launched ranks)
source "$BC_REPO/jobs/common.sh"
OUT="$BC_REPO/bench/results/slurm" RANKS=2 RES=256
bc_parse_args smoke "$@"
bc_provenance
P=${RANKS%% *}; T=$THREADS; N="smoke-P$P-T$T"
bc_slurm_check_fit $((P * T))
bc_slurm_launch "$P" "$T"
[ "$DRY_RUN" = 1 ] || rm -f "$IMAGES/$N.png"     # so the check below sees this run's image
bc_run "$N" "$P" "$T" "$RES" -- "${LAUNCH[@]}" "$BIN" render "$DATASET" --resolution "$RES" --threads "$T" -o "$IMAGES/$N.png" --metrics "$OUT/$N.jsonl" "${EXTRA[@]}"
if [ "$DRY_RUN" = 0 ] && [ "$BC_FAILED" = 0 ] && [ ! -s "$IMAGES/$N.png" ]; then echo "smoke: no image $IMAGES/$N.png" | tee -a "$LOG"; BC_FAILED=$((BC_FAILED + 1)); fi
bc_finish
