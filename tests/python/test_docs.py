"""Every Python example of docs/python.md (and of README.md) runs as written.

Each ```python block runs in a fresh interpreter (this test's Python, the
venv's) with a timeout, in a scratch directory laid out like the
repository's neighbourhood: ``work/`` is the current directory, and
``../shared`` resolves to the shared data (a symlink to conftest.SHARED), so
a block's paths read as they would from the repository root. ``work/``
also links the repository's ``docs``, ``tests``, ``bench`` and ``jobs``.
A block that fails names its file, line and first line of code.

A block that must not run is fenced ```sh (commands), or marked by the HTML
comment ``<!-- not run: REASON -->`` on the line before its fence; the
marked ones are counted and listed in one summary line. Blocks that use
``../shared`` skip without it (fail under BRICKCAST_REQUIRE_SHARED=1), and
blocks that import yt skip without yt, as test_from_yt.py does.
"""

import importlib.util
import os
import re
import subprocess
import sys

import pytest

from conftest import ROOT, SHARED, shared

DOCS = [ROOT / "docs" / "python.md", ROOT / "README.md"]
TIMEOUT = 300  # seconds per block; the slowest takes a few
NOT_RUN = re.compile(r"^<!--\s*not run:\s*(?P<reason>.+?)\s*-->\s*$")
FENCE = re.compile(r"^```(?P<lang>[\w+-]*)\s*$")


def blocks(path):
    """``(line, code, not_run_reason)`` of each ```python block of ``path``
    (``line``: the fence's line number, 1-based)."""
    out = []
    lines = path.read_text().splitlines()
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m or not m.group("lang"):
            i += 1
            continue
        start, lang = i, m.group("lang")
        i += 1
        body = []
        while i < len(lines) and lines[i].rstrip() != "```":
            body.append(lines[i])
            i += 1
        if i == len(lines):
            raise AssertionError(f"{path.name}:{start + 1}: the ```{lang} block is never closed")
        i += 1
        if lang != "python":
            continue
        prev = next((lines[k] for k in range(start - 1, -1, -1) if lines[k].strip()), "")
        mark = NOT_RUN.match(prev.strip())
        out.append((start + 1, "\n".join(body) + "\n", mark.group("reason") if mark else None))
    return out


ALL = [(p, line, code, reason) for p in DOCS for line, code, reason in blocks(p)]
RUN = [b for b in ALL if b[3] is None]


def first_line(code):
    return next((l.strip() for l in code.splitlines() if l.strip() and not l.strip().startswith("#")), "")


def block_id(b):
    return f"{b[0].name}:{b[1]}"


def scratch(tmp_path):
    """``tmp/work`` (the block's cwd) beside ``tmp/shared`` -> the shared
    data, with the repository's folders linked into ``work``."""
    work = tmp_path / "work"
    work.mkdir()
    if SHARED.exists():
        (tmp_path / "shared").symlink_to(SHARED.resolve(), target_is_directory=True)
    for name in ("docs", "tests", "bench", "jobs"):
        if (ROOT / name).exists():
            (work / name).symlink_to(ROOT / name, target_is_directory=True)
    return work


def needs_yt(code):
    return re.search(r"^\s*(import yt\b|from yt\b)", code, re.M) is not None


@pytest.mark.parametrize("block", RUN, ids=block_id)
def test_the_docs_python_examples_run(block, tmp_path):
    path, line, code, _ = block
    where = f"{path.relative_to(ROOT)} line {line} (`{first_line(code)}`)"
    if "../shared" in code:
        shared(".")  # skip, or fail under BRICKCAST_REQUIRE_SHARED=1
    if needs_yt(code) and importlib.util.find_spec("yt") is None:
        if os.environ.get("BRICKCAST_REQUIRE_SHARED") == "1":
            pytest.fail(f"{where}: yt is not installed (jobs/py-venv.sh installs it)")
        pytest.skip(f"{where}: yt is not installed")
    work = scratch(tmp_path)
    script = tmp_path / "block.py"
    script.write_text(code)
    # One process, whatever launched the tests: a block never joins an MPI job.
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMI_", "PMIX_", "MPI_LOCALNRANKS"))}
    env["BRICKCAST_MPI"] = "0"
    try:
        res = subprocess.run([sys.executable, str(script)], cwd=work, env=env, capture_output=True, text=True,
                             timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{where}: still running after {TIMEOUT} s")
    if res.returncode != 0:
        tail = "\n".join(res.stderr.strip().splitlines()[-15:])
        pytest.fail(f"{where}: exit status {res.returncode}\n{tail}", pytrace=False)


def test_the_docs_have_examples_and_say_why_others_do_not_run(capsys):
    """The blocks are found (a broken fence would hide them all), and every
    block not run is listed with its reason in one line."""
    assert len(RUN) >= 8, f"only {len(RUN)} runnable python blocks found in {[p.name for p in DOCS]}"
    skipped = [b for b in ALL if b[3] is not None]
    for b in skipped:
        assert b[3].strip(), f"{block_id(b)}: a not-run mark needs a reason"
    with capsys.disabled():
        listed = "; ".join(f"{block_id(b)} ({b[3]})" for b in skipped) or "none"
        print(f"\ndocs: {len(RUN)} python blocks to run, {len(skipped)} marked not run: {listed}")
