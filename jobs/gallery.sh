#!/usr/bin/env bash
# Regenerate every image the docs link to (docs/images/*.png), each with
# the command its page shows. Run from anywhere:
#     bash jobs/gallery.sh
# Needs target/release/brickcast (built here if missing) and, for the
# strips and pairs, the venv of jobs/py-venv.sh (Pillow, from matplotlib).
# The scaling plots (scaling-*.png) come from `brickcast scaling report`
# (jobs/README.md), not from here. doc_images::every_linked_image_exists
# checks that no page links to a missing image.
set -euo pipefail
cd "$(dirname "$0")/.."
source jobs/ensure-deps.sh
brickcast_ensure_deps
brickcast_mpi_env
[ -x target/release/brickcast ] || cargo build --release --bin brickcast
B="$PWD/target/release/brickcast"
PY=$(bash jobs/py-venv.sh)
E=../shared/data/enzo_tiny_cosmology_DD0018/DD0018/DD0018
AMR3=../shared/reference/data/amr3.h5
OUT="$PWD/docs/images"
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
r() { echo "+ brickcast $*" >&2; "$B" "$@" -q; }

# docs/gallery.md: the datasets at their defaults (the demo as jobs/demo.sh
# renders it, on 2 ranks)
mpirun -np 2 "$B" render demo --threads 1 --resolution 1024 -o "$OUT/demo.png" -q
r render "$E" -o "$OUT/enzo_dd0018.png"

# docs/cameras.md: the lenses (demo, `brickcast render demo -o OUT.png` plus the flags shown)
r render demo --lens perspective --fov 60 -o "$OUT/lens-perspective.png"
r render demo --lens fisheye --fov 180 --position 0.5,0.5,0.45 --center 0.5,0.5,0.9 --north 0,1,0 -o "$OUT/lens-fisheye.png"
r render demo --lens spherical --resolution 512x256 -o "$OUT/lens-spherical.png"
r render demo --lens perspective --stereo side-by-side --eye-separation 0.02 -o "$OUT/lens-stereo-sbs.png"
# an orbit: six of the 36 frames in a strip
mkdir -p "$TMP/orbit"
r movie demo --frames 36 --orbit 360 --resolution 256 --no-mp4 -o "$TMP/orbit/frame_%04d.png"
# annotations
r render demo --colorbar --draw-domain --draw-axes --width 1.5,1.125 --depth 2 --normal 1,0.7,0.5 --resolution 512x384 -o "$OUT/annotations.png"
r render "$AMR3" --draw-grids --draw-domain --normal 1,0.6,0.4 --resolution 384 -o "$OUT/annotations-grids.png"

# docs/transfer-functions.md
r render demo --log --resolution 256 -o "$OUT/tf-demo-sample.png" \
  --tf "sample v=-3 w=0.05 alpha=0.05 cmap=plasma; sample v=-1.5 w=0.02 alpha=0.3 cmap=viridis; sample v=0.5 w=0.02 alpha=1 cmap=arbre"
r render "$E" --resolution 256 --tf-file docs/examples/enzo-multivariate.toml -o "$OUT/tf-enzo-multivariate.png"
r render "$E" --resolution 256 -o "$OUT/tf-enzo-planck-yt.png" \
  --tf "planck T=Temperature rho=Density T_bounds=2,7.2 rho_bounds=-2,3.1 scattering=none"
r render "$E" --resolution 256 -o "$OUT/tf-enzo-planck.png" \
  --tf "planck T=Temperature rho=Density T_bounds=2,7.2 rho_bounds=-2,3.1 anorm=3"
r render demo --resolution 256 -o "$OUT/tf-demo-planck.png" --tf "planck T=temperature rho=density anorm=1e3"
r render "$E" --tf "projection R=Density B=Temperature" -o "$OUT/tf-enzo-projection.png"
r render "$E" --resolution 256 --tf "planck T=Temperature rho=Density" -o "$OUT/tf-enzo-planck-default.png"
# pre-integration: thin layers at 5 samples per cell, sampled and pre-integrated
r render "$E" --resolution 256 --tf "layers n=6 w=0.002" -o "$TMP/sampled.png"
r render "$E" --resolution 256 --tf "layers n=6 w=0.002" --preintegrate -o "$TMP/preint.png"
r render demo -o "$TMP/demo.png" --tf-plot "$TMP/tf.png"
r render demo --resolution 256 -o "$TMP/unlit.png"
r render demo --light --light-dir 1,0.5,1 --resolution 256 -o "$TMP/lit.png"

# Strips and pairs (side by side, on black, the same height).
"$PY" - "$TMP" "$OUT" <<'EOF'
import sys
from PIL import Image

tmp, out = sys.argv[1], sys.argv[2]


def row(paths, dest, height=256):
    ims = [Image.open(p).convert("RGB") for p in paths]
    ims = [im.resize((round(im.width * height / im.height), height), Image.LANCZOS) for im in ims]
    strip = Image.new("RGB", (sum(im.width for im in ims), height))
    x = 0
    for im in ims:
        strip.paste(im, (x, 0))
        x += im.width
    strip.save(dest)
    print(f"wrote {dest}", file=sys.stderr)


row([f"{tmp}/orbit/frame_{i:04d}.png" for i in range(0, 36, 6)], f"{out}/movie-orbit-strip.png", 192)
row([f"{tmp}/demo.png", f"{tmp}/tf.png"], f"{out}/helper-demo-pair.png", 384)
row([f"{tmp}/unlit.png", f"{tmp}/lit.png"], f"{out}/tf-demo-lit-pair.png", 256)
row([f"{tmp}/sampled.png", f"{tmp}/preint.png"], f"{out}/preint-pair.png", 256)
EOF
echo "gallery: $(ls "$OUT"/*.png | wc -l) images in docs/images" >&2
