#!/usr/bin/env bash
# Submit the Slurm job scripts (each one allocation that loops over its
# configurations) and optionally wait for them. Every script asks for
# --exclusive, so the jobs queue behind each other and never share the node.
#
#   bash jobs/slurm/submit.sh [--kinds "smoke strong weak hybrid"] [--out DIR] [--wait] [-- FLAGS for every script]
#   e.g. bash jobs/slurm/submit.sh --wait -- --bin target/release/brickcast --repeat 3
#
# Run from anywhere; jobs are submitted from the repository root (their
# SLURM_SUBMIT_DIR), job logs go to OUT/bc-KIND-JOBID.out and the metrics
# to OUT (default bench/results/slurm). Needs SLURM_CONF for the private
# cluster of cluster.sh (set here when its config exists).
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
KINDS="smoke strong weak hybrid"; OUT="$REPO/bench/results/slurm"; WAIT=0; FLAGS=()
while [ $# -gt 0 ]; do
  case "$1" in
    --kinds) KINDS=$2; shift 2 ;;
    --out) OUT=$2; shift 2 ;;
    --wait) WAIT=1; shift ;;
    -h|--help) sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    --) shift; FLAGS=("$@"); break ;;
    *) echo "error: unknown flag '$1' (see --help)" >&2; exit 2 ;;
  esac
done
if [ -z "${SLURM_CONF:-}" ] && [ -f "${BRICKCAST_SLURM_DIR:-${TMPDIR:-/tmp}/brickcast-slurm}/etc/slurm.conf" ]; then
  export SLURM_CONF="${BRICKCAST_SLURM_DIR:-${TMPDIR:-/tmp}/brickcast-slurm}/etc/slurm.conf"
fi
mkdir -p "$OUT"            # sbatch does not create the -o directory (the job then dies: "Slurmd could not connect IO")
OUT=$(cd "$OUT" && pwd)
cd "$REPO"
IDS=()
for K in $KINDS; do
  [ -f "jobs/slurm/$K.sbatch" ] || { echo "error: no jobs/slurm/$K.sbatch" >&2; exit 2; }
  ID=$(sbatch --parsable -o "$OUT/%x-%j.out" "jobs/slurm/$K.sbatch" --out "$OUT" "${FLAGS[@]}")
  echo "submitted $K: job $ID  (sbatch -o $OUT/%x-%j.out jobs/slurm/$K.sbatch --out $OUT ${FLAGS[*]})"
  IDS+=("$ID")
done
[ "$WAIT" = 1 ] || exit 0
LIST=$(IFS=,; echo "${IDS[*]}")
while [ -n "$(squeue -h -j "$LIST" -o %i 2>/dev/null)" ]; do sleep 2; done
RC=0
for ID in "${IDS[@]}"; do
  # No accounting database here (sacct is unavailable); the job's end is in scontrol until MinJobAge.
  S=$(scontrol show job "$ID" 2>/dev/null | grep -o 'JobState=[A-Z_]*\|ExitCode=[0-9:]*' | tr '\n' ' ')
  echo "job $ID: $S"
  case "$S" in *JobState=COMPLETED*) ;; *) RC=1 ;; esac
done
exit $RC
