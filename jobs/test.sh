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
if [ -s "$BRICKCAST_SKIP_LOG" ]; then
  n=$(cut -f1 "$BRICKCAST_SKIP_LOG" | sort -u | wc -l)
  echo "SKIPPED CHECKS: $n test(s) skipped checks: $(cut -f1 "$BRICKCAST_SKIP_LOG" | sort -u | paste -sd, - | sed 's/,/, /g')"
  echo "  (why: $BRICKCAST_SKIP_LOG; set BRICKCAST_REQUIRE_SHARED=1 to fail on missing shared data)"
else
  echo "SKIPPED CHECKS: none (every test compared what it names)"
fi
exit $rc
