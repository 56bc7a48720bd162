"""An uncaught exception on one MPI rank ends the whole job.

Under MPI the other ranks may be waiting for the failing one in a
collective (a render's compositing, a scene's decomposition), and the
failing rank's own exit waits in ``MPI_Finalize`` for them: without help
the job hangs until the scheduler kills it. :func:`install` wraps
``sys.excepthook`` so that an uncaught exception on a rank of a world of
more than one prints its traceback with every line prefixed ``[rank R]``
(through the previous hook, so a custom hook still runs) and then calls
``MPI_Abort`` on the world, which ends every rank; ``mpirun`` then exits
non-zero. This is what ``python -m mpi4py script.py`` does for the same
case (with the same statuses: 130 for ``KeyboardInterrupt``, 1 otherwise);
its runner re-raises the exception, so under it this hook aborts first.

Nothing here initialises MPI: whether MPI is running is asked of the MPI
library itself (``MPI_Initialized``, callable at any time), so a rank that
fails before anything initialised MPI just exits with status 1 (and
``mpirun`` ends the job, as for any rank exiting non-zero). In one process,
or in a world of one, the previous hook runs alone, unchanged.

What this does not cover, because ``sys.excepthook`` never sees it:
``sys.exit()`` (any status) and reaching the script's end are normal exits,
and a rank leaving while the others wait for it in a collective leaves them
waiting; use :func:`abort` (``brickcast.abort``) to end the whole job from
one rank. Exceptions in other threads (``threading.excepthook``) and at an
interactive prompt do not end the process, so they end nothing here either.
"""

import ctypes
import os
import signal
import sys

from . import _brickcast

#: Set by the launchers the extension recognises (``MpiComm::launched_by_mpi``).
_LAUNCHER = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMI_RANK", "PMIX_RANK", "MPI_LOCALNRANKS")
#: The world's size and this rank, as launchers set them (for the prefix
#: when MPI is not running yet).
_LAUNCHER_SIZE = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE")
_LAUNCHER_RANK = ("OMPI_COMM_WORLD_RANK", "PMI_RANK", "PMIX_RANK")

_previous = None


def launched():
    """Whether an MPI launcher started this process (``BRICKCAST_MPI=0``/``1``
    overrides, as for the extension)."""
    forced = os.environ.get("BRICKCAST_MPI")
    if forced is not None:
        return forced != "0"
    return any(k in os.environ for k in _LAUNCHER)


def mpi_running():
    """Whether MPI is initialised and not finalised in this process, by
    whoever (brickcast or mpi4py). Never initialises it."""
    try:
        lib = ctypes.CDLL(None)  # the process's global symbols: _preload put libmpi there
        initialized, finalized = ctypes.c_int(0), ctypes.c_int(0)
        lib.MPI_Initialized(ctypes.byref(initialized))
        lib.MPI_Finalized(ctypes.byref(finalized))
    except (OSError, AttributeError):  # no MPI library loaded
        return False
    return bool(initialized.value) and not finalized.value


def _env_int(names, default):
    for k in names:
        try:
            return int(os.environ[k])
        except (KeyError, ValueError):
            continue
    return default


def _world():
    """``(rank, size, abort)``: this process's place in the world and how to
    end the world now (None when MPI is not running), initialising nothing."""
    if mpi_running():
        try:
            # MPI is up, so this only reads (or adopts) the communicator.
            return _brickcast.rank(), _brickcast.size(), _brickcast.abort
        except Exception:  # e.g. brickcast refused an adopted MPI's thread level
            pass
        mpi = sys.modules.get("mpi4py.MPI")
        if mpi is not None:
            w = mpi.COMM_WORLD
            return w.Get_rank(), w.Get_size(), w.Abort
        # Without a communicator, exiting without MPI_Finalize still makes
        # the launcher end the job.
        abort = _brickcast.abort
    else:
        abort = None
    return _env_int(_LAUNCHER_RANK, 0), _env_int(_LAUNCHER_SIZE, 1), abort


class _Prefixed:
    """A text stream that writes each line to ``stream`` after ``prefix``."""

    def __init__(self, stream, prefix):
        self._stream, self._prefix, self._pending = stream, prefix, ""

    def write(self, text):
        lines = (self._pending + text).split("\n")
        self._pending = lines.pop()
        for line in lines:
            self._stream.write(f"{self._prefix}{line}\n")
        return len(text)

    def flush(self):
        if self._pending:
            self._stream.write(self._prefix + self._pending)
            self._pending = ""
        self._stream.flush()

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _flush():
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:
            pass


def abort(status=1):
    """End the whole MPI job now with exit status ``status``: Python's output
    is flushed, then ``MPI_Abort`` ends every rank (``atexit`` handlers do
    not run). Without MPI, ends this process the same way. For a rank that
    must stop while the others may be waiting for it; ``sys.exit`` there
    would leave them waiting."""
    _flush()
    _, _, end = _world()
    (end or _brickcast.abort)(int(status))


def _excepthook(etype, value, tb):
    rank, size, end = _world()
    if size < 2 or hasattr(sys, "ps1"):
        _previous(etype, value, tb)
        return
    status = 128 + signal.SIGINT if issubclass(etype, KeyboardInterrupt) else 1  # as mpi4py's runner
    try:
        stderr = sys.stderr
        sys.stderr = _Prefixed(stderr, f"[rank {rank}] ")
        try:
            _previous(etype, value, tb)
            if end is not None:
                what = f"uncaught {etype.__name__} on rank {rank} of {size}"
                print(f"{what}: ending the MPI job (MPI_Abort)", file=sys.stderr)
        finally:
            sys.stderr.flush()
            sys.stderr = stderr
    finally:
        if end is not None:
            _flush()
            end(status)


def install():
    """Wrap ``sys.excepthook`` (once); see the module's doc."""
    global _previous
    if _previous is None:
        _previous = sys.excepthook
        sys.excepthook = _excepthook
