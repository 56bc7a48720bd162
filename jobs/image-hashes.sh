#!/usr/bin/env bash
# Record the bits of every image the test suite compares (ours and the
# reference it is compared with), one line per comparison, sorted:
#   bash jobs/image-hashes.sh target/hashes-before.tsv
# Run it before and after a change that must not alter any image, then
# `diff` the two files: any line that differs names the test whose image
# changed. Extra arguments go to `cargo test` (e.g. a test-name filter).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: bash jobs/image-hashes.sh OUT.tsv [cargo test args]}
shift
source jobs/ensure-deps.sh
brickcast_ensure_deps
brickcast_mpi_env
cargo build --release --bins
tmp="$(realpath -m "$out").partial"
rm -f "$tmp"
BRICKCAST_IMAGE_HASHES="$tmp" cargo test --release "$@" >/dev/null 2>&1 || echo "note: some tests failed; their hashes are still recorded" >&2
sort "$tmp" >"$out"
rm -f "$tmp"
echo "$(wc -l <"$out") comparison(s) recorded in $out"
