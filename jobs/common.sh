#!/usr/bin/env bash
# Shared by jobs/local/*.sh and jobs/slurm/*.sbatch: flag parsing, the
# provenance header and bc_run, which logs, times and records one launch.
# Sourced, not run. The scripts keep their own launch lines; this file only
# wraps them.
#
# After bc_parse_args every flag is a variable:
#   DATASET RES RANKS THREADS CONFIGS BASE_RES OUT IMAGES BIN REPEAT
#   LAUNCHER (srun|mpirun) SRUN_MPI BIND DRY_RUN EXTRA (array: args after --)
# Outputs, per run NAME (e.g. strong-P2-T1):
#   OUT/NAME.jsonl    brickcast --metrics (one record per rank)
#   OUT/NAME.log      the run's stderr+stdout (rank 0's phase table)
#   OUT/KIND.log      provenance header, then each launch line with its wall time and exit code
#   OUT/KIND-runs.tsv one row per run: name kind ranks threads resolution wall_s rc metrics load1_before load1_after
# Images go to IMAGES (default ${TMPDIR:-/tmp}/brickcast-images/KIND), not to OUT, so
# result directories stay small.

# shellcheck disable=SC2034  # the variables set here are read by the scripts that source this file
# Log files without ANSI colours (brickcast's logger honours NO_COLOR).
export NO_COLOR=1

bc_usage() {
  local kind=$1
  cat <<EOF
usage: $BC_SCRIPT [flags] [-- extra brickcast render flags]

  --dataset DS        dataset: demo, a path, FILE.h5:/dset (default: $DATASET)
  --resolution N      image side in pixels (default: $RES)$( [ "$kind" = weak ] && printf '\n                      (weak: ignored; see --base-resolution)')
  --ranks "1 2 4"     MPI rank counts to sweep (default: "$RANKS")
  --threads N         rayon threads per rank (default: $THREADS)
  --configs "PxT .."  hybrid: ranks x threads pairs (default: "$CONFIGS")
  --base-resolution N weak: resolution at P=1; P ranks get round(N*sqrt(P)) (default: $BASE_RES)
  --repeat K          run every configuration K times (names get -r1..-rK when K > 1) (default: $REPEAT)
  --out DIR           metrics (.jsonl), logs, runs table (default: $OUT)
  --images DIR        PNGs (default: ${TMPDIR:-/tmp}/brickcast-images/KIND)
  --bin PATH          brickcast binary (default: the repository's target/release/brickcast)
  --launcher L        Slurm scripts: srun (default) or mpirun inside the allocation
  --srun-mpi TYPE     srun --mpi=TYPE (default: $SRUN_MPI; Debian's Open MPI 4.1 needs pmix)
  --bind B            mpirun --bind-to B (default: $BIND; Open MPI binds 1-2 ranks to one core each,
                      which would put a rank's threads on one core)
  --dry-run           print the launch lines, run nothing
  -h, --help          this help

Kinds: smoke (one run at --ranks' first P), strong (fixed --resolution, sweep --ranks),
weak (pixels grow with P), hybrid (sweep --configs).
EOF
}

# bc_parse_args KIND "$@"  (defaults may be preset by the caller before the call)
bc_parse_args() {
  KIND=$1; shift
  BC_ARGS=("$@")
  DATASET="${DATASET:-demo}"
  RES="${RES:-1024}"
  RANKS="${RANKS:-1 2 4}"
  THREADS="${THREADS:-1}"
  CONFIGS="${CONFIGS:-1x1 1x2 2x1 2x2 4x1}"
  BASE_RES="${BASE_RES:-512}"
  REPEAT="${REPEAT:-1}"
  OUT="${OUT:-$BC_REPO/bench/results/local}"
  IMAGES="${IMAGES:-}"
  BIN="${BIN:-$BC_REPO/target/release/brickcast}"
  LAUNCHER="${LAUNCHER:-srun}"
  SRUN_MPI="${SRUN_MPI:-pmix}"
  BIND="${BIND:-none}"
  DRY_RUN=0
  EXTRA=()
  while [ $# -gt 0 ]; do
    case "$1" in
      --dataset) DATASET=$2; shift 2 ;;
      --resolution) RES=$2; shift 2 ;;
      --ranks) RANKS=$2; shift 2 ;;
      --threads) THREADS=$2; shift 2 ;;
      --configs) CONFIGS=$2; shift 2 ;;
      --base-resolution) BASE_RES=$2; shift 2 ;;
      --repeat) REPEAT=$2; shift 2 ;;
      --out) OUT=$2; shift 2 ;;
      --images) IMAGES=$2; shift 2 ;;
      --bin) BIN=$2; shift 2 ;;
      --launcher) LAUNCHER=$2; shift 2 ;;
      --srun-mpi) SRUN_MPI=$2; shift 2 ;;
      --bind) BIND=$2; shift 2 ;;
      --dry-run) DRY_RUN=1; shift ;;
      -h|--help) bc_usage "$KIND"; exit 0 ;;
      --) shift; EXTRA=("$@"); break ;;
      *) echo "error: unknown flag '$1' (see --help)" >&2; exit 2 ;;
    esac
  done
  case "$LAUNCHER" in srun|mpirun) ;; *) echo "error: --launcher must be srun or mpirun" >&2; exit 2 ;; esac
  IMAGES="${IMAGES:-${TMPDIR:-/tmp}/brickcast-images/$KIND}"
  if [ "$DRY_RUN" = 0 ]; then
    [ -x "$BIN" ] || { echo "error: brickcast binary '$BIN' not found or not executable (build it, or pass --bin PATH)" >&2; exit 1; }
    mkdir -p "$OUT" "$IMAGES"
  fi
  BIN_ABS=$(readlink -f "$BIN" 2>/dev/null || echo "$BIN")
  LOG="$OUT/$KIND.log"
  TSV="$OUT/$KIND-runs.tsv"
}

# The provenance header: to stdout and to OUT/KIND.log (which it starts).
bc_provenance() {
  local rev dirty
  rev=$(git -C "$BC_REPO" rev-parse HEAD 2>/dev/null || echo unknown)
  dirty=$(git -C "$BC_REPO" status --porcelain --untracked-files=no 2>/dev/null | grep -q . && echo " (dirty)" || true)
  {
    echo "# brickcast $KIND"
    echo "# command:   $BC_SCRIPT$(printf ' %q' "${BC_ARGS[@]}")"
    echo "# cwd:       $(pwd)"
    echo "# git:       $rev$dirty"
    echo "# host:      $(hostname) ($(nproc) cores visible)"
    echo "# date:      $(date -Is)"
    echo "# mpirun:    $(mpirun --version 2>/dev/null | head -1)"
    echo "# binary:    $BIN_ABS ($("$BIN" --version 2>/dev/null || echo '?'); sha256 $(sha256sum "$BIN" 2>/dev/null | cut -c1-16))"
    echo "# dataset:   $DATASET"
    echo "# load:      $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null)"
    if [ -n "${SLURM_JOB_ID:-}" ]; then
      echo "# slurm:     $(srun --version 2>/dev/null), job $SLURM_JOB_ID ($SLURM_JOB_NAME) on $SLURM_JOB_NODELIST, ntasks=${SLURM_NTASKS:-?} cpus_on_node=${SLURM_CPUS_ON_NODE:-?}, launcher $LAUNCHER$( [ "$LAUNCHER" = srun ] && echo " --mpi=$SRUN_MPI")"
    fi
    echo "# env:       OMPI_MCA_btl=${OMPI_MCA_btl:-} OMPI_MCA_rmaps_base_oversubscribe=${OMPI_MCA_rmaps_base_oversubscribe:-}"
  } | if [ "$DRY_RUN" = 1 ]; then cat; else tee "$LOG"; fi
  if [ "$DRY_RUN" = 0 ]; then
    printf 'name\tkind\tranks\tthreads\tresolution\twall_s\trc\tmetrics\tload1_before\tload1_after\n' > "$TSV"
  fi
}

# bc_name BASE -> BASE or BASE-rI when --repeat > 1 (uses $REP)
bc_name() { if [ "$REPEAT" -gt 1 ]; then echo "$1-r$REP"; else echo "$1"; fi; }

# bc_run NAME P T RES -- COMMAND...   run one launch line; log it, time it.
# Returns 0 even when the run fails (the sweep goes on); BC_FAILED counts failures.
BC_FAILED=0
bc_run() {
  local name=$1 p=$2 t=$3 res=$4; shift 5
  local line; line=$(printf '%q ' "$@")
  if [ "$DRY_RUN" = 1 ]; then echo "$line"; return 0; fi
  echo "+ $line" | tee -a "$LOG"
  rm -f "$OUT/$name.jsonl"
  local t0 t1 rc=0 wall l0 l1
  # The 1-minute load average around the run: other work on the node shows up here.
  l0=$(cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo nan)
  t0=$(date +%s.%N)
  "$@" > "$OUT/$name.log" 2>&1 || rc=$?
  t1=$(date +%s.%N)
  l1=$(cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo nan)
  wall=$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.3f", b - a }')
  local recs=0
  [ -f "$OUT/$name.jsonl" ] && recs=$(wc -l < "$OUT/$name.jsonl")
  echo "  $name: wall ${wall} s, rc $rc, $recs metrics record(s), load1 $l0 -> $l1" | tee -a "$LOG"
  if [ "$rc" -ne 0 ] || [ "$recs" -ne "$p" ]; then
    BC_FAILED=$((BC_FAILED + 1))
    echo "  $name FAILED (expected $p records); last lines of $OUT/$name.log:" | tee -a "$LOG"
    tail -n 15 "$OUT/$name.log" | sed 's/^/    /' | tee -a "$LOG"
  fi
  printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$name" "$KIND" "$p" "$t" "$res" "$wall" "$rc" "$name.jsonl" "$l0" "$l1" >> "$TSV"
  return 0
}

bc_finish() {
  [ "$DRY_RUN" = 1 ] && return 0
  echo "# finished $(date -Is): $BC_FAILED failed run(s); metrics in $OUT" | tee -a "$LOG"
  [ "$BC_FAILED" -eq 0 ]
}

# Weak scaling: round(base * sqrt(P)), even, so pixels grow as P.
bc_weak_res() { awk -v b="$1" -v p="$2" 'BEGIN { r = int(b * sqrt(p) / 2 + 0.5) * 2; print r }'; }

# Slurm: the launch prefix for P ranks x T threads inside the allocation.
# srun: Slurm starts the ranks and they wire up through PMIx (srun --mpi=pmix).
# mpirun: Open MPI's own launcher inside the allocation (it reads the
# allocation from SLURM_* and starts its daemons with srun).
bc_slurm_launch() {
  local p=$1 t=$2
  if [ "$LAUNCHER" = srun ]; then
    LAUNCH=(srun --mpi="$SRUN_MPI" --ntasks="$p" --cpus-per-task="$t" --nodes=1 --kill-on-bad-exit=1)
  else
    LAUNCH=(mpirun -np "$p" --bind-to "$BIND")
  fi
}

# Refuse a sweep that does not fit the allocation before running any of it.
bc_slurm_check_fit() {
  local need=$1 have=${SLURM_CPUS_ON_NODE:-0}
  if [ "$have" -gt 0 ] && [ "$need" -gt "$have" ]; then
    echo "error: the sweep needs $need CPUs (ranks x threads) but the allocation has $have on the node; submit with e.g. sbatch -n $need" >&2
    exit 1
  fi
}
