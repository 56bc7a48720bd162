"""Scene files (docs/scene.md) from Python: the TOML files of ``brickcast
render --scene`` and ``brickcast movie --scene``.

``read_scene(path)`` parses one exactly as the CLI does (the same checks,
the same one-line errors naming the key and its line) into a
:class:`SceneSettings`, which renders it from Python; ``dump_scene`` writes
the scene of a native render, which ``brickcast render --scene`` renders
bit for bit the same.
"""

import os

from . import _brickcast
from .errors import InputError
from .native import Keyframe, View


class SceneSettings:
    """A scene file's settings: ``dataset``, ``field``, ``log``, ``bounds``,
    ``tf`` (``--tf`` text) or ``tf_file``, ``grey_opacity``, ``no_ghost``,
    ``brick_size``, ``view`` (a :class:`View`), ``sub_samples``,
    ``path_unit``, ``light``, ``early_termination``, ``preintegrate``, the annotations, the
    outputs (``output``, ``raw``, ``exr``) and, for a movie, ``movie``
    (``frames``, ``orbit``, ``zoom``, ``fps``, ``mp4``, ``keyframes``)."""

    def __init__(self, path, d):
        self.path = path
        self.__dict__.update(d)

    def __repr__(self):
        return f"<brickcast SceneSettings {self.path}: {self.dataset} {self.view!r}>"

    def transfer_function(self):
        """What ``Scene.render`` takes: a ``MultiVariate`` for a ``tf_file``,
        else the ``--tf`` text (None: the default layers)."""
        if self.tf_file is not None:
            return _brickcast.MultiVariate.from_file(self.tf_file)
        return self.tf

    def options(self):
        """The frame options of ``Scene.render`` (and ``movie``)."""
        o = dict(
            field=self.field,
            log=self.log,
            bounds=self.bounds,
            grey_opacity=self.grey_opacity,
            sub_samples=self.sub_samples,
            path_unit=self.path_unit,
            light=self.light,
            yt_light=self.yt_light,
            early_termination=self.early_termination,
            preintegrate=self.preintegrate,
            domain=self.domain,
            grids=self.grids,
            line_alpha=self.line_alpha,
        )
        if self.tf_file is not None:
            # A multivariate function names its own fields and scalings.
            for k in ("field", "log", "bounds", "grey_opacity"):
                o.pop(k)
        return o

    def load(self):
        """The dataset, opened (``brickcast.load``)."""
        from .ytapi import load

        return load(self.dataset)

    def prepare(self, ds=None):
        """A :class:`brickcast.Scene` of the scene's field (the dataset's
        first without one), seamless unless ``no_ghost``."""
        ds = ds if ds is not None else self.load()
        field = self.field if self.field is not None else ds.field_list[0]
        return ds.scene([field], log_fields=[self.log], no_ghost=self.no_ghost, brick_size=self.brick_size)

    def render(self, scene=None):
        """The scene's image (an :class:`Image` on rank 0), from ``scene`` (a
        prepared :class:`brickcast.Scene`; default: prepared now)."""
        if self.stereo is not None:
            raise InputError(f"{self.path}: stereo scenes render with `brickcast render --scene` only")
        sc = scene if scene is not None else self.prepare()
        return sc.render(self.view, self.transfer_function(), **self.options())

    def movie(self, scene=None):
        """The scene's :class:`Movie` (a movie scene file)."""
        m = getattr(self, "movie_settings", None)
        if m is None:
            raise InputError(f"{self.path}: not a movie scene (read it with command='movie')")
        sc = scene if scene is not None else self.prepare()
        return sc.movie(
            self.view,
            self.transfer_function(),
            frames=m["frames"],
            orbit=m["orbit"],
            zoom=m["zoom"],
            keyframes=m["keyframes"] or None,
            **self.options(),
        )


def read_scene(path, command=None, dataset=None):
    """The settings of scene file ``path`` for ``command`` ("render" or
    "movie"; default: "movie" when the file has a ``[movie]`` table);
    ``dataset`` (a path) is what the CLI's DATASET beside ``--scene`` is:
    needed when the file names none, and it overrides the file's."""
    path = os.fspath(path)
    if command is None:
        try:
            with open(path, encoding="utf-8", errors="replace") as f:
                command = "movie" if any(line.strip().startswith("[movie") for line in f) else "render"
        except OSError:
            command = "render"  # the library names the missing file
    dataset = getattr(dataset, "_path", dataset)
    d = _brickcast.read_scene(path, command, None if dataset is None else os.fspath(dataset))
    d["movie_settings"] = d.pop("movie", None)
    return SceneSettings(path, d)


def _csv(v):
    return ",".join(repr(float(x)) for x in v)


def dump_scene(
    path,
    dataset,
    view=None,
    tf=None,
    field=None,
    log=None,
    bounds=None,
    grey_opacity=False,
    no_ghost=False,
    sub_samples=5,
    path_unit="code",
    early_termination=1e-7,
    preintegrate=False,
    frames=None,
    orbit=None,
    zoom=None,
    keyframes=None,
):
    """Write the scene file of a native render (or, with ``frames``, a
    movie): ``dataset`` (a path or a loaded dataset), ``view``, ``tf`` (the
    ``--tf`` text, or None), and the options of ``Scene.render``. Checked
    as the CLI checks its flags; written through a temporary file renamed
    into place, never over the dataset. ``brickcast render --scene PATH``
    then renders what ``Scene.render`` does."""
    dataset = getattr(dataset, "_path", dataset)
    if tf is not None and not isinstance(tf, str):
        raise InputError(
            f"dump_scene: tf must be --tf text (a scene file holds text), not {type(tf).__name__}; "
            "a multivariate function goes in a TOML file (tf_file)"
        )
    args = [os.fspath(dataset)]
    v = view if view is not None else View()
    if v.eye_offset != 0.0:
        raise InputError("dump_scene: a view with an eye_offset (one stereo eye) has no scene-file form")
    if v.center is not None:
        args += ["--center", _csv(v.center)]
    args += ["--normal", _csv(v.normal), "--north", _csv(v.north), "--lens", v.lens]
    if v.width is not None:
        args += ["--width", _csv(v.width)]
    if v.depth is not None:
        args += ["--depth", repr(float(v.depth))]
    args += ["--resolution", f"{v.resolution[0]}x{v.resolution[1]}"]
    if v.fov is not None:
        args += ["--fov", repr(float(v.fov))]
    if v.position is not None:
        args += ["--position", _csv(v.position)]
    if v.near is not None:
        args += ["--near", repr(float(v.near))]
    if v.far is not None:
        args += ["--far", repr(float(v.far))]
    if v.yt_lens:
        args += ["--yt-lens"]
    if field is not None:
        args += ["--field", str(field)]
    if log is not None:
        args += ["--log" if log else "--linear"]
    if bounds is not None:
        args += ["--bounds", _csv(bounds)]
    if tf is not None:
        args += ["--tf", tf]
    if grey_opacity:
        args += ["--grey-opacity"]
    if no_ghost:
        args += ["--no-ghost"]
    args += ["--samples-per-cell", str(int(sub_samples)), "--path-unit", path_unit]
    if early_termination is None:
        args += ["--no-early-termination"]
    elif early_termination != 1e-7:
        args += ["--termination", repr(float(early_termination))]
    if preintegrate:
        args += ["--preintegrate"]
    command = "render"
    keys = None
    if frames is not None:
        command = "movie"
        args += ["--frames", str(int(frames))]
        if orbit is not None:
            args += ["--orbit", repr(float(orbit))]
        if zoom is not None:
            args += ["--zoom", repr(float(zoom))]
        if keyframes is not None:
            keys = [k.astuple() if isinstance(k, Keyframe) else tuple(k) for k in keyframes]
    elif orbit is not None or zoom is not None or keyframes is not None:
        raise InputError("dump_scene: orbit, zoom and keyframes belong to a movie: give frames too")
    _brickcast.dump_scene(os.fspath(path), command, args, keys)
