"""yt's volume-rendering API (the seed's), with yt's semantics by default.

A yt script runs with ``import yt`` changed to ``import brickcast as yt``::

    ds = yt.load(path)
    mi, ma = ds.all_data().quantities.extrema('density')
    tf = yt.ColorTransferFunction((np.log10(mi), np.log10(ma)))
    cam = ds.camera(c, L, W, N, tf, fields=['density'], log_fields=[True])
    tf.add_layers(10, 0.01, colormap='RdBu_r')
    im = cam.snapshot('test_rendering.png')

What yt's old ``Camera`` does, reproduced here (see docs/python.md):

* the eye is on the ``+normal_vector`` side, looking along ``-normal_vector``;
* ``north_vector=None`` is chosen as yt's ``Orientation`` chooses it;
* a scalar width ``W`` is the image's width, height and depth;
* pixel ``i`` of ``N`` sits at ``-W/2 + W i/(N-1)`` (both edges sampled);
* ``sub_samples`` samples per cell crossing, ``dt`` measured in fractions
  of the depth, yt's per-grid vertex centring (``no_ghost=True``);
* ``snapshot`` returns a float64 array indexed ``[i_east, j_north, channel]``.

The data are read and the bricks built once per dataset, field set and
centring: every later snapshot, with any view or transfer function, reads
nothing.
"""

import numpy as np

from . import _brickcast
from .errors import InputError
from .transfer import native_tf
from .units import Units

# The largest image the Python module returns whole (Scene.render's limit:
# the library's default tile, 2048^2 pixels).
MAX_WHOLE_IMAGE = 2048 * 2048


class Quantity(float):
    """A number with a unit (yt's ``unyt`` quantity, for what the seed uses)."""

    def __new__(cls, value, units="dimensionless"):
        q = float.__new__(cls, value)
        q.units = units
        return q

    def __repr__(self):
        return f"{float(self)!r} {self.units}"

    @property
    def value(self):
        return float(self)

    @property
    def v(self):
        return float(self)

    @property
    def d(self):
        return float(self)


def _norm(v, what):
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise InputError(f"{what}: needs 3 finite numbers, got {v!r}")
    n = np.sqrt(np.dot(v, v))
    if not n > 0:
        raise InputError(f"{what}: must not be the zero vector")
    return v / n


def orientation(normal_vector, north_vector=None):
    """yt's ``Orientation``: unit (east, north, normal), as yt picks them.

    Without a north vector, yt takes the axis whose cross product with the
    normal sums largest, east = axis x normal, north = normal x east.
    """
    normal = _norm(normal_vector, "normal_vector")
    if north_vector is None:
        vectors = np.identity(3)
        t = np.cross(normal, vectors).sum(axis=1)
        ind = t.argmax()
        # yt's arithmetic: north from the unnormalised east.
        east = np.cross(vectors[ind, :], normal).ravel()
        north = np.cross(normal, east).ravel()
    else:
        north = np.asarray(north_vector, dtype=np.float64).reshape(-1)
        if np.dot(north, normal) != 0.0:
            north = north - np.dot(north, normal) * normal
        east = np.cross(north, normal).ravel()
    nn = np.sqrt(np.dot(north, north))
    if not nn > 0:
        raise InputError("north_vector: parallel to normal_vector")
    north = north / nn
    east = east / np.sqrt(np.dot(east, east))
    return east, north, normal


class _Quantities:
    def __init__(self, ds):
        self._ds = ds

    def extrema(self, field):
        """``(min, max)`` of ``field`` over the cells no finer grid covers."""
        lo, hi, _ = self._ds._extrema(field)
        return [lo, hi]


class _AllData:
    def __init__(self, ds):
        self.ds = ds
        self.quantities = _Quantities(ds)


class Dataset:
    """A loaded dataset (``brickcast.load``)."""

    def __init__(self, path, format=None):
        inner = _brickcast.Dataset(str(path), format)
        self._init_from(inner, str(path), Units(inner.notes, inner.fields))

    def _init_from(self, inner, path, units):
        self._path = path
        self._ds = inner
        self._scenes = {}
        self._extrema_cache = {}
        self.units = units

    # -- metadata -----------------------------------------------------------
    @property
    def field_list(self):
        return list(self._ds.fields)

    @property
    def domain_left_edge(self):
        return self._ds.domain_left_edge

    @property
    def domain_right_edge(self):
        return self._ds.domain_right_edge

    @property
    def domain_center(self):
        return 0.5 * (self._ds.domain_left_edge + self._ds.domain_right_edge)

    @property
    def domain_width(self):
        return self._ds.domain_right_edge - self._ds.domain_left_edge

    @property
    def domain_dimensions(self):
        return np.array(self._ds.domain_dimensions)

    @property
    def max_level(self):
        return self._ds.max_level

    def __repr__(self):
        return repr(self._ds)

    def _field(self, field):
        """``(file field, factor, units)``: yt's aliases (Enzo's ``density``
        is ``Density`` in g/cm**3) or the file's own field."""
        alias, factor, units = self.units.field(field)
        if alias is not None:
            return alias, factor, units
        name = field[-1] if isinstance(field, tuple) else field
        return self._ds.resolve_field(str(name)), 1.0, "code"

    def _field_name(self, field):
        return self._field(field)[0]

    def _extrema(self, field):
        name, factor, units = self._field(field)
        key = (name, factor)
        if key not in self._extrema_cache:
            lo, hi, pos = self._ds.extrema(name)
            self._extrema_cache[key] = (Quantity(lo * factor, units), Quantity(hi * factor, units), pos * factor)
        return self._extrema_cache[key]

    def all_data(self):
        return _AllData(self)

    def quan(self, value, units="code_length"):
        """A length (``unitary``: the domain's largest width; ``code_length``,
        ``cm``, ``m``, ``km``, ``au``, ``pc``, ``kpc``, ``Mpc``)."""
        q = Quantity(value, units)
        self._code_length(q)  # refuses an unknown unit now
        return q

    def arr(self, value, units="code_length"):
        """yt's ``ds.arr`` for lengths: a float64 numpy array of ``value``
        in code lengths (the units of ``quan``)."""
        a = np.array(value, dtype=np.float64)
        if units == "unitary":
            return a * float(np.max(self.domain_width))
        return a * self.units.length_in_code(1.0, units)

    def _code_length(self, q, what="width"):
        """A length in code units."""
        if isinstance(q, tuple) and len(q) == 2 and isinstance(q[1], str):
            q = Quantity(q[0], q[1])
        units = getattr(q, "units", "code_length")
        if units == "unitary":
            return float(q) * float(np.max(self.domain_width))
        return self.units.length_in_code(float(q), units)

    # -- prepared scenes ----------------------------------------------------
    def _scene(self, fields, log_fields, no_ghost):
        """The prepared scene holding ``fields`` (built once, then extended)."""
        names = [self._field_name(f) for f in fields]
        logs = list(log_fields) if log_fields is not None else [None] * len(names)
        key = bool(no_ghost)
        sc = self._scenes.get(key)
        if sc is None:
            sc = _brickcast.Scene(self._ds, names, logs, no_ghost=key)
            self._scenes[key] = sc
        else:
            sc.add_fields(names, logs)
        return sc, names, logs

    def scene(self, fields=("density",), log_fields=None, no_ghost=False, brick_size=None):
        """The native API: a :class:`brickcast.Scene` of ``fields``, prepared
        now (this rank's data read and its bricks built, once)."""
        from .native import Scene

        names = [self._field_name(f) for f in fields]
        return Scene(self, names, log_fields, no_ghost=no_ghost, brick_size=brick_size)

    def camera(self, *args, **kwargs):
        """yt's old ``ds.camera(center, normal_vector, width, resolution, tf, ...)``."""
        return Camera(*args, ds=self, **kwargs)


def load(path, format=None):
    """Open a dataset (Enzo, Athena++, FLASH, Chombo, brickcast's grid files, ``demo``)."""
    return Dataset(path, format)


class ColorTransferFunction(_brickcast.ColorTransferFunction):
    """yt's ``ColorTransferFunction((lo, hi), nbins=256, grey_opacity=False)``."""

    def map_to_colormap(self, mi, ma, scale=1.0, colormap="gist_stern", scale_func=None):
        """yt's ``map_to_colormap``; ``scale_func(x, 0, 1)`` multiplies the
        colours and alpha over the mapped bins, x running 0 to 1 over them."""
        super().map_to_colormap(mi, ma, scale, colormap)
        if scale_func is None:
            return
        lo, hi = self.x_bounds
        nb = self.nbins
        rel0 = max(int(nb * (np.float64(mi) - lo) / (hi - lo)), 0)
        rel1 = min(int(nb * (np.float64(ma) - lo) / (hi - lo)), nb - 1) + 1
        if rel1 <= rel0:
            return
        tomap = np.linspace(0.0, 1.0, num=rel1 - rel0)
        mult = np.asarray(scale_func(tomap, 0.0, 1.0), dtype=np.float64) * np.ones_like(tomap)
        for ch in ("red", "green", "blue", "alpha"):
            t = self.table(ch)
            t[rel0:rel1] = t[rel0:rel1] * mult
            self.set_table(ch, t)

    @property
    def red(self):
        return _Channel(self, "red")

    @property
    def green(self):
        return _Channel(self, "green")

    @property
    def blue(self):
        return _Channel(self, "blue")

    @property
    def alpha(self):
        return _Channel(self, "alpha")


class _Channel:
    """One table of a transfer function, as yt's ``tf.red`` (``.x``, ``.y``)."""

    def __init__(self, tf, name):
        self._tf, self._name = tf, name

    @property
    def x(self):
        return self._tf.x

    @property
    def y(self):
        return self._tf.table(self._name)

    @y.setter
    def y(self, values):
        self._tf.set_table(self._name, np.asarray(values, dtype=np.float64))


class Camera:
    """yt's old ``Camera`` (``yt.visualization.volume_rendering.old_camera``)."""

    def __init__(
        self,
        center,
        normal_vector,
        width,
        resolution,
        transfer_function=None,
        north_vector=None,
        steady_north=False,
        volume=None,
        fields=None,
        log_fields=None,
        sub_samples=5,
        ds=None,
        min_level=None,
        max_level=None,
        no_ghost=True,
        data_source=None,
        use_light=False,
    ):
        if ds is None:
            raise InputError("Camera: needs ds= (or use ds.camera(...))")
        for name, v in (("volume", volume), ("data_source", data_source), ("min_level", min_level)):
            if v is not None:
                raise InputError(f"Camera: {name}= is not supported by brickcast")
        if max_level is not None:
            raise InputError("Camera: max_level= is not supported here (brickcast render --max-level is)")
        self.ds = ds
        self.center = np.asarray(center, dtype=np.float64).reshape(3)
        if not isinstance(resolution, (tuple, list, np.ndarray)):
            resolution = (resolution, resolution)
        if len(resolution) != 2 or not all(isinstance(r, (int, np.integer)) and r >= 2 for r in resolution):
            raise InputError(f"resolution {resolution!r}: needs whole numbers of at least 2 (yt's pixels span W/(N-1))")
        self.resolution = (int(resolution[0]), int(resolution[1]))
        if self.resolution[0] * self.resolution[1] > MAX_WHOLE_IMAGE:
            # Refused now, before any data is read (Scene.render's limit).
            raise InputError(
                f"resolution {self.resolution[0]}x{self.resolution[1]}: over 2048x2048 pixels, which brickcast keeps "
                "distributed in tiles; the Python module returns whole images only "
                "(use `brickcast render --tile-size` for larger ones)"
            )
        if isinstance(width, tuple) and len(width) == 2 and isinstance(width[1], str):
            width = ds.quan(width[0], width[1])
        if not isinstance(width, (tuple, list, np.ndarray)):
            width = (width, width, width)
        self.width = tuple(ds._code_length(w) for w in width)
        self.transfer_function = transfer_function
        self.fields = list(fields) if fields is not None else ["density"]
        # yt's default: each field's take_log (True for density, temperature, ...).
        self.log_fields = list(log_fields) if log_fields is not None else [ds.units.take_log(f) for f in self.fields]
        self.sub_samples = int(sub_samples)
        self.no_ghost = bool(no_ghost)
        self.use_light = bool(use_light)
        self.light_dir = None
        self.light_rgba = None
        self.steady_north = bool(steady_north)
        self.rotation_vector = None
        self._set_orientation(normal_vector, north_vector)

    def _set_orientation(self, normal_vector, north_vector):
        east, north, normal = orientation(normal_vector, north_vector)
        self.unit_vectors = np.array([east, north, normal])
        self.normal_vector = normal
        self.north_vector = north
        if getattr(self, "rotation_vector", None) is None:
            # rotate()'s default axis: the first north, kept.
            self.rotation_vector = north

    def _view(self):
        """The library's view of this camera: plane-parallel, the eye on the
        ``+normal_vector`` side (so the view looks along ``-normal_vector``),
        yt's pixel spacing ``W/(N-1)`` as a plane of ``W N/(N-1)``."""
        nx, ny = self.resolution
        w = self.width
        return _brickcast.View(
            center=tuple(self.center),
            normal=tuple(-self.normal_vector),
            north=tuple(self.north_vector),
            width=(w[0] * nx / (nx - 1), w[1] * ny / (ny - 1)),
            depth=w[2],
            resolution=(nx, ny),
        )

    def _light(self):
        """``Scene.render``'s ``light``: yt's ``(light_dir, light_rgba[:3])``
        in yt's camera frame, or None without ``use_light``."""
        if not self.use_light:
            return None
        d = self.light_dir if self.light_dir is not None else (1.0, 1.0, 1.0)
        rgba = self.light_rgba if self.light_rgba is not None else (1.0, 1.0, 1.0, 1.0)
        return (tuple(float(x) for x in d), tuple(float(x) for x in rgba[:3]))

    def _render(self, view=None):
        """The standard-convention image S (rows top down) of ``view``
        (default ``self._view()``): a float32 array on rank 0, None on the
        other ranks."""
        if self.transfer_function is None:
            raise InputError("Camera: no transfer_function")
        if view is None:
            view = self._view()
        light = self._light()
        sc, names, logs = self.ds._scene(self.fields, self.log_fields, self.no_ghost)
        tf, tf_options = native_tf(self.transfer_function, self.ds, self.fields, names, logs, sc)
        img, tel = sc.render(
            tf,
            view,
            sub_samples=self.sub_samples,
            path_unit="depth",
            light=light,
            yt_light=True,
            early_termination=None,  # yt's old Camera takes every sample
            **tf_options,
        )
        self._last_telemetry = tel
        return img

    def _to_yt(self, s):
        """yt's array of the standard image ``s``: ``[i_east, j_north, channel]``
        (mapping ``old``: ``O[a, b] = S[b, a]``)."""
        return s.swapaxes(0, 1)

    def _finish(self, o, fn, transparent):
        """yt's float64 ``ImageArray`` of ``o`` (yt's index order), written
        as yt's PNG to ``fn`` when given."""
        im = ImageArray(np.ascontiguousarray(o, dtype=np.float64))
        if fn is not None:
            im.write_png(fn, background=None if transparent else "black")
        return im

    def snapshot(self, fn=None, clip_ratio=None, double_check=False, num_threads=0, transparent=False):
        """Render: yt's float64 array ``[i_east, j_north, channel]`` (rank 0;
        None on other ranks), written as a PNG to ``fn`` when given (yt
        accepts ``clip_ratio`` here and ignores it)."""
        s = self._render()
        if s is None:
            return None
        return self._finish(self._to_yt(s), fn, transparent)

    # -- lines drawn on a finished image (yt's draw_domain, draw_grids) -----
    def _project_to_plane(self, pos, res):
        e, u, n = self.unit_vectors
        w = self.width
        # yt's arithmetic (width . unit_vectors), to the last bit.
        origin = self.center - 0.5 * np.asarray(w, dtype=np.float64).dot(self.unit_vectors)
        d = np.asarray(pos, dtype=np.float64) - origin
        py = (res[0] * ((d @ u) / w[0])).astype("int64")
        px = (res[1] * ((d @ e) / w[1])).astype("int64")
        return px, py

    def draw_box(self, im, LE, RE, color=None):
        """The 12 edges of the box LE..RE, drawn into ``im`` (in place)."""
        if color is None:
            color = np.array([1.0, 1.0, 1.0, 1.0])
        color = np.asarray(color, dtype=np.float64).reshape(-1, 4)
        px, py = self._project_to_plane(_box_edges(LE, RE), im.shape[:2])
        _brickcast.draw_lines(im, px, py, color, 24, 1, True)

    def draw_domain(self, im, alpha=0.3):
        """A copy of ``im`` (enhanced, on black) with the domain's edges."""
        nim = _prepare_for_lines(im)
        self.draw_box(nim, self.ds.domain_left_edge, self.ds.domain_right_edge, color=np.array([1.0, 1.0, 1.0, alpha]))
        return ImageArray(nim)

    def draw_grids(self, im, alpha=0.3, cmap=None, min_level=None, max_level=None):
        """A copy of ``im`` (enhanced, on black) with every grid's edges,
        coloured by level through ``cmap`` (yt's default ``cmyt.arbre``),
        drawn in yt's order (by data file, then as the hierarchy lists
        them), so that where lines cross the same one is on top."""
        nim = _prepare_for_lines(im)
        levels, left, right = self.ds._ds.grids()
        # yt draws the grids in its order: by data file, then as listed.
        files = self.ds._ds.grid_files()
        order = sorted(range(len(levels)), key=lambda i: (files[i][0] or "", files[i][1]))
        levels, left, right = levels[order], left[order], right[order]
        keep = np.ones(len(levels), dtype=bool)
        if min_level is not None:
            keep &= levels >= min_level
        if max_level is not None:
            keep &= levels <= max_level
        levels, left, right = levels[keep], left[keep], right[keep]
        if len(levels) == 0:
            return ImageArray(nim)
        maxl = self.ds.max_level
        lut = _brickcast.colormap(cmap or "cmyt.arbre", (np.arange(256) + 0.5) / 256.0)
        x = np.linspace(0.0, 1.0, 256)
        rel = levels * 1.0 / maxl if maxl > 0 else np.zeros(len(levels))
        cols = np.empty((len(levels), 4))
        for k in range(3):
            cols[:, k] = (np.interp(rel, x, lut[:, k]) * 255).astype("uint8") / 255.0
        cols[:, 3] = alpha
        verts = np.concatenate([_box_edges(le, re) for le, re in zip(left, right)])
        px, py = self._project_to_plane(verts, nim.shape[:2])
        _brickcast.draw_lines(nim, px, py, cols, 24, 1, True)
        return ImageArray(nim)

    # -- motion (yt's old Camera) ---------------------------------------------
    def switch_view(self, normal_vector=None, width=None, center=None, north_vector=None):
        """Change any of the view's normal, width, centre and north (None
        keeps it); north is made perpendicular to the new normal."""
        if width is not None:
            if not isinstance(width, (tuple, list, np.ndarray)):
                width = (width, width, width)
            self.width = tuple(self.ds._code_length(w) for w in width)
        if center is not None:
            self.center = np.asarray(center, dtype=np.float64).reshape(3)
        normal = self.normal_vector if normal_vector is None else normal_vector
        north = self.north_vector if north_vector is None else north_vector
        self._set_orientation(normal, north)

    def rotate(self, theta, rot_vector=None):
        """Rotate the view by ``theta`` radians about ``rot_vector`` (default
        the initial north, which then stays north)."""
        n, u = self.normal_vector, self.north_vector
        if rot_vector is None:
            R = rotation_matrix(theta, self.rotation_vector)
            self.switch_view(normal_vector=R @ n)
        else:
            R = rotation_matrix(theta, _norm(rot_vector, "rot_vector"))
            self.switch_view(normal_vector=R @ n, north_vector=R @ u)

    def pitch(self, theta):
        """Rotate about the east vector (normal and north turn)."""
        R = rotation_matrix(theta, self.unit_vectors[0])
        self.switch_view(normal_vector=R @ self.normal_vector, north_vector=R @ self.north_vector)

    def yaw(self, theta):
        """Rotate about the north vector (the normal turns)."""
        R = rotation_matrix(theta, self.unit_vectors[1])
        self.switch_view(normal_vector=R @ self.normal_vector)

    def roll(self, theta):
        """Rotate about the normal (north turns). yt 4.4.3 also rotates its
        stored north a second time when a north was given; this does not."""
        R = rotation_matrix(theta, self.normal_vector)
        self.switch_view(normal_vector=R @ self.normal_vector, north_vector=R @ self.north_vector)

    def zoom(self, factor):
        """Divide the width (all three: the depth too) by ``factor``."""
        self.width = tuple(w / factor for w in self.width)

    def zoomin(self, final, n_steps, clip_ratio=None):
        """A generator: ``n_steps`` zooms reaching ``final``, a snapshot each."""
        f = final ** (1.0 / n_steps)
        for _ in range(n_steps):
            self.zoom(f)
            yield self.snapshot()

    def move_to(self, final, n_steps, final_width=None, exponential=False, clip_ratio=None):
        """A generator: ``n_steps`` moves of the centre to ``final`` (and the
        width to ``final_width``), linear or exponential, a snapshot each."""
        final = np.asarray(final, dtype=np.float64).reshape(3)
        w = np.array(self.width)
        if final_width is not None and not isinstance(final_width, (tuple, list, np.ndarray)):
            final_width = (final_width,) * 3
        fw = None if final_width is None else np.array([self.ds._code_length(x) for x in final_width])
        if exponential:
            dx = (final / self.center) ** (1.0 / n_steps)
            dw = np.ones(3) if fw is None else (fw / w) ** (1.0 / n_steps)
        else:
            dx = (final - self.center) * 1.0 / n_steps
            dw = np.zeros(3) if fw is None else (fw - w) * 1.0 / n_steps
        for _ in range(n_steps):
            if exponential:
                self.switch_view(center=self.center * dx, width=tuple(np.array(self.width) * dw))
            else:
                self.switch_view(center=self.center + dx, width=tuple(np.array(self.width) + dw))
            yield self.snapshot()

    def rotation(self, theta, n_steps, rot_vector=None, clip_ratio=None):
        """A generator: ``n_steps`` rotations making ``theta``, a snapshot each."""
        dtheta = theta / n_steps
        for _ in range(n_steps):
            self.rotate(dtheta, rot_vector)
            yield self.snapshot()


def rotation_matrix(theta, axis):
    """Right-handed rotation by ``theta`` about ``axis`` (not normalised: as yt)."""
    ux, uy, uz = np.asarray(axis, dtype=np.float64).reshape(3)
    c, s = np.cos(theta), np.sin(theta)
    return np.array(
        [
            [c + ux**2 * (1 - c), ux * uy * (1 - c) - uz * s, ux * uz * (1 - c) + uy * s],
            [uy * ux * (1 - c) + uz * s, c + uy**2 * (1 - c), uy * uz * (1 - c) - ux * s],
            [uz * ux * (1 - c) - uy * s, uz * uy * (1 - c) + ux * s, c + uz**2 * (1 - c)],
        ]
    )


_EDGE_ORDER = [0, 1, 1, 2, 2, 3, 3, 0, 4, 5, 5, 6, 6, 7, 7, 4, 0, 4, 1, 5, 2, 6, 3, 7]


def _box_edges(le, re):
    """The 24 endpoints of a box's 12 edges, in yt's order."""
    (lx, ly, lz), (rx, ry, rz) = np.asarray(le, dtype=np.float64), np.asarray(re, dtype=np.float64)
    c = np.array(
        [[lx, ly, lz], [rx, ly, lz], [rx, ry, lz], [lx, ry, lz], [lx, ly, rz], [rx, ly, rz], [rx, ry, rz], [lx, ry, rz]]
    )
    return c[_EDGE_ORDER]


def _prepare_for_lines(im):
    """yt's preparation of an image for lines: a rescaled, enhanced copy on black."""
    from . import png

    return np.ascontiguousarray(png.add_background(png.enhance(png.rescale(np.asarray(im, dtype=np.float64)))))


class ImageArray(np.ndarray):
    """yt's ``ImageArray``: a float image ``[i, j, channel]`` with ``write_png``."""

    def __new__(cls, arr):
        return np.asarray(arr).view(cls)

    def write_png(self, filename, sigma_clip=None, background="black", rescale=True):
        from .png import write_yt_png

        return write_yt_png(np.asarray(self), filename, sigma_clip=sigma_clip, background=background, rescale_first=rescale)
