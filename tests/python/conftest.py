"""pytest set-up: where the shared data and the committed references are.

Tests that need ``../shared`` skip when it is missing, and fail instead
under ``BRICKCAST_REQUIRE_SHARED=1`` (as ``.ci/run`` sets), like the Rust
suite. Each skip is appended to ``BRICKCAST_SKIP_LOG`` (jobs/test.sh
prints them in its summary line).
"""

import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
SHARED = pathlib.Path(os.environ.get("BRICKCAST_SHARED", ROOT.parent / "shared"))
REFERENCE = ROOT / "tests" / "reference"


def shared(rel):
    """A file of ../shared, or skip (fail under BRICKCAST_REQUIRE_SHARED=1)."""
    p = SHARED / rel
    if p.exists():
        return p
    msg = f"{p} not found"
    if os.environ.get("BRICKCAST_REQUIRE_SHARED") == "1":
        pytest.fail(msg + " (BRICKCAST_REQUIRE_SHARED=1)")
    log = os.environ.get("BRICKCAST_SKIP_LOG")
    if log:
        with open(log, "a") as f:
            f.write(f"python::{os.environ.get('PYTEST_CURRENT_TEST', '?').split(' ')[0]}\t{msg}\n")
    pytest.skip(msg)


@pytest.fixture
def enzo():
    return shared("data/enzo_tiny_cosmology_DD0018/DD0018/DD0018")


CLI = ROOT / "target" / "release" / "brickcast"


def cli(*args):
    """Run ``brickcast ARGS...`` (the release binary jobs/test.sh builds
    first); fail on a non-zero exit, with its stderr."""
    import subprocess

    if not CLI.exists():
        pytest.fail(f"{CLI} not built (jobs/test.sh builds it first)")
    r = subprocess.run([str(CLI), *map(str, args)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return r
