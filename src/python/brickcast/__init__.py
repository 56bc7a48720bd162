"""brickcast: an MPI-first volume renderer for adaptive-mesh-refinement data.

Two APIs over one library:

* **yt's seed API** (``brickcast.load``, ``ColorTransferFunction``,
  ``ds.camera(...)``, ``cam.snapshot()``, ...), with yt's semantics, so a
  yt volume-rendering script runs with ``import brickcast as yt``;
* the native API (``brickcast.Scene``): prepare a dataset once, render any
  camera and transfer function from it, reading nothing again.

Under ``mpirun``/``srun`` the module initialises MPI (or uses mpi4py's, if
mpi4py was imported first): every rank reads only its own part of the data,
and rank 0 gets the image (the others get None). See docs/python.md.

When one rank fails under MPI (more than one rank), the whole job ends:
an uncaught exception on any rank prints its traceback, each line
prefixed ``[rank R]``, and then ``MPI_Abort`` ends every rank, so
``mpirun`` exits non-zero instead of the other ranks waiting forever in a
collective (a ``KeyboardInterrupt`` ends it with status 130, otherwise 1).
The hook wraps ``sys.excepthook`` (the previous hook still prints) and is
installed at import when a launcher started the process or MPI is already
running (mpi4py imported first: its MPI is aborted too); import never
initialises MPI. Errors of brickcast's collective calls are raised on
every rank alike, so they end the job the same way unless caught. In one
process, or a world of one, nothing changes. Under ``python -m mpi4py``
the job ends the same way (that runner also aborts).
``sys.exit()`` on one rank is a normal exit: that rank waits in
``MPI_Finalize`` for the others, so if they wait for it in a collective the
job hangs; call :func:`abort` to end the whole job from one rank.
"""

import atexit as _atexit

from . import _preload  # noqa: F401  (MPI's symbols before the extension)
from . import _brickcast, _uncaught
from ._uncaught import abort
from ._brickcast import MultiVariate, colormap, colormap_names
from .cameras import FisheyeCamera, PerspectiveCamera, SphericalCamera, StereoPairCamera, StereoSphericalCamera
from .errors import Error, FileError, InputError, RenderError
from .fromyt import from_yt
from .native import Image, Keyframe, Movie, Projection, Scene, View
from .projection import off_axis_projection
from .scenefile import SceneSettings, dump_scene, read_scene
from .transfer import (
    MultiVariateTransferFunction,
    PlanckTransferFunction,
    ProjectionTransferFunction,
    TransferFunction,
    TransferFunctionHelper,
)
from .ytapi import Camera, ColorTransferFunction, Dataset, ImageArray, Quantity, load

__version__ = _brickcast.__version__

_atexit.register(_brickcast.finalize)
if _uncaught.launched() or _uncaught.mpi_running():
    # Cheap: reads the environment and asks MPI_Initialized; MPI itself
    # starts on first use, as before.
    _uncaught.install()


def rank():
    """This process's MPI rank (0 without MPI)."""
    return _brickcast.rank()


def size():
    """The number of MPI ranks (1 without MPI)."""
    return _brickcast.size()


__all__ = [
    "Camera",
    "ColorTransferFunction",
    "Dataset",
    "Error",
    "FileError",
    "FisheyeCamera",
    "Image",
    "ImageArray",
    "InputError",
    "Keyframe",
    "Movie",
    "MultiVariate",
    "MultiVariateTransferFunction",
    "PerspectiveCamera",
    "PlanckTransferFunction",
    "Projection",
    "ProjectionTransferFunction",
    "Quantity",
    "RenderError",
    "Scene",
    "SceneSettings",
    "SphericalCamera",
    "StereoPairCamera",
    "StereoSphericalCamera",
    "TransferFunction",
    "TransferFunctionHelper",
    "View",
    "abort",
    "colormap",
    "colormap_names",
    "dump_scene",
    "from_yt",
    "load",
    "off_axis_projection",
    "read_scene",
    "rank",
    "size",
]
