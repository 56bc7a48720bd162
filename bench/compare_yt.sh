#!/usr/bin/env bash
# brickcast against yt 4.4.3 on the yt harness's scenes, in one run: per
# (dataset, kind, threads) yt's time, brickcast's times, their ratio and the
# agreement of the images (max |brickcast - yt| / peak per channel, PASS
# below 1e-6). The work is done by bench/compare_yt.py under the yt venv;
# this script finds (or, with --setup, makes) the venv.
#
# Usage: bash bench/compare_yt.sh [--setup] [--venv DIR] [--datasets u128,u256,amr3]
#          [--threads 1,2] [--resolution 512] [--big-proj 2048] [--reps 3]
#          [--extra-tries 2] [--quiet-wait 60] [--tol 1e-6] [--out DIR] [--bin PATH] [--shared DIR]
#
#   --setup        create the venv from the harness's requirements.txt (exact
#                  pins, PyPI) when it is missing, then run the comparison
#   --venv DIR     the yt venv (default $VENV, else target/yt-venv)
#   --datasets     any of u128, u256, amr3 (u128, amr3 from ../shared/reference/data;
#                  u256 from there if present, else generated once with the
#                  harness's gen_data.py into OUT/data)
#   --threads      yt: OMP_NUM_THREADS=T and num_threads=T (as render.py is run);
#                  brickcast: --threads T, one process, no MPI
#   --resolution N image side of the volume render and the projection (default 512)
#   --big-proj N   an extra u128 projection at N^2 (default 2048; 0: none)
#   --reps K       yt: median of K warm calls (harness timing); brickcast: median of K runs
#   --extra-tries E  yt warm calls allowed to replace calls disturbed by other load (harness rule)
#   --quiet-wait S before each yt process and each brickcast block, wait up to S s for a
#                  quiet machine (the harness's wait_quiet.py; 0: never)
#   --tol X        PASS if max |diff| / peak < X in every channel (default 1e-6)
#   --out DIR      default target/compare-yt: compare_yt.md (the table), compare_yt.json
#                  (every timing), arrays/ (yt float64 and brickcast float32 images),
#                  brickcast.log, the --metrics files, yt_*.json
#   --bin PATH     brickcast binary (default target/release/brickcast; not built here;
#                  copied to OUT/brickcast first, so a rebuild during the run does not mix binaries)
#
# Runs one thing at a time (yt, then brickcast, per dataset and thread count).
# The full default run takes about 10 minutes on 2 idle cores. Exit status 1
# when an agreement check fails.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
VENV=${VENV:-target/yt-venv}
SHARED=../shared
SETUP=0
ARGS=()
while [ $# -gt 0 ]; do
  case $1 in
    --setup) SETUP=1 ;;
    --venv) VENV=${2:?--venv needs a directory}; shift ;;
    --shared) SHARED=${2:?--shared needs a directory}; ARGS+=("$1" "$2"); shift ;;
    -h | --help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) ARGS+=("$1") ;;
  esac
  shift
done
HARNESS=$SHARED/reference/yt-harness
REQ=$HARNESS/requirements.txt
PY=$VENV/bin/python

venv_ok() { [ -x "$PY" ] && "$PY" -c "import yt, h5py, numpy" 2> /dev/null; }

if ! venv_ok; then
  if [ "$SETUP" = 1 ]; then
    BASE=$(command -v python3.11 || command -v python3)
    echo "== creating the yt venv $VENV with $BASE from $REQ"
    "$BASE" -m venv "$VENV"
    "$VENV/bin/pip" install -q --upgrade pip
    "$VENV/bin/pip" install -q -r "$REQ"
    venv_ok || { echo "the venv $VENV still cannot import yt, h5py and numpy" >&2; exit 2; }
  else
    cat >&2 << EOF
No yt venv at $VENV (a python that imports yt, h5py and numpy). Make it, from $(pwd), with
  bash bench/compare_yt.sh --setup${VENV:+ --venv $VENV} [other flags]
which runs
  python3.11 -m venv $VENV
  $VENV/bin/pip install --upgrade pip
  $VENV/bin/pip install -r $REQ
(python3.11 as the harness used; any python3 with these wheels works.)
EOF
    exit 2
  fi
fi
YTV=$("$PY" -c "import yt; print(yt.__version__)")
[ "$YTV" = 4.4.3 ] || echo "warning: $VENV has yt $YTV, the harness's references are yt 4.4.3" >&2
CMD="bash bench/compare_yt.sh"
[ ${#ARGS[@]} -gt 0 ] && CMD+=" ${ARGS[*]}"
exec "$PY" bench/compare_yt.py --command "$CMD" ${ARGS[@]+"${ARGS[@]}"}
