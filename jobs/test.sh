#!/usr/bin/env bash
# The test command (README): installs missing system packages, then runs the
# whole suite (unit, integration, CLI and real-MPI tests) in release mode,
# and ends with one line naming every test that skipped a check (a missing
# ../shared file, an instruction set this CPU lacks).
set -euo pipefail
cd "$(dirname "$0")/.."
source jobs/ensure-deps.sh
brickcast_ensure_deps python3-venv
brickcast_mpi_env
cargo build --release --bins
# The pinned matplotlib, cmyt and yt that colormaps::* checks every colormap
# against (target/pyvenv; quick when it is there already).
if ! bash jobs/py-venv.sh >/dev/null; then
  echo "warning: jobs/py-venv.sh could not make target/pyvenv (PyPI?): colormaps::* skips (fails under BRICKCAST_REQUIRE_SHARED=1)" >&2
fi
export BRICKCAST_SKIP_LOG="$PWD/target/test-skips.log"
rm -f "$BRICKCAST_SKIP_LOG"
rc=0
cargo test --release "$@" || rc=$?
# The Python package (tests/python): `pip install .` (maturin) into the
# pinned venv of jobs/py-venv.sh (target/pyvenv), then pytest. Skipped with
# a summary entry only when the venv cannot be made (no PyPI), which fails
# under BRICKCAST_REQUIRE_SHARED=1.
if [ $# -eq 0 ]; then
  if py=$(bash jobs/py-venv.sh); then
    echo "python: pip install . into $(dirname "$(dirname "$py")")" >&2
    if PATH="$(dirname "$py"):$PATH" "$py" -m pip install --quiet --no-input --no-build-isolation --no-deps --force-reinstall . >&2; then
      (cd tests/python && "$py" -m pytest -q -p no:cacheprovider .) || rc=$?
    else
      echo "error: pip install . failed" >&2
      rc=1
    fi
  else
    printf 'python::*\tjobs/py-venv.sh could not make the venv (PyPI?)\n' >>"$BRICKCAST_SKIP_LOG"
    [ "${BRICKCAST_REQUIRE_SHARED:-0}" = 1 ] && rc=1
  fi
fi
if [ -s "$BRICKCAST_SKIP_LOG" ]; then
  n=$(cut -f1 "$BRICKCAST_SKIP_LOG" | sort -u | wc -l)
  echo "SKIPPED CHECKS: $n test(s) skipped checks: $(cut -f1 "$BRICKCAST_SKIP_LOG" | sort -u | paste -sd, - | sed 's/,/, /g')"
  echo "  (why: $BRICKCAST_SKIP_LOG; set BRICKCAST_REQUIRE_SHARED=1 to fail on missing shared data)"
else
  echo "SKIPPED CHECKS: none (every test compared what it names)"
fi
exit $rc
