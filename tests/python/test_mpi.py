"""MPI from Python: ``mpirun -np P python script.py`` decomposes, reads
rank-locally and composites as the CLI does. Rank 0 gets the image, the
other ranks None; P = 1, 2 and 3 give the same image, and the two-field
case (yt #4871) and saving on rank 0 only (yt #2620) are covered."""

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import shared

SCRIPT = r"""
import sys, numpy as np
import brickcast as yt
path, out, mpi4py_first = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
if mpi4py_first:
    from mpi4py import MPI  # noqa: F401  (brickcast then adopts its world)
ds = yt.load(path)
mi, ma = ds.all_data().quantities.extrema("density")
tf = yt.ColorTransferFunction((np.log10(mi), np.log10(ma)))
tf.add_layers(8, 0.02, colormap="viridis")
cam = ds.camera((ds.domain_left_edge + ds.domain_right_edge) / 2, [1.0, 0.7, 0.4], 0.9, 48, tf,
                fields=["density"], log_fields=[True])
im = cam.snapshot(out + ".png" if yt.rank() == 0 else None)
# A second field after the first (yt #4871 drew half of it under MPI).
t2 = yt.ColorTransferFunction((0.0, 8.0))
t2.add_layers(6, 0.05, colormap="plasma")
cam2 = ds.camera((ds.domain_left_edge + ds.domain_right_edge) / 2, [1.0, 0.7, 0.4], 0.9, 48, t2,
                 fields=["temperature"], log_fields=[True])
im2 = cam2.snapshot()
r, p = yt.rank(), yt.size()
if r == 0:
    np.save(out + ".npy", np.stack([np.asarray(im), np.asarray(im2)]))
else:
    assert im is None and im2 is None, "only rank 0 holds the image"
print(f"rank {r} of {p} done", flush=True)
"""


def mpirun():
    exe = shutil.which("mpirun")
    if exe is None:
        pytest.fail("mpirun not found (jobs/ensure-deps.sh installs openmpi-bin)")
    return [exe, "--oversubscribe", "--allow-run-as-root", "--mca", "btl", "self,vader,tcp"]


def run(tmp_path, p, dataset, mpi4py_first=False):
    script = tmp_path / "script.py"
    script.write_text(SCRIPT)
    out = tmp_path / f"p{p}{'m' if mpi4py_first else ''}"
    cmd = [sys.executable, str(script), str(dataset), str(out), "1" if mpi4py_first else "0"]
    if p > 0:
        cmd = mpirun() + ["-np", str(p)] + cmd
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, f"P={p}: {res.stdout}\n{res.stderr}"
    assert res.stdout.count("done") == max(p, 1), res.stdout
    return np.load(str(out) + ".npy"), (out.parent / (out.name + ".png")).exists()


def test_mpirun_python_equals_one_process(tmp_path, enzo):
    one, png = run(tmp_path, 0, enzo)
    assert png and one.shape == (2, 48, 48, 4)
    for k in range(2):
        assert one[k, :, :, :3].max() > 0, f"image {k} is black"
        # The whole domain appears (yt #2622 showed one rank's part only).
        lit = (one[k, :, :, :3].sum(axis=2) > 0).mean()
        assert lit > 0.5, f"image {k}: only {lit:.2f} of the pixels lit"
    for p in (1, 2, 3):
        got, png = run(tmp_path, p, enzo)
        assert png, f"P={p}: rank 0 wrote no PNG"
        for k in range(2):
            peak = one[k, :, :, :3].max()
            err = np.abs(got[k] - one[k]).max() / peak
            # Compositing in another order rounds differently (float32).
            assert err < 1e-6, f"P={p}, image {k}: {err:.2e} of the peak"


def test_mpi4py_first_is_adopted(tmp_path, enzo):
    pytest.importorskip("mpi4py")
    one, _ = run(tmp_path, 0, enzo)
    got, _ = run(tmp_path, 2, enzo, mpi4py_first=True)
    assert np.abs(got - one).max() / one[..., :3].max() < 1e-6
