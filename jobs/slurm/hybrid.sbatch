#!/bin/bash
# Hybrid sweep through Slurm: ranks x threads pairs (--configs, default
# "1x1 1x2 2x1 2x2 4x1"), each a job step srun -n P -c T, on a fixed image
# (--resolution, default 1024).
#   sbatch -o bench/results/slurm/%x-%j.out jobs/slurm/hybrid.sbatch [--bin PATH] [--configs "1x1 1x2 2x1 2x2 4x1"] [--out DIR]   (--help)
#SBATCH --job-name=bc-hybrid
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
BC_REPO="${BRICKCAST_REPO:-${SLURM_SUBMIT_DIR:-$(pwd)}}"; BC_SCRIPT="jobs/slurm/hybrid.sbatch"
[ -f "$BC_REPO/jobs/common.sh" ] || { echo "error: $BC_REPO is not the brickcast repository; submit from its root or set BRICKCAST_REPO" >&2; exit 1; }
# shellcheck source=../ensure-deps.sh
source "$BC_REPO/jobs/ensure-deps.sh"
brickcast_mpi_env                     # root flags, oversubscribe, shared-memory/loopback transports (also used by srun-launched ranks)
source "$BC_REPO/jobs/common.sh"
OUT="$BC_REPO/bench/results/slurm"
bc_parse_args hybrid "$@"
bc_provenance
NEED=0; for C in $CONFIGS; do PT=$(( ${C%x*} * ${C#*x} )); [ "$PT" -gt "$NEED" ] && NEED=$PT; done
bc_slurm_check_fit "$NEED"
for REP in $(seq "$REPEAT"); do
  for C in $CONFIGS; do
    P=${C%x*}; T=${C#*x}
    N=$(bc_name "hybrid-P$P-T$T")
    bc_slurm_launch "$P" "$T"
    bc_run "$N" "$P" "$T" "$RES" -- "${LAUNCH[@]}" "$BIN" render "$DATASET" --resolution "$RES" --threads "$T" -o "$IMAGES/$N.png" --metrics "$OUT/$N.jsonl" "${EXTRA[@]}"
  done
done
bc_finish
