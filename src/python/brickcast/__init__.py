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
"""

import atexit as _atexit

from . import _preload  # noqa: F401  (MPI's symbols before the extension)
from . import _brickcast
from ._brickcast import MultiVariate, colormap, colormap_names
from .cameras import FisheyeCamera, PerspectiveCamera, SphericalCamera, StereoPairCamera, StereoSphericalCamera
from .errors import Error, FileError, InputError, RenderError
from .native import Image, Projection, Scene, View
from .projection import off_axis_projection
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
    "MultiVariate",
    "MultiVariateTransferFunction",
    "PerspectiveCamera",
    "PlanckTransferFunction",
    "Projection",
    "ProjectionTransferFunction",
    "Quantity",
    "RenderError",
    "Scene",
    "SphericalCamera",
    "StereoPairCamera",
    "StereoSphericalCamera",
    "TransferFunction",
    "TransferFunctionHelper",
    "View",
    "colormap",
    "colormap_names",
    "load",
    "off_axis_projection",
    "rank",
    "size",
]
