"""matplotlib's own colours of every colormap yt registers, at the points that
decide a lookup: 0, 1, every bin edge k/N and the floats just below and
above it, the bin midpoints, values below 0 and above 1, NaN and +-inf.

Used by tests/integration/colormaps.rs (in the venv of jobs/py-venv.sh):
    python tests/tools/colormap_reference.py OUT_DIR
writes OUT_DIR/colormaps.json (the registry's names; per name N and the rows
of its points) and OUT_DIR/colormaps.npy (float64, one row per point:
x, r, g, b, a as `matplotlib.colormaps[name](x)` gives them).
"""

import json
import pathlib
import sys

import matplotlib
import numpy as np

import yt  # noqa: F401  (registers cmyt's maps, yt's aliases and IDL tables)


def points(n):
    edges = np.arange(n + 1, dtype=np.float64) / n
    mids = (np.arange(n, dtype=np.float64) + 0.5) / n
    special = np.array(
        [0.0, -0.0, 1.0, -1e-300, -1e-17, -0.5, -1.0, -1e300, 1.0 + 2.0**-52, 1.5, 2.0, 1e300,
         np.nan, np.inf, -np.inf, 5e-324, 1.0 - 2.0**-53, 0.1, 0.3, 0.7, 0.9]
    )
    rng = np.random.default_rng(27)
    return np.concatenate(
        [edges, np.nextafter(edges, -np.inf), np.nextafter(edges, np.inf), mids, special, rng.random(64)]
    )


def main():
    out = pathlib.Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    names = sorted(matplotlib.colormaps)
    rows, maps = [], []
    start = 0
    for name in names:
        cmap = matplotlib.colormaps[name]
        x = points(cmap.N)
        rgba = np.asarray(cmap(x), dtype=np.float64)
        rows.append(np.column_stack([x, rgba]))
        maps.append({"name": name, "n": int(cmap.N), "start": start, "count": len(x)})
        start += len(x)
    np.save(out / "colormaps.npy", np.concatenate(rows))
    meta = {
        "versions": {"matplotlib": matplotlib.__version__, "numpy": np.__version__, "yt": yt.__version__},
        "maps": maps,
    }
    (out / "colormaps.json").write_text(json.dumps(meta))


if __name__ == "__main__":
    main()
