#!/usr/bin/env bash
# Regenerate brickcast's colormap tables (src/transfer/colormap/tables.bin
# and index.rs, both committed) from matplotlib's registry as yt 4.4.3
# fills it, in the pinned venv of jobs/py-venv.sh:
#   bash jobs/gen-colormaps.sh
set -euo pipefail
cd "$(dirname "$0")/.."
py=$(bash jobs/py-venv.sh)
"$py" jobs/gen-colormaps.py
