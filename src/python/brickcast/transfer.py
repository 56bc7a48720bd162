"""yt's transfer functions beyond the colour one (``TransferFunction``,
``MultiVariateTransferFunction``, ``PlanckTransferFunction``,
``ProjectionTransferFunction``), ``TransferFunctionHelper``, and their
translation to the library's (:func:`native_tf`).

yt's multivariate function: table i is a function of field ``field_id``
of the camera's ``fields`` (0 outside its bounds), times field
``weight_field_id`` if given, then times table ``weight_table_id``'s value
(in table order, so weights chain); each of the six channels (R, G, B and
their absorptions) reads the table ``link_channels`` gave it. The library
evaluates exactly this (``brickcast::transfer::multi``).
"""

import numpy as np

from . import _brickcast
from .errors import InputError


class TransferFunction:
    """yt's one-channel ``TransferFunction(x_bounds, nbins=256)``: ``y`` on
    ``x = linspace(x0, x1, nbins)``, built with yt's operations."""

    def __init__(self, x_bounds, nbins=256):
        x_bounds = [np.float64(xb) for xb in x_bounds]
        if len(x_bounds) != 2 or not (np.isfinite(x_bounds).all() and x_bounds[1] > x_bounds[0]):
            raise InputError(f"TransferFunction: x_bounds {x_bounds!r} must be two finite numbers, lo < hi")
        if int(nbins) < 2:
            raise InputError(f"TransferFunction: nbins {nbins!r} must be at least 2")
        self.pass_through = 0
        self.nbins = int(nbins)
        self.x_bounds = x_bounds
        self.x = np.linspace(x_bounds[0], x_bounds[1], self.nbins, dtype="float64")
        self.y = np.zeros(self.nbins, dtype="float64")
        self.features = []

    def add_gaussian(self, location, width, height):
        """``y = max(y, height exp(-(x - location)^2 / width))``."""
        vals = height * np.exp(-((self.x - location) ** 2.0) / width)
        self.y = np.clip(np.maximum(vals, self.y), 0.0, np.inf)
        self.features.append(("gaussian", location, width, height))

    def add_line(self, start, stop):
        """The line from ``start = (x0, y0)`` to ``stop = (x1, y1)``, 0 outside."""
        x0, y0 = start
        x1, y1 = stop
        slope = (y1 - y0) / (x1 - x0)
        vals = slope * (self.x - x0) + y0
        vals[~((self.x >= x0) & (self.x <= x1))] = 0.0
        self.y = np.clip(np.maximum(vals, self.y), 0.0, np.inf)
        self.features.append(("line", start, stop))

    def add_step(self, start, stop, value):
        """``y = max(y, value)`` where ``start <= x <= stop``."""
        vals = np.zeros(self.x.shape, "float64")
        vals[(self.x >= start) & (self.x <= stop)] = value
        self.y = np.clip(np.maximum(vals, self.y), 0.0, np.inf)
        self.features.append(("step", start, stop, value))

    def clear(self):
        self.y[:] = 0.0
        self.features = []

    def __repr__(self):
        return f"<brickcast TransferFunction x_bounds={self.x_bounds} nbins={self.nbins}>"


class MultiVariateTransferFunction:
    """yt's ``MultiVariateTransferFunction(grey_opacity=False)``: field tables
    (``add_field_table``) linked to channels (``link_channels``)."""

    def __init__(self, grey_opacity=False):
        self.n_field_tables = 0
        self.tables = []
        self.field_ids = [0] * 6
        self.weight_field_ids = [-1] * 6
        self.field_table_ids = [0] * 6
        self.weight_table_ids = [-1] * 6
        self.grey_opacity = bool(grey_opacity)

    def add_field_table(self, table, field_id, weight_field_id=-1, weight_table_id=-1):
        """Add ``table`` (a ``TransferFunction``) on field ``field_id`` of the
        camera's fields, times field ``weight_field_id`` and table
        ``weight_table_id`` (-1: none)."""
        if not isinstance(table, TransferFunction):
            raise InputError(f"add_field_table: table must be a TransferFunction, not {type(table).__name__}")
        if self.n_field_tables >= 6:
            raise InputError("add_field_table: at most 6 field tables (yt's limit)")
        self.tables.append(table)
        self.field_ids[self.n_field_tables] = int(field_id)
        self.weight_field_ids[self.n_field_tables] = int(weight_field_id)
        self.weight_table_ids[self.n_field_tables] = int(weight_table_id)
        self.n_field_tables += 1

    def link_channels(self, table_id, channels=0):
        """Channel(s) ``channels`` (0-5: R, G, B and their absorptions) read
        table ``table_id``."""
        for c in np.atleast_1d(channels):
            c = int(c)
            if not 0 <= c < 6:
                raise InputError(f"link_channels: channel {c} (0 to 5)")
            self.field_table_ids[c] = int(table_id)

    # The library's form -------------------------------------------------
    _extinction = False
    _emission_only = False

    def _native(self, fields, factors):
        """The library's ``MultiVariate`` on ``fields`` ([(file field, log)]),
        each table's bounds moved into the file's units (``factors``: yt's
        unit over the file's, per field)."""
        n = self.n_field_tables
        if n == 0:
            raise InputError(f"{type(self).__name__}: no field tables (add_field_table)")
        tables = []
        for i, t in enumerate(self.tables[:n]):
            f, wf, wt = self.field_ids[i], self.weight_field_ids[i], self.weight_table_ids[i]
            if not 0 <= f < len(fields):
                raise InputError(f"field table {i}: field_id {f}, but the camera has {len(fields)} fields")
            if wf >= len(fields):
                raise InputError(f"field table {i}: weight_field_id {wf}, but the camera has {len(fields)} fields")
            lo, hi = t.x_bounds
            if factors[f] != 1.0:
                if fields[f][1]:
                    lo, hi = lo - np.log10(factors[f]), hi - np.log10(factors[f])
                else:
                    lo, hi = lo / factors[f], hi / factors[f]
            y = np.asarray(t.y, dtype=np.float64)
            if wf >= 0 and factors[wf] != 1.0:
                if fields[wf][1]:
                    raise InputError(
                        f"field table {i}: weight field {wf} is log10'd and in other units than the file's; "
                        "weight by a linear field"
                    )
                y = y * factors[wf]
            tables.append(
                ((float(lo), float(hi)), list(y), f, wf if wf >= 0 else None, self.weight_table_ids[i] if wt >= 0 else None)
            )
        channels = [int(c) for c in self.field_table_ids]
        for c in channels:
            if c >= n:
                raise InputError(f"a channel reads table {c}, but there are {n} field tables")
        return _brickcast.MultiVariate(
            fields,
            tables,
            channels,
            grey_opacity=self.grey_opacity,
            extinction=self._extinction,
            emission_only=self._emission_only,
        )


class PlanckTransferFunction(MultiVariateTransferFunction):
    """yt's ``PlanckTransferFunction(T_bounds, rho_bounds, nbins=256,
    red='R', green='V', blue='B', anorm=1e6)``: black-body emission of
    field 0 (log10 temperature) through three Johnson filters, weighted by
    field 1 (density), on a camera with ``fields=[T, rho]``.

    ``scattering=False`` (the default, yt 4.4.3's image): yt builds the
    Rayleigh-scattering tables but never reads them. ``scattering=True``
    attenuates each channel by them as yt intends (brickcast's
    ``--tf planck`` default)."""

    def __init__(self, T_bounds, rho_bounds, nbins=256, red="R", green="V", blue="B", anorm=1e6, scattering=False):
        super().__init__(grey_opacity=False)
        self.T_bounds = tuple(float(x) for x in T_bounds)
        self.rho_bounds = tuple(float(x) for x in rho_bounds)
        self._extinction = bool(scattering)
        # yt ignores nbins: every table has 256 bins.
        mv = _brickcast.MultiVariate.planck(
            "T", "rho", self.T_bounds, self.rho_bounds, (red, green, blue), float(anorm), self._extinction
        )
        for bounds, y, field, wf, wt in mv.tables:
            t = TransferFunction(bounds, len(y))
            t.y = np.asarray(y, dtype=np.float64)
            self.add_field_table(t, field, -1 if wf is None else wf, -1 if wt is None else wt)
        for c, table in enumerate(mv.channels):
            self.field_table_ids[c] = table


class ProjectionTransferFunction(MultiVariateTransferFunction):
    """yt's ``ProjectionTransferFunction(x_bounds=(-1e60, 1e60), n_fields=1)``:
    emission only, channel i integrates field i (its value passes through)
    along the ray; no absorption. Values outside ``x_bounds`` give 0."""

    _emission_only = True

    def __init__(self, x_bounds=(-1e60, 1e60), n_fields=1):
        if not 1 <= int(n_fields) <= 3:
            raise InputError(f"ProjectionTransferFunction: n_fields {n_fields!r} must be 1, 2 or 3")
        super().__init__()
        self.x_bounds = [np.float64(xb) for xb in x_bounds]
        self.nbins = 2
        self.n_fields = int(n_fields)
        self.linear_mapping = TransferFunction(self.x_bounds, 2)
        self.linear_mapping.pass_through = 1
        self.link_channels(0, [0, 1, 2])
        for i in range(self.n_fields):
            self.add_field_table(self.linear_mapping, i)
            self.link_channels(i, i)

    def _native(self, fields, factors, ranges=None):
        """Identity tables over each field's range in the bricks (the
        library's tables are interpolants: a table over yt's default
        +-1e60 would cancel every value to 0)."""
        n = self.n_fields
        if n > len(fields):
            raise InputError(f"ProjectionTransferFunction: {n} fields, but the camera has {len(fields)}")
        lo_b, hi_b = self.x_bounds
        tables = []
        for i in range(n):
            lo, hi = ranges[i]
            f, log = factors[i], fields[i][1]
            # Bricks hold the file's values (log10'd when `log`); yt's
            # values are f times them; its bounds leave out what is outside.
            if log:
                lf = np.log10(f)
                lo, hi = max(lo, lo_b - lf), min(hi, hi_b - lf)
            else:
                lo, hi = max(lo, lo_b / f), min(hi, hi_b / f)
            e = 1e-9 * max(abs(hi - lo), abs(lo), abs(hi), 1e-300)
            a, b = lo - e, hi + e
            y = [a + lf, b + lf] if log else [a * f, b * f]
            tables.append(((a, b), y, i, None, None))
        # Channels without a field read a zero table.
        tables.append(((0.0, 1.0), [0.0, 0.0], 0, None, None))
        channels = [c if c < n else n for c in range(3)] + [n, n, n]
        return _brickcast.MultiVariate(fields, tables, channels, grey_opacity=False, emission_only=True)


class TransferFunctionHelper:
    """yt's ``TransferFunctionHelper(ds)``: a field, its scaling and bounds,
    and a ``ColorTransferFunction`` of 512 bins built from them."""

    def __init__(self, ds):
        self.ds = ds
        self.field = None
        self.log = False
        self.tf = None
        self.bounds = None
        self.grey_opacity = False
        self.profiles = {}

    def set_bounds(self, bounds=None):
        """The raw (not log10) bounds; None: the data's non-zero extrema."""
        if bounds is None:
            lo, hi, lo_pos = self.ds._extrema(self.field)
            bounds = [lo_pos if lo <= 0 < hi else float(lo), float(hi)]
        bounds = [float(b) for b in bounds]
        if len(bounds) != 2:
            raise InputError(f"set_bounds: needs (min, max), got {bounds!r}")
        if self.log and not (bounds[0] > 0 and bounds[1] > 0):
            raise InputError(f"set_bounds {bounds}: log scaling needs positive bounds")
        self.bounds = bounds

    def set_field(self, field):
        """The field to render; its scaling becomes yt's ``take_log`` for it."""
        if field != self.field:
            self.log = self.ds.units.take_log(field)
        self.field = field

    def set_log(self, log):
        self.log = bool(log)

    def build_transfer_function(self):
        """A ``ColorTransferFunction`` over the (log10 when ``log``) bounds."""
        from .ytapi import ColorTransferFunction

        if self.field is None:
            raise InputError("TransferFunctionHelper: set_field first")
        if self.bounds is None:
            self.set_bounds()
        mi, ma = (np.log10(self.bounds[0]), np.log10(self.bounds[1])) if self.log else self.bounds
        self.tf = ColorTransferFunction((mi, ma), grey_opacity=self.grey_opacity, nbins=512)
        return self.tf

    def setup_default(self):
        """yt's default: 10 layers of ``nipy_spectral``, alpha scaled to
        ``2 nbins / sum(alpha)``."""
        if self.tf is None:
            self.build_transfer_function()
        self.tf.add_layers(10, colormap="nipy_spectral")
        a = self.tf.table("alpha")
        self.tf.set_table("alpha", a * (2 * a.size / a.sum()))


def native_tf(tf, ds, fields, names, logs, scene):
    """``(tf, render options)`` for ``Scene.render``: yt's ``tf`` on a
    camera's ``fields`` (file fields ``names``, scalings ``logs``)."""
    factors = [ds._field(f)[1] for f in fields]
    if isinstance(tf, _brickcast.ColorTransferFunction):
        if factors[0] != 1.0:
            # The bricks hold the file's values; the TF is over yt's units.
            lo, hi = tf.x_bounds
            log = logs[0] if logs[0] is not None else True
            if log:
                shift = np.log10(factors[0])
                tf = tf.with_bounds((lo - shift, hi - shift))
            else:
                tf = tf.with_bounds((lo / factors[0], hi / factors[0]))
        return tf, {"field": names[0], "log": logs[0]}
    if isinstance(tf, MultiVariateTransferFunction):
        flogs = [True if lg is None else bool(lg) for lg in logs]
        fields_native = list(zip(names, flogs))
        if isinstance(tf, ProjectionTransferFunction):
            ranges = []
            for name, log in fields_native[: tf.n_fields]:
                lo, hi, lo_pos = scene.extrema(name)
                ranges.append((np.log10(lo_pos), np.log10(hi)) if log else (lo, hi))
            return tf._native(fields_native, factors, ranges), {}
        return tf._native(fields_native, factors), {}
    raise InputError(f"Camera: transfer function {type(tf).__name__} is not supported")
