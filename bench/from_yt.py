"""brickcast.from_yt against yt's own renderer, on the same loaded dataset.

Usage: target/pyvenv/bin/python bench/from_yt.py [DATASET] [N] [ROUNDS]
(default: ../shared's Enzo DD0018, 512, 3). One yt.load; then, interleaved
ROUNDS times, the seed tutorial's render (old Camera, 10 RdBu_r layers,
W = 0.3 unitary, N x N, 5 samples per cell, no ghost zones):
  * yt: old_camera.Camera(...).snapshot() (yt's tree built each time, as
    a script does), with num_threads=0 (OpenMP's all) and 1;
  * brickcast end to end: from_yt(ds) + ds.camera(...).snapshot() (the
    hierarchy taken from yt's index, the cells read through yt, the bricks
    built, the frame rendered), with rayon's default threads;
  * brickcast again: a second snapshot of the same camera (prepared).
Prints each time (wall seconds, the minimum over rounds), the images'
agreement, the ratios, the CPU and its SIMD, as one JSON line.
"""

import json
import os
import platform
import sys
import time

import numpy as np
import yt
from yt.visualization.volume_rendering import old_camera

import brickcast

yt.set_log_level(40)


def cpu():
    name, flags = platform.processor(), ""
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name") and not name.strip():
                name = line.split(":", 1)[1].strip()
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
            if line.startswith("flags"):
                flags = line
                break
    simd = "AVX-512" if " avx512f" in flags else "AVX2" if " avx2" in flags else "SSE"
    return name, simd, os.cpu_count()


def tf_for(mi, ma, module):
    tf = module.ColorTransferFunction((np.log10(mi), np.log10(ma)))
    tf.add_layers(10, 0.01, colormap="RdBu_r")
    return tf


def main():
    path = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
        os.path.dirname(__file__), "..", "..", "shared", "data", "enzo_tiny_cosmology_DD0018", "DD0018", "DD0018"
    )
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 512
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    ds = yt.load(path)
    mi, ma = ds.all_data().quantities.extrema("density")
    c = (ds.domain_right_edge + ds.domain_left_edge) / 2.0
    L = np.array([1.0, 1.0, 1.0])
    times = {"yt_all_threads": [], "yt_1_thread": [], "brickcast_end_to_end": [], "brickcast_prepared": []}
    images = {}
    for _ in range(rounds):
        for threads, key in ((0, "yt_all_threads"), (1, "yt_1_thread")):
            t = time.perf_counter()
            cam = old_camera.Camera(c, L, ds.quan(0.3, "unitary"), n, tf_for(mi, ma, yt), ds=ds,
                                    fields=["density"], log_fields=[True])
            images["yt"] = cam.snapshot(num_threads=threads)
            times[key].append(time.perf_counter() - t)
        t = time.perf_counter()
        b = brickcast.from_yt(ds, fields=[("gas", "density")])
        bmi, bma = b.all_data().quantities.extrema(("gas", "density"))
        bcam = b.camera(np.asarray(c.to("code_length").d), L, b.quan(0.3, "unitary"), n, tf_for(bmi, bma, brickcast),
                        fields=[("gas", "density")], log_fields=[True])
        images["brickcast"] = bcam.snapshot()
        times["brickcast_end_to_end"].append(time.perf_counter() - t)
        t = time.perf_counter()
        bcam.snapshot()
        times["brickcast_prepared"].append(time.perf_counter() - t)
    best = {k: min(v) for k, v in times.items()}
    y, bc = np.asarray(images["yt"]), np.asarray(images["brickcast"])
    err = float(max(np.abs(bc[..., k] - y[..., k]).max() / y[..., k].max() for k in range(3)))
    name, simd, ncpu = cpu()
    out = {
        "dataset": os.path.normpath(path),
        "resolution": n,
        "rounds": rounds,
        "cpu": name,
        "simd": simd,
        "cores": ncpu,
        "seconds_min": best,
        "seconds_all": times,
        "max_error_per_channel_peak": err,
        "ratio_end_to_end_vs_yt_all_threads": best["yt_all_threads"] / best["brickcast_end_to_end"],
        "ratio_end_to_end_vs_yt_1_thread": best["yt_1_thread"] / best["brickcast_end_to_end"],
        "ratio_prepared_vs_yt_all_threads": best["yt_all_threads"] / best["brickcast_prepared"],
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
