"""Ctrl-C during a render raises KeyboardInterrupt within a second, and the
process (its scene, its data) stays usable: the frame runs with the GIL
released while Python's signal handlers keep running."""

import os
import signal
import subprocess
import sys
import time

from conftest import shared

SCRIPT = r"""
import signal, sys, time, numpy as np, brickcast
# Python's own Ctrl-C handler, as at an interactive prompt (a shell starts
# background jobs with SIGINT ignored, and Python then keeps it ignored).
signal.signal(signal.SIGINT, signal.default_int_handler)
ds = brickcast.load(sys.argv[1])
sc = ds.scene(["density"])
small = brickcast.View(resolution=(64, 64))
before = sc.render(small, sub_samples=8)
for what in ("render", "project"):
    print(what, flush=True)
    try:
        # Several seconds of work (2048^2 rays, 64 samples a cell).
        big = brickcast.View(resolution=(2048, 2048))
        if what == "render":
            sc.render(big, sub_samples=64)
        else:
            sc.project(big, "density", interpolate=64)
        print("finished", flush=True)
    except KeyboardInterrupt:
        print(f"interrupted {time.monotonic():.6f}", flush=True)
    line = sys.stdin.readline()  # the test's go-ahead
# Still usable: the same image as before, nothing read again.
after = sc.render(small, sub_samples=8)
assert np.array_equal(before, after) and after.telemetry["bytes_read"] == 0
print("usable", flush=True)
"""


def test_ctrl_c_interrupts_a_render_and_a_projection_within_a_second(tmp_path):
    data = shared("reference/data/u128.h5")
    script = tmp_path / "slow.py"
    script.write_text(SCRIPT)
    p = subprocess.Popen(
        [sys.executable, str(script), str(data)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        for what in ("render", "project"):
            assert p.stdout.readline().strip() == what
            time.sleep(1.0)  # well into the frame
            sent = time.monotonic()
            p.send_signal(signal.SIGINT)
            line = p.stdout.readline().split()
            assert line and line[0] == "interrupted", f"{what}: {line} {p.stderr.read() if p.poll() is not None else ''}"
            delay = float(line[1]) - sent
            assert delay < 1.0, f"{what}: KeyboardInterrupt {delay:.2f} s after SIGINT"
            p.stdin.write("go\n")
            p.stdin.flush()
        assert p.stdout.readline().strip() == "usable"
        assert p.wait(timeout=60) == 0, p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()
