#!/usr/bin/env bash
# I/O benchmark: for each shared 3D dataset at P = 1, 2, 4 (or the given P),
# the field bytes each rank needed (brickcast's counter), the bytes the
# kernel delivered to it (rchar, measured by brickcast-measure around each
# rank), the amplification and the read+build throughput.
# Usage: bash jobs/bench-io.sh [P...]   (needs ../shared)
set -euo pipefail
cd "$(dirname "$0")/.."
source jobs/ensure-deps.sh
brickcast_ensure_deps
brickcast_mpi_env
cargo build --release --bins
B=target/release/brickcast
M=target/release/brickcast-measure
S=${BRICKCAST_SHARED:-../shared}
PS=("$@"); [ ${#PS[@]} -gt 0 ] || PS=(1 2 4)
T=$(mktemp -d); trap 'rm -rf "$T"' EXIT
echo "# git $(git rev-parse --short HEAD), $(nproc) cores; render 64^2, 1 thread per rank"
printf "%-44s %2s %14s %14s %6s %8s %8s\n" dataset P field_MB/rank OS_MB/rank amp build_s MB/s
for ds in reference/data/u128.h5 reference/data/amr3.h5 \
  data/enzo_tiny_cosmology_DD0018/DD0018/DD0018 data/enzo_collapse3spheres_amr/DD0003/DD0003 \
  data/athenapp_blast3d_amr_mb16/Blast.out2.00001.athdf data/athenapp_blast3d_amr_mb8/Blast.out2.00001.athdf \
  data/flashx_sedov3d_amr/sedov3d_hdf5_plt_cnt_0001 data/chombo_explosion3d_amr/explosion.000010.3d.hdf5; do
  [ -e "$S/$ds" ] || { echo "missing $S/$ds" >&2; continue; }
  for P in "${PS[@]}"; do
    rm -f "$T"/m.*
    log=$(mpirun -np "$P" "$M" "$T/m" -- "$B" render "$S/$ds" --resolution 64 --threads 1 -o "$T/o.png" 2>&1 | tr -d '\000')
    field=$(echo "$log" | awk '/^rank /{t=1;next} t&&$1~/^[0-9]+$/{s=s sprintf("%.3f ", $8)} END{print s}')
    maxf=$(echo "$log" | awk '/^rank /{t=1;next} t&&$1~/^[0-9]+$/{if($8>m)m=$8} END{print m}')
    build=$(echo "$log" | awk '/^rank /{t=1;next} t&&$1~/^[0-9]+$/{if($3>m)m=$3} END{print m}')
    os=$(cat "$T"/m.* | awk '/^rchar/{printf "%.3f ", $2/1e6}')
    maxos=$(cat "$T"/m.* | awk '/^rchar/{if($2>m)m=$2} END{print m/1e6}')
    printf "%-44s %2s %14s %14s %6.3f %8s %8.1f\n" "$(basename "$(dirname "$ds")")/$(basename "$ds")" "$P" \
      "$(echo $field | tr ' ' '/')" "$(echo $os | tr ' ' '/')" "$(echo "$maxos $maxf" | awk '{print $1/$2}')" "$build" \
      "$(echo "$maxf $build" | awk '{print ($2>0)?$1/$2:0}')"
  done
done
