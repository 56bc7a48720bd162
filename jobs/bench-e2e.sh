#!/usr/bin/env bash
# End-to-end benchmark (issue 12): generate uniform 256^3, 384^3, 512^3 and a
# 3-level AMR float32 dataset, then time brickcast's default render (whole
# process, and its phases) and yt 4.4.3's default load + create_scene +
# render on the same file in the same run; print the ratio.
# Usage: bash jobs/bench-e2e.sh [SIZES...]   (default: 256 384 512)
# yt comes from a venv at target/yt-venv (made from PyPI on first use).
set -euo pipefail
cd "$(dirname "$0")/.."
source jobs/ensure-deps.sh
brickcast_ensure_deps
cargo build --release --bins
VENV=${VENV:-target/yt-venv}
if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c "import yt" 2>/dev/null; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q yt==4.4.3 h5py==3.16.0 numpy==2.4.6
fi
SIZES=("$@"); [ ${#SIZES[@]} -gt 0 ] || SIZES=(256 384 512)
D=${BENCH_DIR:-target/bench-e2e}; mkdir -p "$D"
RES=${RES:-512}
T=${THREADS:-$(nproc)}
echo "# git $(git rev-parse --short HEAD), $(nproc) cores, $T threads, ${RES}^2, defaults"
# Memory bandwidth (read + write) of a 512 MB copy with every thread: a
# build that reads the field once and writes as many vertex bytes takes at
# least 2 x field / BW; "x_bw" is the build's time over that bound.
BW=$(target/release/brickcast-gen membw 512)
echo "# copy bandwidth ${BW} GB/s (read + write, $T threads)"
printf "%-14s %9s %9s %9s %9s %8s %6s   %9s %9s %9s   %6s\n" dataset bc_build bc_render bc_total bc_peakMB build_GBs x_bw yt_load yt_render yt_total ratio
run() {
  local name=$1 file=$2 spec=$3 kind=$4
  local log peak yt
  log=$( { /usr/bin/time -f "PEAK %M" target/release/brickcast render "$spec" -o "$D/bc.png" --resolution "$RES" --threads "$T"; } 2>&1 | tr -d '\000')
  peak=$(echo "$log" | awk '/^PEAK/{print $2/1024}')
  local row; row=$(echo "$log" | awk '/^rank /{t=1;next} t&&$1=="0"{print $3, $4, $7; exit}')
  local mb; mb=$(echo "$log" | awk '/^rank /{t=1;next} t&&$1=="0"{print $8; exit}')
  local build; build=$(echo "$row" | awk '{print $1}')
  local gbs xbw
  gbs=$(awk -v m="$mb" -v b="$build" 'BEGIN{printf "%.2f", m/1000/b}')
  xbw=$(awk -v m="$mb" -v b="$build" -v w="$BW" 'BEGIN{printf "%.1f", b/(2*m/1000/w)}')
  local wall; wall=$(echo "$row" | awk '{print $3}')
  yt=$(OMP_NUM_THREADS=$T "$VENV/bin/python" bench/yt_e2e.py "$file" "$kind" "$RES")
  local yl yr ytot
  yl=$(echo "$yt" | "$VENV/bin/python" -c "import json,sys; d=json.load(sys.stdin); print(f\"{d['read']+d['load']:.2f}\")")
  yr=$(echo "$yt" | "$VENV/bin/python" -c "import json,sys; d=json.load(sys.stdin); print(f\"{d['render']:.2f}\")")
  ytot=$(echo "$yt" | "$VENV/bin/python" -c "import json,sys; d=json.load(sys.stdin); print(f\"{d['total']:.2f}\")")
  printf "%-14s %9s %9s %9s %9.0f %8s %6s   %9s %9s %9s   %6.1f\n" "$name" $row "$peak" "$gbs" "$xbw" "$yl" "$yr" "$ytot" \
    "$(echo "$ytot $wall" | awk '{print $1/$2}')"
}
for n in "${SIZES[@]}"; do
  f="$D/u$n.h5"; [ -e "$f" ] || target/release/brickcast-gen uniform "$n" "$f"
  run "uniform $n^3" "$f" "$f:/density" uniform
done
f="$D/amr384.h5"; [ -e "$f" ] || target/release/brickcast-gen amr 384 "$f"
run "amr 3x192^3" "$f" "$f" amr
