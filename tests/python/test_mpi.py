"""MPI from Python: ``mpirun -np P python script.py`` decomposes, reads
rank-locally and composites as the CLI does. Rank 0 gets the image, the
other ranks None; P = 1, 2 and 3 give the same image, and the two-field
case (yt #4871) and saving on rank 0 only (yt #2620) are covered. The
native API under mpirun gives the CLI's image, also at an odd P (libyt
#36). A rank that fails ends the whole job with a non-zero status instead
of leaving the others waiting (each such run has a short timeout: a hang
fails the test instead of stalling the suite)."""

import os
import re
import shutil
import signal
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, shared  # noqa: F401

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


def launch(cmd, p, timeout):
    """Run ``cmd`` under ``mpirun -np p`` (p = 0: on its own) and return the
    finished process; a run still going after ``timeout`` seconds is killed
    with its ranks (a new session, so nothing is left spinning) and fails."""
    if p > 0:
        cmd = mpirun() + ["-np", str(p)] + cmd
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        for sig in (signal.SIGTERM, signal.SIGKILL):  # mpirun takes its ranks down on SIGTERM
            try:
                os.killpg(proc.pid, sig)
                out, err = proc.communicate(timeout=10)
                break
            except (ProcessLookupError, subprocess.TimeoutExpired):
                continue
        pytest.fail(f"P={p}: still running after {timeout} s (hung)\n{out}\n{err}")
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def run(tmp_path, p, dataset, mpi4py_first=False):
    script = tmp_path / "script.py"
    script.write_text(SCRIPT)
    out = tmp_path / f"p{p}{'m' if mpi4py_first else ''}"
    cmd = [sys.executable, str(script), str(dataset), str(out), "1" if mpi4py_first else "0"]
    res = launch(cmd, p, timeout=300)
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


# One view, spelled both ways: the native View's keywords are the CLI's
# camera flags (a non-square image and width catch a swapped axis).
NATIVE = r"""
import sys, numpy as np
import brickcast
path, out = sys.argv[1], sys.argv[2]
ds = brickcast.load(path)
sc = ds.scene(["Density"], log_fields=[True])
view = brickcast.View(center=(0.45, 0.5, 0.55), normal=(1.0, 0.7, 0.4), north=(0.0, 1.0, 0.0),
                      width=(0.9, 0.75), resolution=(48, 40))
img = sc.render(view, "layers n=8 cmap=viridis", bounds=(-1.0, 2.0))
if brickcast.rank() == 0:
    np.save(out, np.asarray(img))
else:
    assert img is None
print(f"rank {brickcast.rank()} of {brickcast.size()} done", flush=True)
"""
CLI_VIEW = ["--center", "0.45,0.5,0.55", "--normal", "1,0.7,0.4", "--north", "0,1,0",
            "--width", "0.9,0.75", "--resolution", "48x40"]
CLI = ROOT / "target" / "release" / "brickcast"


def test_native_api_under_mpirun_equals_the_cli(tmp_path, enzo):
    """``Scene.render`` under ``mpirun -np P`` for P = 1, 2 and 3 gives
    ``mpirun -np 2 brickcast render``'s image for the same view, transfer
    function and bounds, to 1e-6 of the peak. P = 3 is there for libyt #36
    (in-situ volume rendering worked only with an even number of ranks)."""
    if not CLI.exists():
        pytest.fail(f"{CLI} not built (cargo build --release)")
    ref = tmp_path / "cli.npy"
    res = launch([str(CLI), "render", str(enzo), "--field", "Density", "--log", "--bounds", "-1,2",
                  "--tf", "layers n=8 cmap=viridis", *CLI_VIEW, "--raw", str(ref), "-q"], 2, timeout=120)
    assert res.returncode == 0, f"CLI: {res.stdout}\n{res.stderr}"
    cli = np.load(ref)
    assert cli.shape == (40, 48, 4) and cli.dtype == np.float32
    peak = cli[..., :3].max()
    assert peak > 0 and (cli[..., :3].sum(axis=2) > 0).mean() > 0.5, "the CLI's image is (nearly) black"
    script = tmp_path / "native.py"
    script.write_text(NATIVE)
    for p in (1, 2, 3):
        out = tmp_path / f"native{p}.npy"
        res = launch([sys.executable, str(script), str(enzo), str(out)], p, timeout=120)
        assert res.returncode == 0, f"P={p}: {res.stdout}\n{res.stderr}"
        assert res.stdout.count("done") == p, res.stdout
        got = np.load(out)
        assert got.shape == cli.shape, f"P={p}: {got.shape} against the CLI's {cli.shape}"
        err = np.abs(got - cli).max() / peak
        # Compositing in another order rounds differently (float32).
        assert err < 1e-6, f"P={p}: {err:.2e} of the peak from the CLI's image"


FROM_YT = r"""
import sys, numpy as np
import yt
import brickcast
yt.set_log_level(40)
path, out = sys.argv[1], sys.argv[2]
b = brickcast.from_yt(yt.load(path), fields=[("enzo", "Density")])
sc = b.scene([("enzo", "Density")], log_fields=[True])
img = sc.render(brickcast.View(normal=(1.0, 0.7, 0.4), resolution=(40, 32), width=0.9),
                "layers n=6 cmap=viridis", bounds=(-1.0, 2.0))
read = sc.telemetry()["bytes_read"]
total = sum(np.prod(g.ActiveDimensions) for g in b.yt_ds.index.grids) * 8
print(f"rank {brickcast.rank()} read {read} of {total}", flush=True)
if brickcast.rank() == 0:
    np.save(out, np.asarray(img))
"""


def test_from_yt_under_mpirun_reads_each_ranks_grids_and_equals_one_process(tmp_path, enzo):
    """from_yt under ``mpirun -np 2``: every rank yt.loads the dataset,
    reads through yt only the grids of its own bricks (less than the
    whole), and the image is one process's."""
    pytest.importorskip("yt")
    script = tmp_path / "fromyt.py"
    script.write_text(FROM_YT)
    imgs = {}
    for p in (0, 2):
        out = tmp_path / f"fy{p}.npy"
        res = launch([sys.executable, str(script), str(enzo), str(out)], p, timeout=300)
        assert res.returncode == 0, f"P={p}: {res.stdout}\n{res.stderr}"
        reads = [tuple(map(int, m)) for m in re.findall(r"read (\d+) of (\d+)", res.stdout)]
        assert len(reads) == max(p, 1), res.stdout
        if p == 2:
            for read, total in reads:
                assert 0 < read < total, f"a rank read {read} of {total} bytes: not its own part"
        imgs[p] = np.load(out)
    peak = imgs[0][..., :3].max()
    assert peak > 0
    assert np.abs(imgs[2] - imgs[0]).max() / peak < 1e-6


# Rank 1 fails after MPI is up and a render has used every rank; the
# others go on into a render that needs it.
FAILING_RANK = r"""
import sys
if sys.argv[3] == "1":
    from mpi4py import MPI  # noqa: F401  (brickcast then adopts its world)
import brickcast
ds = brickcast.load(sys.argv[1])
sc = ds.scene(["Density"], log_fields=[True])
view = brickcast.View(normal=(1.0, 0.7, 0.4), resolution=(48, 48), width=0.9)
sc.render(view, "layers n=8 cmap=viridis", bounds=(-1.0, 2.0))
if brickcast.rank() == 1:
    print("rank 1 fails", flush=True)
    if sys.argv[2] == "raise":
        raise ZeroDivisionError("rank 1 fails on purpose")
    brickcast.abort(3)
sc.render(view, "layers n=8 cmap=viridis", bounds=(-1.0, 2.0))
print(f"rank {brickcast.rank()} rendered twice", flush=True)
"""

# How long a job that ends in a failure may take: it ends in about a
# second; without the hook it would wait forever.
FAIL_TIMEOUT = 30


@pytest.mark.parametrize("how, mpi4py_first", [("raise", False), ("raise", True), ("abort", False)])
def test_one_failing_rank_ends_the_job(tmp_path, enzo, how, mpi4py_first):
    """An uncaught exception on rank 1 of 3 (also with mpi4py's MPI), or
    ``brickcast.abort(3)`` there, ends every rank: mpirun returns non-zero
    within the timeout, and the traceback is on stderr, prefixed with the
    rank. Before, rank 1 waited in MPI_Finalize and the others in the
    compositing for it."""
    if mpi4py_first:
        pytest.importorskip("mpi4py")
    script = tmp_path / "fail.py"
    script.write_text(FAILING_RANK)
    res = launch([sys.executable, str(script), str(enzo), how, "1" if mpi4py_first else "0"], 3, FAIL_TIMEOUT)
    assert "rank 1 fails" in res.stdout, f"{res.stdout}\n{res.stderr}"
    assert "rendered twice" not in res.stdout, res.stdout
    if how == "raise":
        assert res.returncode == 1, f"status {res.returncode}\n{res.stderr}"
        assert "[rank 1] Traceback (most recent call last):" in res.stderr, res.stderr
        assert "[rank 1] ZeroDivisionError: rank 1 fails on purpose" in res.stderr, res.stderr
        assert "uncaught ZeroDivisionError on rank 1 of 3: ending the MPI job" in res.stderr, res.stderr
        assert "[rank 0]" not in res.stderr and "[rank 2]" not in res.stderr, res.stderr
    else:
        assert res.returncode == 3, f"status {res.returncode}\n{res.stderr}"


BAD_FIELD = r"""
import sys
import brickcast
ds = brickcast.load(sys.argv[1])
sc = ds.scene(["Density"], log_fields=[True])
view = brickcast.View(normal=(1.0, 0.7, 0.4), resolution=(48, 48), width=0.9)
r = brickcast.rank()
try:
    sc.render(view, "layers n=8 cmap=viridis", field="Nope", bounds=(-1.0, 2.0))
except brickcast.InputError as e:
    error = e
    lines = len(str(e).splitlines())
    print(f"rank {r} raised {type(e).__name__} in {lines} line(s): {e}", flush=True)
sc.extrema("Density")  # a collective: every rank has printed before any ends the job
raise error
"""


def test_a_collective_error_is_raised_on_every_rank_and_ends_the_job(tmp_path, enzo):
    """A bad field name is seen by all three ranks alike: each raises
    ``brickcast.InputError`` with the CLI's one-line message, and raised
    on (uncaught) it ends the job non-zero, with no rank left waiting."""
    script = tmp_path / "bad.py"
    script.write_text(BAD_FIELD)
    res = launch([sys.executable, str(script), str(enzo)], 3, FAIL_TIMEOUT)
    assert res.returncode == 1, f"status {res.returncode}\n{res.stdout}\n{res.stderr}"
    for r in range(3):
        assert re.search(rf"rank {r} raised InputError in 1 line\(s\): unknown field 'Nope' in ", res.stdout), \
            res.stdout
    assert re.search(r"\[rank \d\] brickcast\.errors\.InputError: unknown field 'Nope'", res.stderr), res.stderr


def test_one_process_keeps_the_interpreters_traceback(tmp_path):
    """Without a launcher, and in a world of one, brickcast leaves an
    uncaught exception to Python: no hook outside MPI, no prefix, no abort
    (the status is Python's 1)."""
    code = ("import sys, brickcast; brickcast.size()\n"
            "print('hooked' if sys.excepthook is not sys.__excepthook__ else 'plain', flush=True)\n"
            "raise ZeroDivisionError('on purpose')")
    alone = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMI", "PMIX_", "BRICKCAST_MPI"))}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=alone)
    assert (res.returncode, res.stdout) == (1, "plain\n"), f"{res.stdout}\n{res.stderr}"
    assert res.stderr.startswith("Traceback") and "ZeroDivisionError: on purpose" in res.stderr, res.stderr
    res = launch([sys.executable, "-c", code], 1, FAIL_TIMEOUT)
    assert res.returncode == 1 and "hooked" in res.stdout, f"{res.stdout}\n{res.stderr}"
    assert "\nZeroDivisionError: on purpose" in res.stderr and "[rank" not in res.stderr, res.stderr
    assert "MPI_ABORT" not in res.stderr, res.stderr
