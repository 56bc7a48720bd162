"""yt 4.4.3's old lens cameras (``brickcast.cameras``) against yt's own
arrays: each reference's recorded yt calls run as they are, with brickcast
standing in for yt, and return yt's float64 array in yt's index order.

The references are ``../shared/reference/yt-seed/<name>.npy`` (float32
copies of yt's ``snapshot``); their README gives the mappings and what yt
4.4.3 cannot run (its ``SphericalCamera`` segfaults: the reference is yt's
with one argument inserted, which is what brickcast's does unpatched).
"""

import json
import re

import numpy as np
import pytest

import brickcast
import brickcast.cameras
from brickcast.errors import InputError
from conftest import shared

SEED = "reference/yt-seed"
LENS_REFERENCES = [
    "amr3_perspective_rgba",
    "amr3_fisheye_rgba",
    "amr3_spherical_rgba",
    "amr3_stereospherical_rgba",
    "amr3_stereopair_left_rgba",
    "amr3_stereopair_right_rgba",
]
OLD_CAMERA_IMPORT = "from yt.visualization.volume_rendering import old_camera as oc"


def params(name):
    return json.loads(shared(f"{SEED}/{name}_params.json").read_text())


def brickcast_calls(name, p):
    """The reference's ``yt_calls`` with the old_camera import pointed at
    brickcast, and (spherical only) the class patching yt's crash removed:
    brickcast's ``SphericalCamera`` needs no patch."""
    src = "\n".join(p["yt_calls"])
    assert src.count(OLD_CAMERA_IMPORT) == 1, name
    src = src.replace(OLD_CAMERA_IMPORT, "import brickcast as oc")
    patched = re.compile(r"^class PatchedSphericalCamera\(oc\.SphericalCamera\):.*\n(?:[ \t]+.*\n)+", re.M)
    if name == "amr3_spherical_rgba":
        src, n = patched.subn("", src)
        assert n == 1, "the reference's patch class was not found"
        assert src.count("PatchedSphericalCamera(") == 1
        src = src.replace("PatchedSphericalCamera(", "oc.SphericalCamera(")
    assert "PatchedSphericalCamera" not in src and "yt.visualization" not in src
    return src


def run_yt_calls(name):
    """``(O, namespace, params)``: the reference's calls run with
    ``yt = oc = brickcast``."""
    p = params(name)
    ns = {"yt": brickcast, "np": np, "ds": brickcast.load(shared(p["dataset"]))}
    exec(compile(brickcast_calls(name, p), f"{name}_yt_calls", "exec"), ns)
    return ns["O"], ns, p


def errors_to_peak(got, want):
    """Per channel: max |got - want| over that channel's peak |want| (None
    where yt's channel is all zero)."""
    out = []
    for ch in range(4):
        peak = np.abs(want[..., ch]).max()
        out.append(None if peak == 0 else float(np.abs(got[..., ch] - want[..., ch]).max() / peak))
    return out


@pytest.mark.parametrize("name", LENS_REFERENCES)
def test_yt_lens_scripts_give_yts_arrays(name):
    """R, G, B within 1e-5 of each channel's peak, alpha too (where yt's is
    all 0, as the fisheye's, ours is exactly 0); yt's shape and float64."""
    ref = np.load(shared(f"{SEED}/{name}.npy")).astype(np.float64)
    got, _, _ = run_yt_calls(name)
    assert isinstance(got, brickcast.ImageArray)
    assert got.shape == ref.shape, f"{name}: shape {got.shape}, yt's {ref.shape}"
    assert got.dtype == np.float64
    assert np.abs(ref[..., :3]).max() > 1e-3, f"{name}: yt's image is empty?"
    errs = errors_to_peak(np.asarray(got), ref)
    print(f"{name}: max error per channel relative to its peak (R, G, B, A) {errs}")
    # Measured: 6e-8 to 1.2e-7 for the lenses' R, G, B (the float32 copies'
    # rounding); the grey stereo pair 3.8e-7 to 5.1e-7, alpha included.
    for ch, e in enumerate(errs):
        if e is None:
            assert np.all(got[..., ch] == 0.0), f"{name}: channel {ch} is 0 in yt's array, not in ours"
        else:
            assert e < 1e-5, f"{name}: channel {'RGBA'[ch]} differs from yt's by {e:.3e} of its peak"


def test_stereo_pair_split_gives_yts_vectors():
    """``split()``'s normals and norths are those yt's split computed."""
    for eye, k in (("left", 0), ("right", 1)):
        _, ns, p = run_yt_calls(f"amr3_stereopair_{eye}_rgba")
        cam = ns[eye]
        assert type(cam) is brickcast.Camera
        np.testing.assert_allclose(cam.normal_vector, p["normal_vector"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(cam.north_vector, p["north_vector"], rtol=0, atol=1e-12)
        assert cam.no_ghost and not cam.use_light


def test_stereo_spherical_halves_are_the_two_eyes():
    """The two halves differ (the eyes are apart) and each one's
    spherical render from its own eye is that half: swapping the eyes'
    offsets is caught."""
    got, ns, _ = run_yt_calls("amr3_stereospherical_rgba")
    ref = np.load(shared(f"{SEED}/amr3_stereospherical_rgba.npy")).astype(np.float64)
    ny = got.shape[1] // 2
    swapped = np.concatenate([got[:, ny:], got[:, :ny]], axis=1)
    assert max(e for e in errors_to_peak(swapped, ref)[:3]) > 1e-3
    assert ns["cam"].disparity == 0.03


def test_snapshot_writes_yts_png(tmp_path):
    """``snapshot(fn)`` writes the PNG (yt's: ``PNG[r, c] = O[c, r]``, so
    the spherical one is Nx wide and Ny high) and returns the same array."""
    p = params("amr3_spherical_rgba")
    ds = brickcast.load(shared(p["dataset"]))
    tf = brickcast.ColorTransferFunction((-4.5, 0.5))
    tf.add_layers(8, 0.01, mi=-3.75, ma=-0.25, colormap="viridis")
    cam = brickcast.cameras.SphericalCamera([0.42, 0.47, 0.5], [1, 0.3, 0.1], 0.8, (64, 32), transfer_function=tf, ds=ds)
    assert tuple(cam.resolution) == (66, 34), "yt's resolution attribute holds the uncropped size"
    fn = tmp_path / "sph.png"
    im = cam.snapshot(fn=str(fn))
    assert im.shape == (64, 32, 4) and im.dtype == np.float64
    data = fn.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert (int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")) == (64, 32)
    np.testing.assert_array_equal(np.asarray(im), np.asarray(cam.snapshot()))


def test_stereo_spherical_default_disparity_is_yts():
    """``disparity <= 0`` (the default 0) becomes ``width[0]/1000``."""
    ds = brickcast.load("demo")
    cam = brickcast.cameras.StereoSphericalCamera([0.5] * 3, [1, 0, 0], 0.8, (8, 4), ds=ds)
    assert cam.disparity == pytest.approx(0.8 / 1000)


def _amr3():
    return brickcast.load(shared("reference/data/amr3.h5"))


@pytest.mark.parametrize(
    "make, word",
    [
        (lambda ds: brickcast.cameras.FisheyeCamera([0.5] * 3, 0.5, 160, (32, 32), ds=ds), "resolution"),
        (lambda ds: brickcast.cameras.FisheyeCamera([0.5] * 3, 0.5, 160, 32, ds=ds, rotation=np.diag([1.0, 1.0, -1.0])), "rotation"),
        (lambda ds: brickcast.cameras.FisheyeCamera([0.5] * 3, 0.5, 160, 32, ds=ds, rotation=2 * np.eye(3)), "rotation"),
        (lambda ds: brickcast.cameras.FisheyeCamera([0.5] * 3, 0.5, 160, 32, ds=ds, use_light=True), "use_light"),
        (lambda ds: brickcast.cameras.FisheyeCamera([0.5] * 3, 0.5, 160, 32, ds=ds, volume=object()), "volume"),
        (lambda ds: brickcast.cameras.PerspectiveCamera([0.5] * 3, [1, 0, 0], 0.5, 32, ds=ds, use_light=True), "use_light"),
        (lambda ds: brickcast.cameras.SphericalCamera([0.5] * 3, [1, 0, 0], 0.5, (32, 16), ds=ds, use_light=True), "use_light"),
        (lambda ds: brickcast.cameras.StereoPairCamera(brickcast.cameras.FisheyeCamera([0.5] * 3, 0.5, 160, 32, ds=ds)).split(), "original_camera"),
        (lambda ds: brickcast.cameras.StereoPairCamera(brickcast.Camera([0.5] * 3, [1, 0, 0], 0.5, 32, ds=ds)).snapshot(), "split"),
        (lambda ds: brickcast.cameras.FisheyeCamera([0.5] * 3, 0.5, 160, 32, ds=ds).rotate(0.1), "FisheyeCamera"),
        (lambda ds: brickcast.cameras.PerspectiveCamera([0.5] * 3, [1, 0, 0], 0.5, 32, ds=ds).draw_domain(np.zeros((32, 32, 4))), "draw_domain"),
    ],
)
def test_unsupported_arguments_are_refused_in_one_line(make, word):
    ds = brickcast.load("demo")
    with pytest.raises(InputError) as e:
        make(ds)
    msg = str(e.value)
    assert word in msg and "\n" not in msg, msg


def test_ds_arr_is_a_code_length_array():
    ds = _amr3()
    a = ds.arr([0.25, 0.3, 0.3], "code_length")
    assert type(a) is np.ndarray and a.dtype == np.float64
    np.testing.assert_array_equal(a, [0.25, 0.3, 0.3])
    np.testing.assert_allclose(ds.arr([0.5], "unitary"), 0.5 * np.max(ds.domain_width))
    with pytest.raises(InputError):
        ds.arr([1.0], "furlong")


def test_perspective_yaw_turns_the_eye_about_a_point():
    """yt's ``PerspectiveCamera.yaw(theta, rot_center)``: the eye keeps its
    distance from ``rot_center`` and then looks at it; a full turn is the
    identity."""
    ds = brickcast.load("demo")
    cam = brickcast.cameras.PerspectiveCamera([0.1, 0.5, 0.5], [1, 0, 0], 0.5, 16, north_vector=[0, 0, 1], ds=ds)
    rc = np.array([0.5, 0.5, 0.5])
    cam.yaw(np.pi / 2, rc)
    np.testing.assert_allclose(np.linalg.norm(cam.center - rc), 0.4, atol=1e-12)
    np.testing.assert_allclose(cam.normal_vector, (rc - cam.center) / 0.4, atol=1e-12)
    np.testing.assert_allclose(cam.north_vector, [0, 0, 1], atol=1e-12)
    cam.yaw(3 * np.pi / 2, rc)
    np.testing.assert_allclose(cam.center, [0.1, 0.5, 0.5], atol=1e-12)
