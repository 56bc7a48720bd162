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
IOS=(${BRICKCAST_IO_MODES:-independent collective})
echo "# git $(git rev-parse --short HEAD), $(nproc) cores; render 64^2, 1 thread per rank"
echo "# field_MB: brickcast's counter summed over ranks; OS_MB: rchar summed over ranks;"
echo "# amp = OS_MB / field_MB; rank_amp: the largest per-rank ratio (under collective"
echo "# reads MPI-IO aggregators read for the others, so only the sum is meaningful)."
echo "# meta_MB: rchar of one rank that only opens the dataset (brickcast info --no-extrema:"
echo "# start-up, HDF5 superblock, headers, Enzo's text files); data_amp = (OS_MB - P meta_MB) / field_MB."
printf "%-44s %2s %-11s %9s %9s %6s %8s %7s %8s %8s %8s\n" dataset P io field_MB OS_MB amp rank_amp meta_MB data_amp build_s MB/s
for ds in reference/data/u128.h5 reference/data/amr3.h5 \
  data/enzo_tiny_cosmology_DD0018/DD0018/DD0018 data/enzo_collapse3spheres_amr/DD0003/DD0003 \
  data/athenapp_blast3d_amr_mb16/Blast.out2.00001.athdf data/athenapp_blast3d_amr_mb8/Blast.out2.00001.athdf \
  data/flashx_sedov3d_amr/sedov3d_hdf5_plt_cnt_0001 data/chombo_explosion3d_amr/explosion.000010.3d.hdf5; do
  [ -e "$S/$ds" ] || { echo "missing $S/$ds" >&2; continue; }
  rm -f "$T"/b.*
  mpirun -np 1 "$M" "$T/b" -- "$B" info "$S/$ds" --no-extrema >/dev/null 2>&1
  meta=$(awk '/^rchar/{print $2/1e6}' "$T/b.0")
  for P in "${PS[@]}"; do
    for io in "${IOS[@]}"; do
      rm -f "$T"/m.*
      log=$(mpirun -np "$P" "$M" "$T/m" -- "$B" render "$S/$ds" --resolution 64 --threads 1 --io "$io" -o "$T/o.png" 2>&1 | tr -d '\000')
      rows=$(echo "$log" | awk '/^rank /{t=1;next} t&&$1~/^[0-9]+$/{print $1, $8, $3}')
      field=$(echo "$rows" | awk '{s+=$2} END{print s}')
      build=$(echo "$rows" | awk '{if($3>m)m=$3} END{print m}')
      os=$(for r in $(echo "$rows" | awk '{print $1}'); do awk '/^rchar/{print $2/1e6}' "$T/m.$r"; done)
      ossum=$(echo "$os" | awk '{s+=$1} END{print s}')
      rankamp=$(paste <(echo "$rows") <(echo "$os") | awk '{a=$4/$2; if(a>m)m=a} END{print m}')
      printf "%-44s %2s %-11s %9.3f %9.3f %6.3f %8.2f %7.3f %8.3f %8s %8.1f\n" "$(basename "$(dirname "$ds")")/$(basename "$ds")" "$P" "$io" \
        "$field" "$ossum" "$(echo "$ossum $field" | awk '{print $1/$2}')" "$rankamp" "$meta" \
        "$(echo "$ossum $P $meta $field" | awk '{print ($1-$2*$3)/$4}')" "$build" \
        "$(echo "$field $build" | awk '{print ($2>0)?$1/$2:0}')"
    done
  done
done
