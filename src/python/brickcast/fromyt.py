"""``brickcast.from_yt(ds)``: render any grid dataset yt has loaded with
brickcast's kernels.

The hierarchy comes from ``ds.index.grids`` (levels, edges, cell counts);
the cells are read through yt (``grid[field]``), only for the grids this
rank's bricks need, and only when a scene is prepared. Any field yt can
give a grid works, on-disk or derived, in yt's units. yt is needed only
here (it is an optional dependency).
"""

import numpy as np

from . import _brickcast
from .errors import InputError
from .units import Units


class _YtUnits(Units):
    """Field names as the yt dataset gives them: ``('gas', 'density')`` or
    ``'density'`` is the brickcast field made for it, in yt's units."""

    def __init__(self, names, units, code_length_cm):
        super().__init__([], list(names.values()))
        self.code_length_cm = code_length_cm
        self._names = names
        self._units = units

    def field(self, name):
        key = tuple(name) if isinstance(name, (tuple, list)) else name
        if key in self._names:
            b = self._names[key]
            return b, 1.0, self._units.get(b, "")
        if isinstance(key, tuple) or key not in self._names.values():
            # Not a field given to from_yt: never another field of a
            # similar name (in other units).
            given = ", ".join(repr(k) for k in self._names if isinstance(k, tuple))
            raise InputError(f"field {name!r}: not one of the fields from_yt was given ({given}); pass fields=[...]")
        return key, 1.0, self._units.get(key, "")


def _field_tuples(ds, fields):
    if fields is None:
        # The on-disk grid fields (particle fields have no cells to render).
        out = []
        for f in ds.field_list:
            try:
                if ds._get_field_info(f).sampling_type != "cell":
                    continue
            except Exception:
                continue
            out.append(tuple(f))
        return out
    out = []
    for f in fields:
        try:
            finfo = ds._get_field_info(f)
        except Exception as e:  # yt's own error names the field
            raise InputError(f"from_yt: field {f!r}: {e}") from None
        out.append(tuple(finfo.name))
    return out


def from_yt(ds, fields=None):
    """A brickcast dataset (the API of ``brickcast.load``'s) over the yt
    grid dataset ``ds``: ``fields`` (yt field names; default its on-disk
    ``field_list``) are read through yt, per grid, when a scene needs them.

    Under MPI every rank calls this with its own ``yt.load`` of the same
    data; each rank reads only its own grids."""
    from .ytapi import Dataset

    try:
        grids = list(ds.index.grids)
    except AttributeError:
        raise InputError(f"from_yt: {ds!r} is not a grid dataset (no index.grids)") from None
    if not grids:
        raise InputError(f"from_yt: {ds!r} has no grids")
    tuples = _field_tuples(ds, fields)
    if not tuples:
        raise InputError(f"from_yt: {ds!r} has no fields")
    # Brickcast names: the field's name, or ftype_name where two field
    # types share a name (case-insensitively: brickcast's lookup is).
    lower = [t[1].lower() for t in tuples]
    names, bnames, units = {}, [], {}
    for t in tuples:
        b = t[1] if lower.count(t[1].lower()) == 1 else f"{t[0]}_{t[1]}"
        bnames.append(b)
        names[t] = b
        if lower.count(t[1].lower()) == 1:
            names[t[1]] = b
        try:
            units[b] = str(ds._get_field_info(t).units)
        except Exception:
            units[b] = ""
    by_name = dict(zip(bnames, tuples))

    def code(x):
        return np.asarray(ds.arr(x).to("code_length").d if hasattr(x, "to") else x, dtype=np.float64)

    meta = []
    for g in grids:
        dims = [int(n) for n in np.asarray(g.ActiveDimensions)]
        meta.append((f"{g.id}", int(g.Level), list(code(g.LeftEdge)), list(code(g.RightEdge)), dims))
    refine = int(getattr(ds, "refine_by", 2))
    held = {}

    def reader(key, field, lo, hi):
        g = grids[key]
        if (key, field) not in held:
            # One grid's values kept at a time (its boxes come together).
            for k in list(held):
                grids[k[0]].clear_data()
                del held[k]
            v = g[by_name[field]]
            held[(key, field)] = np.asarray(getattr(v, "d", v), dtype=np.float64)
        v = held[(key, field)]
        box = v[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
        return np.ascontiguousarray(box.ravel(order="F"))

    try:
        length_cm = float(ds.length_unit.to("cm").d)
    except Exception:
        length_cm = None
    notes = [("format", "yt (through brickcast.from_yt)"), ("yt dataset", str(ds))]
    inner = _brickcast.Dataset.from_grids(
        str(ds),
        list(code(ds.domain_left_edge)),
        list(code(ds.domain_right_edge)),
        [int(n) for n in ds.domain_dimensions],
        [refine],
        meta,
        bnames,
        reader,
        notes,
    )
    out = Dataset.__new__(Dataset)
    out._init_from(inner, str(ds), _YtUnits(names, units, length_cm))
    out.yt_ds = ds
    return out
