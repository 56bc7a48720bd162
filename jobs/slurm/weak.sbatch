#!/bin/bash
# Weak scaling through Slurm: resolution round(B*sqrt(P)) for --base-resolution B
# (default 512) and each P in --ranks (default "1 2 4"), so pixels per rank
# stay fixed (the volume does not grow: weak in the image work only).
#   sbatch -o bench/results/slurm/%x-%j.out jobs/slurm/weak.sbatch [--bin PATH] [--ranks "1 2 4"] [--base-resolution 512] [--out DIR]   (--help)
#SBATCH --job-name=bc-weak
#SBATCH --nodes=1
#SBATCH --ntasks=4
#SBATCH --cpus-per-task=1
#SBATCH --exclusive
#SBATCH --time=00:30:00
#SBATCH --output=%x-%j.out
# Submit from the repository root (or set BRICKCAST_REPO); sbatch runs a copy
# of this file, so the repository is found through SLURM_SUBMIT_DIR. One
# allocation runs the whole sweep, one job step (srun) per configuration, so
# configurations never share the node with each other. Raise --ntasks
# (sbatch -n N) for sweeps beyond 4 CPUs; the script refuses a sweep that
# does not fit before running any of it.
set -euo pipefail
BC_REPO="${BRICKCAST_REPO:-${SLURM_SUBMIT_DIR:-$(pwd)}}"; BC_SCRIPT="jobs/slurm/weak.sbatch"
[ -f "$BC_REPO/jobs/common.sh" ] || { echo "error: $BC_REPO is not the brickcast repository; submit from its root or set BRICKCAST_REPO" >&2; exit 1; }
# shellcheck source=../ensure-deps.sh
source "$BC_REPO/jobs/ensure-deps.sh"
brickcast_mpi_env                     # root flags, oversubscribe, shared-memory/loopback transports (also used by srun-launched ranks)
source "$BC_REPO/jobs/common.sh"
OUT="$BC_REPO/bench/results/slurm"
bc_parse_args weak "$@"
bc_provenance
T=$THREADS
MAXP=0; for P in $RANKS; do [ "$P" -gt "$MAXP" ] && MAXP=$P; done
bc_slurm_check_fit $((MAXP * T))
for REP in $(seq "$REPEAT"); do
  for P in $RANKS; do
    R=$(bc_weak_res "$BASE_RES" "$P")
    N=$(bc_name "weak-P$P-T$T-R$R")
    bc_slurm_launch "$P" "$T"
    bc_run "$N" "$P" "$T" "$R" -- "${LAUNCH[@]}" "$BIN" render "$DATASET" --resolution "$R" --threads "$T" -o "$IMAGES/$N.png" --metrics "$OUT/$N.jsonl" "${EXTRA[@]}"
  done
done
bc_finish
