"""yt 4.4.3's old lens cameras (``yt.visualization.volume_rendering.old_camera``)
on brickcast's lenses, each returning yt's own array.

A yt script that uses them runs with ``import brickcast as yt`` (and
``old_camera as oc`` replaced by ``brickcast as oc``)::

    cam = oc.PerspectiveCamera(eye, normal, (0.9, 0.9, 0.75), 96, transfer_function=tf, ds=ds)
    im = cam.snapshot("persp.png")

Each camera renders through the library's lens with ``yt_lens=True``, which
makes yt's own rays ray for ray (yt's pixel grids, ray lengths and origins;
``lenses::lens_rays_match_yt`` checks them to 1e-15 code length), then puts
the standard image S (row 0 at the top, docs/conventions.md) into yt's index
order for that camera. ``dt`` is measured in units of each ray's length, as
yt measures it (``path_unit="depth"``).

| yt camera | brickcast lens | yt's array ``O`` from S |
|---|---|---|
| ``PerspectiveCamera`` | ``perspective`` | ``O = S[:, ::-1].swapaxes(0, 1)`` |
| ``FisheyeCamera`` | ``fisheye`` | ``O = S[:, ::-1].swapaxes(0, 1)``, alpha 0 (not grey) |
| ``SphericalCamera`` | ``spherical`` | ``O = S[:, ::-1].swapaxes(0, 1)`` |
| ``StereoSphericalCamera`` | ``spherical``, two eyes | ``O = [H_left, H_right]`` side by side on axis 1, ``H = S[::-1, ::-1].swapaxes(0, 1)`` |
| ``StereoPairCamera.split()`` | two plane-parallel ``Camera`` s | the old Camera's ``O = S.swapaxes(0, 1)`` |

Where brickcast does not follow yt (see docs/cameras.md, "yt-compatible
rays"): the compositing order is physical (front to back along each ray),
while yt composites the non-plane lenses in an order that is not; so grey
(``grey_opacity=True``) renders with the perspective, fisheye and spherical
cameras are brickcast's physical image, not yt's. Non-grey ones are yt's
(their result does not depend on the order). Lighting (``use_light``) is
refused on these lenses for the same reason. ``SphericalCamera`` works (yt
4.4.3's crashes: its sampler arguments lack ``volume_method``).
"""

import numpy as np

from .errors import InputError
from .ytapi import Camera, rotation_matrix

_YT_LENS = "yt 4.4.3 composites non-plane lenses in an order brickcast does not reproduce"


class _CentralCamera(Camera):
    """A camera whose rays leave one eye (yt's ``center``): shared refusals."""

    def __init__(self, *args, **kwargs):
        Camera.__init__(self, *args, **kwargs)
        self._light()

    def _light(self):
        if self.use_light:
            raise InputError(f"{type(self).__name__}: use_light=True is not supported ({_YT_LENS})")
        return None

    def _no_lines(self, *args, **kwargs):
        raise InputError(f"{type(self).__name__}: draw_box, draw_domain and draw_grids are not supported for this lens")

    draw_box = draw_domain = draw_grids = _no_lines


class PerspectiveCamera(_CentralCamera):
    """yt's ``PerspectiveCamera(center, normal_vector, width, resolution, ...)``,
    the old ``Camera``'s signature: the eye **at** ``center``, looking along
    ``+normal_vector``.

    ``width = (W0, W1, W2)`` is an image plane W0 x W1 at distance W2 along
    the normal (a scalar is all three). yt's ray of pixel ``(i, j)`` runs from
    the eye to that plane:
    ``v = W0 (i/(Nx-1) - 1/2) east + W1 (j/(Ny-1) - 1/2) north + W2 normal``,
    so the outer pixel centres lie on the plane's edges and nothing beyond
    the plane is rendered. ``dt`` is in units of each ray's length.

    brickcast's lens: ``perspective`` with ``yt_lens=True``, ``position`` the
    eye, ``normal`` yt's normal, ``width (W0, W1)``, ``depth W2``. The
    standard image S is the pinhole view with north up; ``snapshot``
    returns yt's array ``O = S[:, ::-1].swapaxes(0, 1)`` (yt's docstring
    warns of "a left-handed coordinate system": its PNG is S mirrored).
    """

    def _view(self):
        from . import _brickcast

        w = self.width
        return _brickcast.View(
            position=tuple(self.center),
            normal=tuple(self.normal_vector),
            north=tuple(self.north_vector),
            width=(w[0], w[1]),
            depth=w[2],
            resolution=(int(self.resolution[0]), int(self.resolution[1])),
            lens="perspective",
            yt_lens=True,
        )

    def _to_yt(self, s):
        return s[:, ::-1].swapaxes(0, 1)

    def yaw(self, theta, rot_center):
        """yt's perspective yaw: turn the eye by ``theta`` radians about the
        north axis through ``rot_center`` and look at ``rot_center``."""
        rot_center = np.asarray(rot_center, dtype=np.float64).reshape(3)
        R = rotation_matrix(theta, self.unit_vectors[1])
        eye = R @ (self.center - rot_center) + rot_center
        normal = rot_center - eye
        self.switch_view(normal_vector=normal / np.sqrt((normal**2).sum()), center=eye)


class StereoPairCamera(Camera):
    """yt's ``StereoPairCamera(original_camera, relative_separation=0.005)``:
    ``split()`` returns the two plain old :class:`Camera` s of a stereo pair
    (left, right). It renders nothing itself.

    For the original's unit vectors ``(e, u, n)``, width ``(W0, W1, W2)`` and
    centre ``c``, yt gives both the same centre, width, resolution, transfer
    function, fields, log_fields and sub_samples, the normals
    ``0.5 W2 n + 0.5 s W0 u`` (left) and ``0.5 W2 n - 0.5 s W0 u`` (right)
    (``s`` the relative separation), and ``north_vector = e``: two
    plane-parallel views tilted by ``+-atan(s W0 / W2)`` about ``e``, their
    images turned 90 degrees from the original's. As in yt, ``no_ghost`` and
    ``use_light`` are not passed on (the defaults True and False).

    brickcast's lens: each is the ``plane-parallel`` old Camera (mapping
    ``old``, its own normal and north).
    """

    def __init__(self, original_camera, relative_separation=0.005):
        self.original_camera = original_camera
        self.relative_separation = relative_separation

    def split(self):
        """``(left_camera, right_camera)``, as yt 4.4.3's ``split``."""
        oc = self.original_camera
        if isinstance(oc, (FisheyeCamera, StereoPairCamera)) or not isinstance(oc, Camera):
            raise InputError(f"StereoPairCamera: original_camera must be an old Camera with a normal, not {type(oc).__name__}")
        e, u, n = oc.unit_vectors
        c = np.asarray(oc.center, dtype=np.float64)
        wx, wy, wz = oc.width
        front = c + 0.5 * wz * n
        half = 0.5 * float(self.relative_separation) * wx * u
        return tuple(
            Camera(
                c,
                front + sign * half - c,
                oc.width,
                oc.resolution,
                oc.transfer_function,
                north_vector=e,
                fields=oc.fields,
                log_fields=oc.log_fields,
                sub_samples=oc.sub_samples,
                ds=oc.ds,
            )
            for sign in (1.0, -1.0)
        )

    def snapshot(self, *args, **kwargs):
        raise InputError("StereoPairCamera: snapshot the two cameras of split() instead")


def _rotation(rotation):
    """yt's fisheye ``rotation`` as a 3x3 array, refused unless it is a proper
    rotation (orthonormal rows, determinant +1: the only ones a lens with a
    normal and a north can reproduce)."""
    if rotation is None:
        return np.eye(3)
    R = np.asarray(rotation, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise InputError(f"FisheyeCamera: rotation must be a 3x3 matrix of finite numbers, got shape {R.shape}")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise InputError("FisheyeCamera: rotation must be a proper rotation (orthonormal rows, determinant +1)")
    return R


class FisheyeCamera(_CentralCamera):
    """yt's ``FisheyeCamera(center, radius, fov, resolution, transfer_function=None,
    fields=None, sub_samples=5, log_fields=None, volume=None, ds=None,
    no_ghost=False, rotation=None, use_light=False)``: an angular fisheye of
    ``fov`` degrees from the eye at ``center``, ``resolution`` x
    ``resolution`` pixels (one int).

    yt's ray ``(i, j)``: ``px = 2i/N - 1``, ``py = 2j/N - 1`` (no half-pixel
    offset), ``theta = hypot(px, py) fov/2``, local direction
    ``(sin theta cos phi, sin theta sin phi, cos theta)`` turned into the world
    by the rows of ``rotation`` (default the identity: looking along +z), of
    length ``radius``. Past ``hypot = 1.01`` the ray has length 0 and samples
    the eye's own cell (yt's faint corners, reproduced). As in yt, the alpha
    channel stays 0 unless the transfer function has grey opacity.

    brickcast's lens: ``fisheye`` with ``yt_lens=True``, ``position`` the eye,
    ``normal = rotation[2]``, ``north = rotation[1]``, ``depth = radius``. So
    ``rotation`` must be a proper rotation (``rotation[0] = rotation[1] x
    rotation[2]``). ``snapshot`` returns ``O = S[:, ::-1].swapaxes(0, 1)``.
    It has no normal: the motions (``rotate``, ``zoom``, ...) are refused, as
    yt's fail.
    """

    def __init__(
        self,
        center,
        radius,
        fov,
        resolution,
        transfer_function=None,
        fields=None,
        sub_samples=5,
        log_fields=None,
        volume=None,
        ds=None,
        no_ghost=False,
        rotation=None,
        use_light=False,
    ):
        if ds is None:
            raise InputError("FisheyeCamera: needs ds=")
        if volume is not None:
            raise InputError("FisheyeCamera: volume= is not supported by brickcast")
        if use_light:
            raise InputError("FisheyeCamera: use_light=True is not supported (yt 4.4.3's fails: it has no orienter)")
        if isinstance(resolution, (tuple, list, np.ndarray)) or not isinstance(resolution, (int, np.integer)) or resolution < 2:
            raise InputError(f"FisheyeCamera: resolution must be a single whole number of at least 2, got {resolution!r}")
        self.ds = ds
        self.use_light = False
        self.light_dir = None
        self.light_rgba = None
        self.rotation_matrix = _rotation(rotation)
        self.no_ghost = bool(no_ghost)
        self.center = np.array(center, dtype=np.float64).reshape(3)
        self.radius = ds._code_length(radius, "radius")
        self.fov = float(fov)
        self.resolution = int(resolution)
        self.transfer_function = transfer_function
        self.fields = list(fields) if fields is not None else ["density"]
        # yt's default: each field's take_log.
        self.log_fields = list(log_fields) if log_fields is not None else [ds.units.take_log(f) for f in self.fields]
        self.sub_samples = int(sub_samples)

    def _view(self):
        from . import _brickcast

        R = _rotation(self.rotation_matrix)
        return _brickcast.View(
            position=tuple(self.center),
            normal=tuple(R[2]),
            north=tuple(R[1]),
            depth=float(self.radius),
            fov=float(self.fov),
            resolution=(self.resolution, self.resolution),
            lens="fisheye",
            yt_lens=True,
        )

    def _to_yt(self, s):
        o = s[:, ::-1].swapaxes(0, 1).astype(np.float64)
        if not getattr(self.transfer_function, "grey_opacity", False):
            # yt's FisheyeCamera.finalize_image never sets alpha to 1.
            o[:, :, 3] = 0.0
        return o

    def _no_motion(self, *args, **kwargs):
        raise InputError("FisheyeCamera: has no normal or width to move (set center, rotation or radius instead)")

    switch_view = rotate = pitch = yaw = roll = zoom = _no_motion


class SphericalCamera(_CentralCamera):
    """yt's ``SphericalCamera(center, normal_vector, width, resolution, ...)``
    (the old ``Camera``'s signature): an equirectangular all-sky view from
    the eye at ``center``, the image centre towards ``normal_vector``, north
    up, rays of length ``width[0]``; 2:1 resolutions are the natural ones.

    As yt's, it casts ``(Nx+2) x (Ny+2)`` rays at longitudes
    ``-pi + 2 pi i/(Nx+1)`` and latitudes ``-pi/2 + pi j/(Ny+1)`` and crops the
    outer ones (the poles and the seam), and ``resolution`` reads
    ``(Nx+2, Ny+2)`` after construction (yt's attribute). yt 4.4.3's own
    camera crashes (its sampler arguments lack ``volume_method``); this is
    the one with that argument inserted, which the reference renders.

    brickcast's lens: ``spherical`` with ``yt_lens=True``, ``position`` the
    eye, ``depth = width[0]``. ``snapshot`` returns
    ``O = S[:, ::-1].swapaxes(0, 1)``, shape ``(Nx, Ny, 4)``.
    """

    def __init__(self, *args, **kwargs):
        _CentralCamera.__init__(self, *args, **kwargs)
        self.resolution = np.asarray(self.resolution) + 2

    def _image_resolution(self):
        nx, ny = (int(r) - 2 for r in self.resolution)
        if nx < 1 or ny < 1:
            raise InputError(f"{type(self).__name__}: resolution {tuple(self.resolution)} leaves no pixels (yt crops 2)")
        return nx, ny

    def _view(self, eye_offset=0.0):
        from . import _brickcast

        return _brickcast.View(
            position=tuple(self.center),
            normal=tuple(self.normal_vector),
            north=tuple(self.north_vector),
            depth=self.width[0],
            resolution=self._image_resolution(),
            lens="spherical",
            yt_lens=True,
            eye_offset=eye_offset,
        )

    def _to_yt(self, s):
        return s[:, ::-1].swapaxes(0, 1)


class StereoSphericalCamera(SphericalCamera):
    """yt's ``StereoSphericalCamera(center, normal_vector, width, resolution,
    ..., disparity=0.0)``: two :class:`SphericalCamera` views, the left and
    right eyes side by side on axis 1 of one array of shape ``(Nx, 2 Ny, 4)``.

    yt offsets the eye of the ray at longitude ``lam`` by
    ``+-disparity (-sin lam, cos lam, 0)`` in **world** x, y, z (+ for the
    left image), not rotated with the camera, so it is perpendicular to the
    view only for normal +x and north +z. ``disparity <= 0`` becomes
    ``width[0]/1000``. Unlike the other cameras yt's ``snapshot`` does not
    flip the image.

    brickcast's lens: ``spherical`` with ``yt_lens=True`` rendered twice,
    ``eye_offset = -disparity`` (left) and ``+disparity`` (right), the same
    offsets as ``brickcast render --stereo pair --eye-separation
    2*disparity``. Each half is ``H = S[::-1, ::-1].swapaxes(0, 1)``.
    """

    def __init__(self, *args, **kwargs):
        disparity = kwargs.pop("disparity", 0.0)
        SphericalCamera.__init__(self, *args, **kwargs)
        self.disparity = self.ds._code_length(disparity, "disparity")
        if not self.disparity > 0.0:
            self.disparity = self.width[0] / 1000.0

    def _to_yt(self, s):
        return s[::-1, ::-1].swapaxes(0, 1)

    def snapshot(self, fn=None, clip_ratio=None, double_check=False, num_threads=0, transparent=False):
        """Render both eyes: yt's float64 array ``[left | right]`` of shape
        ``(Nx, 2 Ny, 4)`` (rank 0; None on other ranks), written as a PNG to
        ``fn`` when given."""
        d = float(self.disparity)
        # yt's left image has its eyes at +d (-sin lam, cos lam, 0): the
        # library's eye_offset -d.
        halves = [self._render(self._view(eye_offset=off)) for off in (-d, d)]
        if halves[0] is None:
            return None
        return self._finish(np.hstack([self._to_yt(h) for h in halves]), fn, transparent)


__all__ = ["FisheyeCamera", "PerspectiveCamera", "SphericalCamera", "StereoPairCamera", "StereoSphericalCamera"]
