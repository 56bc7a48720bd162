"""yt's default end-to-end volume render of a brickcast-gen dataset, timed.

Usage: python yt_e2e.py FILE.h5 uniform|amr RESOLUTION
Prints one JSON line: read (h5py), load (yt stream frontend and index),
render (create_scene + render with yt's defaults), total, in seconds.
The peer of `brickcast render FILE.h5:/density` (uniform) or `FILE.h5`
(the 3-level grid-patch file) at the same resolution; see jobs/bench-e2e.sh.
"""
import json
import sys
import time

import h5py
import numpy as np
import yt

yt.set_log_level(40)


def main():
    path, kind, res = sys.argv[1], sys.argv[2], int(sys.argv[3])
    t0 = time.perf_counter()
    bbox = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]])
    with h5py.File(path, "r") as f:
        if kind == "uniform":
            arr = np.ascontiguousarray(f["density"][...].T)
            t1 = time.perf_counter()
            ds = yt.load_uniform_grid({"density": (arr, "g/cm**3")}, arr.shape, bbox=bbox, nprocs=1)
        else:
            grids = []
            for name in sorted(f["grids"]):
                g = f["grids"][name]
                a = np.ascontiguousarray(g["density"][...].T)
                grids.append(
                    dict(
                        left_edge=g.attrs["left_edge"],
                        right_edge=g.attrs["right_edge"],
                        level=int(g.attrs["level"]),
                        dimensions=a.shape,
                        density=(a, "g/cm**3"),
                    )
                )
            root = tuple(int(x) for x in f.attrs["domain_dimensions"])
            t1 = time.perf_counter()
            ds = yt.load_amr_grids(grids, root, bbox=bbox, refine_by=2)
    ds.index
    t2 = time.perf_counter()
    sc = yt.create_scene(ds, ("stream", "density"))
    sc.camera.resolution = (res, res)
    sc.render()
    t3 = time.perf_counter()
    print(json.dumps({"read": t1 - t0, "load": t2 - t1, "render": t3 - t2, "total": t3 - t0}))


if __name__ == "__main__":
    main()
