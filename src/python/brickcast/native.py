"""The native API: prepare a dataset once, render and project it from any
view and transfer function, reading nothing again.

::

    ds = brickcast.load(path)
    sc = ds.scene(["Density"])                     # reads this rank's data, builds its bricks
    view = brickcast.View(normal=(1, 1, 1), resolution=(512, 512))
    img = sc.render(view, "layers n=8 cmap=viridis")   # an Image on rank 0, None elsewhere
    img.write_png("a.png"); img.save("a.exr")
    p = sc.project(view, "Density")                # exact line integrals: a Projection
    p.save("p.fits")

Fields and values are the file's, as for ``brickcast render`` (yt's names,
such as Enzo's ``density``, mean the file's field). An :class:`Image` is a
float32 ``(height, width, 4)`` numpy array over the library's own buffer
(no copy), row 0 at the top, with the frame's ``telemetry`` and the
``camera`` (the :class:`View`) it was made with.
"""

import os
import tempfile

import numpy as np

from . import _brickcast
from .errors import FileError, InputError

View = _brickcast.View


def _per_channel(tf):
    """Whether a render through ``tf`` takes an exposure per channel: ``--tf
    projection`` text, each channel another field in its own units (the
    CLI's rule)."""
    return isinstance(tf, str) and tf.split()[:1] == ["projection"]


def _check_output(path, dataset):
    """Refuse to write over the dataset a picture was made from."""
    path = os.fspath(path)
    if dataset and os.path.exists(path) and os.path.exists(dataset) and os.path.samefile(path, dataset):
        raise FileError(f"{path}: is the dataset this image was made from; not overwritten")
    return path


class _Picture(np.ndarray):
    """What Image and Projection share: metadata that follows views of the array."""

    _meta = ("telemetry", "camera", "dataset", "header", "per_channel")

    def __array_finalize__(self, obj):
        for k in self._meta:
            setattr(self, k, getattr(obj, k, None))

    def _repr_png_(self):
        """PNG bytes (Jupyter's display)."""
        with tempfile.TemporaryDirectory() as d:
            p = os.path.join(d, "image.png")
            self.write_png(p)
            with open(p, "rb") as f:
                return f.read()

    def save(self, filename):
        """Write by extension: ``.npy`` (the values as they are), ``.png``,
        and ``.exr`` (renders) or ``.fits`` (projections)."""
        filename = _check_output(filename, self.dataset)
        ext = os.path.splitext(filename)[1].lower()
        if ext == ".npy":
            d = os.path.dirname(os.path.abspath(filename))
            if not os.path.isdir(d):
                raise FileError(f"{filename}: directory {d} does not exist")
            # Written beside, then renamed: the file appears only complete.
            fd, tmp = tempfile.mkstemp(dir=d, suffix=".npy.part")
            try:
                with os.fdopen(fd, "wb") as f:
                    np.save(f, np.asarray(self))
                os.replace(tmp, filename)
            except BaseException:
                if os.path.exists(tmp):
                    os.unlink(tmp)
                raise
        elif ext == ".png":
            self.write_png(filename)
        else:
            self._save_other(filename, ext)


class Image(_Picture):
    """A render: float32 ``(height, width, 4)`` RGBA, row 0 at the top."""

    def write_png(self, filename, sigma_clip=None, scale=None, bits16=False, display="hue"):
        """brickcast's PNG: opaque RGB on black, scaled by ``scale`` or by
        yt's ``max(rgb * alpha)`` (or ``mean + sigma_clip std`` of the
        non-zero values); 16 bits a channel with ``bits16``. ``display``
        "hue" (the default) dims a colour above 0.8 of the exposure as a
        whole, keeping its hue; "clip" clips each channel (yt's). A render
        through ``--tf projection`` text takes an exposure per channel (each
        channel is another field), as ``brickcast render`` does; ``scale``
        may then be three values."""
        filename = _check_output(filename, self.dataset)
        scales = None
        if scale is not None and np.ndim(scale) == 1:
            scales, scale = tuple(float(s) for s in scale), None
        _brickcast.write_rgba(
            filename, np.ascontiguousarray(self, dtype=np.float32), "png", sigma_clip, scale, bits16, display,
            per_channel=bool(self.per_channel), scales=scales,
        )

    def _save_other(self, filename, ext):
        if ext == ".exr":
            _brickcast.write_rgba(filename, np.ascontiguousarray(self, dtype=np.float32), "exr")
        else:
            raise InputError(f"{filename}: an Image saves as .npy, .png or .exr")


class Projection(_Picture):
    """A projection: float64 ``(height, width)``, row 0 at the top;
    ``header`` says what it is (field, weight, method, view, units)."""

    def write_png(self, filename, cmap="inferno"):
        """Through ``cmap``, log-scaled when the positive values span over a decade."""
        filename = _check_output(filename, self.dataset)
        _brickcast.write_values(filename, np.ascontiguousarray(self, dtype=np.float64), "png", self.header, cmap)

    def _save_other(self, filename, ext):
        if ext in (".fits", ".fit"):
            _brickcast.write_values(filename, np.ascontiguousarray(self, dtype=np.float64), "fits", self.header)
        else:
            raise InputError(f"{filename}: a Projection saves as .npy, .png or .fits")


class Scene:
    """A dataset prepared once (collective under MPI): this rank's part of
    ``fields`` read and its bricks built. ``no_ghost=True`` is yt's per-grid
    vertex centring; the default, False, gives seamless bricks."""

    def __init__(self, dataset, fields, log_fields=None, no_ghost=False, brick_size=None):
        self.dataset = dataset
        self._path = getattr(dataset, "_path", None)
        self._sc = _brickcast.Scene(dataset._ds, list(fields), log_fields, no_ghost=no_ghost, brick_size=brick_size)

    def render(self, view=None, tf=None, **options):
        """An :class:`Image` of ``view`` (a :class:`View`; None: the
        default) through ``tf``: a ``ColorTransferFunction`` (with
        ``field=`` and ``log=`` options), a ``MultiVariate``, ``brickcast
        render --tf`` text (``bounds=``, ``grey_opacity=``), or None (the
        default layers). Options, with the CLI's defaults: ``sub_samples``
        (5), ``path_unit`` ("code"), ``light=(dir, rgb)``, ``yt_light``,
        ``early_termination`` (1e-7; None: off), ``preintegrate`` (False:
        pre-integrated segments for a colour transfer function without
        light), ``domain``, ``grids``, ``line_alpha``. None on ranks other
        than 0."""
        if view is not None and not isinstance(view, View):
            raise InputError(f"render: view must be a brickcast.View, not {type(view).__name__}")
        arr, tel = self._sc.render(tf, view, **options)
        if arr is None:
            return None
        img = arr.view(Image)
        img.telemetry, img.camera, img.dataset = tel, view, self._path
        img.per_channel = _per_channel(tf)
        return img

    def project(self, view=None, field=None, weight=None, method="integrate", interpolate=None):
        """A :class:`Projection` of ``field`` (default the first prepared
        one) through ``view``: the exact line integral of the cells
        (``weight``: the weighted mean along the ray), ``method="max"`` or
        ``"min"``, or with ``interpolate=n`` the integral of the trilinear
        interpolant at n samples per cell. None on ranks other than 0."""
        if view is not None and not isinstance(view, View):
            raise InputError(f"project: view must be a brickcast.View, not {type(view).__name__}")
        if field is None:
            field = self.fields[0]
        arr, tel, header = self._sc.project(field, view, weight=weight, method=method, interpolate=interpolate)
        if arr is None:
            return None
        p = arr.view(Projection)
        p.telemetry, p.camera, p.dataset = tel, view, self._path
        p.header = dict(header, field=field, weight=weight, dataset=self._path or "")
        return p

    def movie(self, view=None, tf=None, frames=36, orbit=None, zoom=None, keyframes=None, **options):
        """A :class:`Movie` of ``frames`` views from ``view``: an ``orbit``
        (degrees over the movie about the view's up axis through its focus;
        360 loops without repeating a frame), a ``zoom`` (the last frame
        zoomed by this factor) and/or a keyframed path (``keyframes``:
        :class:`Keyframe` s or ``(t, position, focus, up, fov)`` tuples;
        Catmull-Rom positions and focuses, slerped orientations), as
        ``brickcast movie`` makes them. ``tf`` and ``options`` are
        :meth:`render`'s. Frames are rendered as the movie is iterated
        (collective under MPI: iterate it on every rank)."""
        if view is not None and not isinstance(view, View):
            raise InputError(f"movie: view must be a brickcast.View, not {type(view).__name__}")
        keys = None
        if keyframes is not None:
            keys = [tuple(k) if not isinstance(k, Keyframe) else k.astuple() for k in keyframes]
        m = self._sc.movie(tf, view, frames=int(frames), orbit=orbit, zoom=zoom, keyframes=keys, **options)
        return Movie(m, self._path, _per_channel(tf))

    @property
    def fields(self):
        return list(self._sc.fields)

    def add_fields(self, fields, log_fields=None):
        """Build the fields the scene lacks (a read); the rest are kept."""
        self._sc.add_fields(list(fields), log_fields)

    def extrema(self, field):
        """``(min, max, smallest positive)`` of a prepared field, over all ranks."""
        return self._sc.extrema(field)

    def telemetry(self):
        """What preparing did: ``builds``, ``bytes_read`` (this rank), ``bricks``."""
        return self._sc.telemetry()

    @property
    def rank(self):
        """``(rank, number of ranks)``."""
        return self._sc.rank


class Keyframe:
    """A camera pose at time ``t`` on a movie's path: the eye at
    ``position`` looking at ``focus`` with ``up`` towards the top, and a
    field of view ``fov`` (degrees; central lenses)."""

    def __init__(self, t, position, focus, up=(0.0, 0.0, 1.0), fov=60.0):
        self.t, self.fov = float(t), float(fov)
        self.position, self.focus, self.up = (tuple(float(x) for x in v) for v in (position, focus, up))

    def astuple(self):
        return (self.t, self.position, self.focus, self.up, self.fov)

    def __repr__(self):
        return f"Keyframe(t={self.t}, position={self.position}, focus={self.focus}, up={self.up}, fov={self.fov})"


class Movie:
    """A movie's frames: iterate for :class:`Image` s (None on ranks other
    than 0), one rendered per step; or :meth:`save` them all."""

    def __init__(self, inner, dataset, per_channel=False):
        self._m, self._dataset, self._per_channel = inner, dataset, per_channel

    def __len__(self):
        return len(self._m)

    def __iter__(self):
        for arr, tel in self._m:
            if arr is None:
                yield None
                continue
            img = arr.view(Image)
            img.telemetry, img.dataset, img.per_channel = tel, self._dataset, self._per_channel
            yield img

    def save(self, png, raw=None, mp4=None, fps=30.0, scale=None, frame_exposure=False, sigma_clip=None):
        """Render every frame and write it as ``png % i`` (a pattern such
        as ``frames/frame_%04d.png``; its directory must exist) and, with
        ``raw``, ``raw % i`` (.npy); then, with ``mp4``, encode the PNGs
        with ffmpeg (False when ffmpeg is not on the PATH: the command is
        printed). Every frame has one exposure, as in ``brickcast movie``:
        ``scale``, or else the largest of the frames' own (yt's
        ``max(rgb * alpha)``, or ``mean + sigma_clip std``), so the movie
        does not flicker; the rendered frames wait in a temporary directory
        beside the PNGs until all are done. ``frame_exposure=True`` gives
        each frame its own. Returns the number of frames written (0 on
        ranks other than 0)."""
        for pattern in (png, raw):
            if pattern is not None:
                try:
                    pattern % 0
                except TypeError:
                    raise InputError(f"{pattern}: needs one frame number pattern such as frame_%04d.png") from None
        if mp4 is not None and not (0 < float(fps) <= 1000):
            raise InputError(f"fps {fps}: must be in (0, 1000]")
        if mp4 is not None:
            mp4 = _check_output(mp4, self._dataset)
        n = 0
        if scale is not None or frame_exposure:
            for i, img in enumerate(self):
                if img is None:
                    continue
                img.write_png(png % i, sigma_clip=sigma_clip, scale=scale)
                if raw is not None:
                    img.save(raw % i)
                n += 1
        else:
            import os
            import tempfile

            with tempfile.TemporaryDirectory(dir=os.path.dirname(os.path.abspath(png % 0)), prefix=".brickcast-movie-") as held:
                k, frames = np.zeros(3), []
                for i, img in enumerate(self):
                    if img is None:
                        continue
                    if raw is not None:
                        img.save(raw % i)
                    a = np.ascontiguousarray(img, dtype=np.float32)
                    if self._per_channel:
                        k = np.maximum(k, _brickcast.display_scales(a, sigma_clip))
                    else:
                        k = np.maximum(k, _brickcast.display_scale(a, sigma_clip))
                    f = os.path.join(held, f"{i}.npy")
                    np.save(f, np.asarray(img))
                    frames.append((i, f, img.telemetry))
                for i, f, tel in frames:
                    img = np.load(f).view(Image)
                    img.telemetry, img.dataset, img.per_channel = tel, self._dataset, self._per_channel
                    scale = tuple(k) if self._per_channel else (k[0] if k[0] > 0 else None)
                    img.write_png(png % i, scale=scale, sigma_clip=sigma_clip)
                    n += 1
        if mp4 is not None and n:
            _brickcast.make_mp4(png, mp4, float(fps))
        return n
