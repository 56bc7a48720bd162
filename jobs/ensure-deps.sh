#!/usr/bin/env bash
# Make sure the system packages brickcast builds against are installed.
# Sourced by jobs/demo.sh and jobs/test.sh. Installs what is missing when run
# as root or with password-less sudo; otherwise prints the exact command.
set -euo pipefail

# libhdf5-openmpi-dev: brickcast links parallel HDF5 (collective reads,
# --io collective); it also serves every independent read.
BRICKCAST_PKGS=(libopenmpi-dev openmpi-bin libhdf5-dev libhdf5-openmpi-dev libcfitsio-dev libclang-dev pkg-config cmake fonts-dejavu-core)

brickcast_missing_pkgs() {
  local missing=()
  for p in "${BRICKCAST_PKGS[@]}" "$@"; do
    if command -v dpkg-query >/dev/null 2>&1; then
      dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
    fi
  done
  echo "${missing[@]:-}"
}

# Extra packages may be named: `brickcast_ensure_deps ffmpeg`.
brickcast_ensure_deps() {
  if ! command -v cargo >/dev/null 2>&1; then
    echo "error: cargo (Rust) is not installed; install Rust (https://rustup.rs) and re-run." >&2
    exit 1
  fi
  if ! command -v dpkg-query >/dev/null 2>&1; then
    command -v mpirun >/dev/null 2>&1 && return 0
    echo "error: not a Debian/Ubuntu system; install Open MPI (dev + runtime), HDF5 (dev), libclang, pkg-config and cmake with your package manager." >&2
    exit 1
  fi
  local missing
  missing=$(brickcast_missing_pkgs "$@")
  [ -z "$missing" ] && { brickcast_check_hdf5_pc; return 0; }
  echo "brickcast: installing missing system packages: $missing" >&2
  local sudo=""
  if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
      sudo="sudo"
    else
      echo "error: missing system packages. Run:" >&2
      echo "  sudo apt-get update && sudo apt-get install -y $missing" >&2
      exit 1
    fi
  fi
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  # shellcheck disable=SC2086
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing
  brickcast_check_hdf5_pc
}

# The hdf5 crate finds HDF5 through pkg-config's `hdf5`, which Debian points
# at the parallel build once it is installed (update-alternatives, auto
# mode). A machine pinned to the serial one cannot build brickcast.
brickcast_check_hdf5_pc() {
  command -v pkg-config >/dev/null 2>&1 || return 0
  if ! pkg-config --cflags hdf5 2>/dev/null | grep -q -e openmpi -e mpich; then
    echo "error: pkg-config's hdf5 is the serial HDF5; brickcast needs the parallel one. Run:" >&2
    echo "  sudo update-alternatives --auto hdf5.pc    (or: --set hdf5.pc /usr/lib/\$(uname -m)-linux-gnu/pkgconfig/hdf5-openmpi.pc)" >&2
    exit 1
  fi
}

# Open MPI refuses to run as root unless told, and wants --oversubscribe for
# more ranks than cores.
brickcast_mpi_env() {
  if [ "$(id -u)" -eq 0 ]; then
    export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
  fi
  export OMPI_MCA_rmaps_base_oversubscribe=1
  # Containers without a usable network fabric: keep Open MPI on shared memory and TCP loopback.
  export OMPI_MCA_btl="${OMPI_MCA_btl:-self,vader,tcp}"
  export OMPI_MCA_btl_tcp_if_include="${OMPI_MCA_btl_tcp_if_include:-lo}"
  export OMPI_MCA_oob_tcp_if_include="${OMPI_MCA_oob_tcp_if_include:-lo}"
}
