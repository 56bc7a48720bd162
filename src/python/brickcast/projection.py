"""yt's ``off_axis_projection``: the exact line integral of a field through
a slab, with yt's arguments, orientation and index order."""

import numpy as np

from .errors import InputError
from .native import View


def _scene(ds, fields):
    """The dataset's scene for projections (seamless bricks; the cells are
    built on first use), kept on the dataset and extended as needed."""
    from .native import Scene

    sc = ds.__dict__.get("_projection_scene")
    if sc is None:
        sc = Scene(ds, fields, [False] * len(fields))
        ds._projection_scene = sc
    return sc


def off_axis_projection(
    data_source,
    center,
    normal_vector,
    width,
    resolution,
    item,
    weight=None,
    volume=None,
    no_ghost=False,
    interpolated=False,
    north_vector=None,
    depth=None,
    num_threads=1,
    method="integrate",
):
    """yt's ``off_axis_projection(ds, center, normal_vector, width,
    resolution, item, weight=None, north_vector=None, depth=None,
    method='integrate')``: ``P[i, j]``, i along east = north x normal, j
    along north, pixel (i, j) at ``center + east (-W/2 + W i/(Nx-1)) +
    north (-W/2 + W j/(Ny-1))``, integrated over ``|(x - center) . normal|
    <= depth/2`` (depth: ``width[2]`` or ``W``). The values are yt's: the
    field in its units times the path length (in cm when the field has
    physical units, in code lengths for the file's own fields), or with a
    ``weight`` the weighted mean. ``method`` ``"integrate"`` or ``"mip"``
    (the maximum). ``no_ghost`` and ``num_threads`` change nothing (the
    integral is exact); ``interpolated=True`` is refused, as in yt. On MPI
    ranks other than 0 the result is None."""
    from .ytapi import Dataset, orientation

    ds = data_source.ds if hasattr(data_source, "ds") and not isinstance(data_source, Dataset) else data_source
    if not isinstance(ds, Dataset):
        raise InputError(f"off_axis_projection: needs a brickcast dataset, not {type(data_source).__name__}")
    if volume is not None:
        raise InputError("off_axis_projection: volume= is not supported by brickcast")
    if interpolated:
        raise InputError("off_axis_projection: interpolated=True is not implemented for grid data (as in yt)")
    if method not in ("integrate", "mip", "max"):
        raise InputError(f"off_axis_projection: unknown method '{method}' (integrate or mip)")
    if method != "integrate" and weight is not None:
        raise InputError("off_axis_projection: a weight needs method='integrate'")
    if not isinstance(resolution, (tuple, list, np.ndarray)):
        resolution = (resolution, resolution)
    nx, ny = (int(r) for r in resolution)
    if nx < 2 or ny < 2:
        raise InputError(f"off_axis_projection: resolution {resolution!r} needs at least 2 pixels a side")
    if isinstance(width, tuple) and len(width) == 2 and isinstance(width[1], str):
        width = ds.quan(width[0], width[1])
    if isinstance(width, (tuple, list, np.ndarray)):
        w = [ds._code_length(x) for x in width]
        wx, wy = w[0], w[1]
        wz = w[2] if len(w) > 2 else w[0]
    else:
        wx = wy = wz = ds._code_length(width)
    if depth is not None:
        wz = ds._code_length(depth)
    east, north, normal = orientation(normal_vector, north_vector)
    name, factor, units = ds._field(item)
    wname = ds._field(weight)[0] if weight is not None else None
    fields = [name] + ([wname] if wname is not None and wname != name else [])
    sc = _scene(ds, fields)
    view = View(
        center=tuple(float(x) for x in np.asarray(center, dtype=np.float64).reshape(3)),
        normal=tuple(normal),
        north=tuple(north),
        width=(wx * nx / (nx - 1), wy * ny / (ny - 1)),
        depth=wz,
        resolution=(nx, ny),
    )
    s = sc.project(view, name, weight=wname, method="max" if method == "mip" else method)
    if s is None:
        return None
    s = np.asarray(s, dtype=np.float64) * factor
    if weight is None and method == "integrate" and units != "code":
        # yt's integral of a physical field is in its units times cm.
        s = s * ds.units.length_in_code(1.0, "cm") ** -1
    # The standard view (rows top down) to yt's P: S[r, c] = P[Nx-1-c, Ny-1-r].
    from .ytapi import ImageArray

    return ImageArray(np.ascontiguousarray(s[::-1, ::-1].T))
