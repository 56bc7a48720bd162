#!/usr/bin/env bash
# Make the Python venv of the colormap generator and checks, of the Python
# package's tests (maturin, pytest, mpi4py) and of yt's
# tutorial reference): target/pyvenv, with the pins of
# jobs/python-requirements.txt (the versions yt's references were made
# with). Idempotent: when the venv already holds exactly those pins it
# returns at once. Prints the venv's python on stdout.
#   bash jobs/py-venv.sh            # -> target/pyvenv/bin/python
# BRICKCAST_PYVENV overrides the location.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=${BRICKCAST_PYVENV:-$PWD/target/pyvenv}
req=jobs/python-requirements.txt
stamp="$venv/.brickcast-requirements"
if [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && cmp -s "$req" "$stamp"; then
  echo "$venv/bin/python"
  exit 0
fi
echo "py-venv: creating $venv with $req (pip, from PyPI)" >&2
rm -rf "$venv"
mkdir -p "$(dirname "$venv")"
python3 -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --no-input -r "$req" >&2
cp "$req" "$stamp"
echo "$venv/bin/python"
