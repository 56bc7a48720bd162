"""yt's seed API: the tutorial against yt 4.4.3's own run of it, the old
Camera's orientation and motion against yt's measured values, PNG bytes,
reading once, and errors that leave the interpreter usable."""

import json
import subprocess
import sys

import numpy as np
import pytest

import brickcast
from conftest import REFERENCE, ROOT, SHARED, shared


def rchar():
    with open("/proc/self/io") as f:
        for line in f:
            if line.startswith("rchar:"):
                return int(line.split()[1])
    raise RuntimeError("no rchar in /proc/self/io")


def tutorial_source(dataset, out):
    """The seed's tutorial script with only its import and dataset changed."""
    src = shared("reference/seed-tutorial/tutorial.py").read_text()
    assert src.count("import yt\n") == 1 and "IsolatedGalaxy/galaxy0030/galaxy0030" in src
    src = src.replace("import yt\n", "import brickcast as yt\n")
    src = src.replace('"IsolatedGalaxy/galaxy0030/galaxy0030"', repr(str(dataset)))
    # The outputs go to the test's directory (the script names them bare).
    for name in ("test_rendering.png", "test_rendering_with_domain.png", "test_rendering_with_grids.png"):
        src = src.replace(f"'{name}'", repr(str(out / name)))
    return src


def test_the_seed_tutorial_matches_yt(enzo, tmp_path):
    """The tutorial, with ``import brickcast as yt``, gives yt 4.4.3's image
    (tests/reference/tutorial_DD0018.npy, yt's run of the same script) to
    1e-5 of each channel's peak, and writes its three PNGs."""
    ns = {}
    exec(compile(tutorial_source(enzo, tmp_path), "tutorial.py", "exec"), ns)
    im = np.asarray(ns["im"])
    ref = np.load(REFERENCE / "tutorial_DD0018.npy").astype(np.float64)
    assert im.shape == ref.shape == (256, 256, 4) and im.dtype == np.float64
    for ch in range(3):
        peak = np.abs(ref[:, :, ch]).max()
        assert peak > 0
        err = np.abs(im[:, :, ch] - ref[:, :, ch]).max() / peak
        # Measured: 5.6e-7 to 8.0e-7 (float32 copies); 7.8e-3 with d3's RdBu.
        assert err < 1e-5, f"channel {ch}: {err:.3e} of the peak"
    assert np.all(im[:, :, 3] == 1.0), "yt sets alpha to 1 without grey opacity"
    for name in ("test_rendering.png", "test_rendering_with_domain.png", "test_rendering_with_grids.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 1000, name


def test_draw_domain_matches_yt(enzo):
    """draw_domain's lines (yt's Bresenham on the enhanced copy) land on
    yt's pixels: against yt's array of the tutorial (float32 copy)."""
    ref = np.load(REFERENCE / "tutorial_DD0018_domain.npy").astype(np.float64)
    ds = brickcast.load(enzo)
    mi, ma = ds.all_data().quantities.extrema("density")
    tf = brickcast.ColorTransferFunction((np.log10(mi), np.log10(ma)))
    cam = ds.camera(ds.domain_center, [1.0, 1.0, 1.0], ds.quan(0.3, "unitary"), 256, tf, fields=["density"], log_fields=[True])
    tf.add_layers(10, 0.01, colormap="RdBu_r")
    nim = np.asarray(cam.draw_domain(cam.snapshot()))
    assert nim.shape == ref.shape
    diff = np.abs(nim - ref)
    # The lines are where yt drew them (any misplaced pixel is off by ~0.3).
    assert diff.max() < 1e-4, f"max |d| {diff.max():.3e} at {np.unravel_index(diff.argmax(), diff.shape)}"
    assert not np.array_equal(nim, np.asarray(cam.draw_domain(np.zeros_like(nim) + 1e-3))), "lines drawn on the image"


def test_draw_grids_matches_yt(enzo):
    """draw_grids: every grid's box in yt's colours (cmyt.arbre by level)
    and yt's order (by data file, then id: where lines cross, the same one
    is on top), on yt's pixels: against yt's draw_grids of the tutorial."""
    ref = np.load(REFERENCE / "tutorial_DD0018_grids.npy").astype(np.float64)
    image = np.load(REFERENCE / "tutorial_DD0018.npy").astype(np.float64)
    ds = brickcast.load(enzo)
    mi, ma = ds.all_data().quantities.extrema("density")
    tf = brickcast.ColorTransferFunction((np.log10(mi), np.log10(ma)))
    cam = ds.camera(ds.domain_center, [1.0, 1.0, 1.0], ds.quan(0.3, "unitary"), 256, tf, fields=["density"], log_fields=[True])
    # On yt's own image: only the lines can differ.
    nim = np.asarray(cam.draw_grids(image))
    assert nim.shape == ref.shape
    lines = np.abs(ref - np.asarray(cam.draw_grids(image, alpha=0.0))).max(axis=2) > 1e-3
    assert lines.sum() > 2000, "yt's image has grid lines"
    diff = np.abs(nim - ref).max(axis=2)
    assert diff.max() < 1e-6, f"{(diff > 1e-6).sum()} pixels differ from yt's, max {diff.max():.3e}"
    # Through brickcast's own snapshot, to the float32 rounding of the image.
    tf.add_layers(10, 0.01, colormap="RdBu_r")
    own = np.asarray(cam.draw_grids(cam.snapshot()))
    assert np.abs(own - ref).max() < 1e-4


def test_a_second_snapshot_reads_nothing(enzo):
    """After the first snapshot prepared the bricks, another view and
    another transfer function read no data: the frame counts 0 bytes and
    /proc/self/io's rchar grows by less than one grid's worth."""
    ds = brickcast.load(enzo)
    before = rchar()
    mi, ma = ds.all_data().quantities.extrema("density")
    read_extrema = rchar() - before  # every grid's density, once
    lo, hi = np.log10(mi), np.log10(ma)
    tf = brickcast.ColorTransferFunction((lo, hi))
    tf.add_layers(5, 0.02, colormap="viridis")
    cam = ds.camera(ds.domain_center, [1.0, 0.3, 0.2], 0.8, 64, tf, fields=["density"], log_fields=[True])
    before = rchar()
    first = np.asarray(cam.snapshot())
    read_first = rchar() - before
    # The first snapshot reads the density once (one rank): its leaf cells
    # and the ghost-free vertex stencils, at most every grid whole (measured
    # 0.63 of the extrema's read, which reads every grid whole).
    assert 0.3 * read_extrema <= read_first <= 1.2 * read_extrema, (read_first, read_extrema)
    tf2 = brickcast.ColorTransferFunction((lo, hi))
    tf2.map_to_colormap(lo, hi, scale=0.5, colormap="plasma")
    cam.transfer_function = tf2
    cam.rotate(0.4)
    before = rchar()
    second = np.asarray(cam.snapshot())
    read_second = rchar() - before
    assert cam._last_telemetry["bytes_read"] == 0
    assert read_second < 0.01 * read_first, f"the second snapshot read {read_second} bytes"
    assert first.max() > 0 and second.max() > 0 and not np.array_equal(first, second)


@pytest.mark.parametrize(
    "normal, east, north",
    [
        # Measured with yt 4.4.3 (Orientation, north_vector=None).
        ((1, 1, 1), (0, -1, 1), (2, -1, -1)),
        ((0, 0, 1), (0, -1, 0), (1, 0, 0)),
        ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
        ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),
    ],
)
def test_the_default_north_is_yts(normal, east, north):
    e, u, n = brickcast.ytapi.orientation(normal)
    unit = lambda v: np.array(v, dtype=float) / np.linalg.norm(v)
    np.testing.assert_allclose(e, unit(east), atol=1e-15)
    np.testing.assert_allclose(u, unit(north), atol=1e-15)
    np.testing.assert_allclose(n, unit(normal), atol=1e-15)


def test_motion_follows_yt():
    """rotate, pitch, roll, zoom and the generators, against yt 4.4.3's
    values (normal (1,0,0), automatic north (0,1,0))."""
    ds = brickcast.load("demo")
    tf = brickcast.ColorTransferFunction((-3.0, 1.0))
    mk = lambda: ds.camera([0.5, 0.5, 0.5], [1.0, 0.0, 0.0], 0.5, 8, tf)
    c = mk()
    c.rotate(np.pi / 2)
    np.testing.assert_allclose(c.normal_vector, [0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(c.unit_vectors[0], [-1, 0, 0], atol=1e-15)
    c = mk()
    c.pitch(np.pi / 2)
    np.testing.assert_allclose(c.normal_vector, [0, -1, 0], atol=1e-15)
    np.testing.assert_allclose(c.north_vector, [1, 0, 0], atol=1e-15)
    c = mk()
    c.roll(np.pi / 2)
    np.testing.assert_allclose(c.north_vector, [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(c.unit_vectors[0], [0, 1, 0], atol=1e-15)
    c = mk()
    c.zoom(2.0)
    assert c.width == (0.25, 0.25, 0.25)
    c = mk()
    normals = [tuple(np.round(c.normal_vector, 12)) for _ in c.rotation(np.pi, 2)]
    assert normals == [(0.0, 0.0, -1.0), (-1.0, 0.0, 0.0)]
    c = ds.camera([0.5, 0.5, 0.5], [1.0, 0.0, 0.0], 0.5, 8, tf)
    steps = [(tuple(np.round(c.center, 12)), round(c.width[0], 12)) for _ in c.move_to([0.3, 0.6, 0.5], 2, final_width=0.2)]
    assert steps == [((0.4, 0.55, 0.5), 0.35), ((0.3, 0.6, 0.5), 0.2)]


def test_png_bytes_follow_yts_formula(tmp_path):
    """write_png: RGB by 1/max(R+G+B), background, by the max, truncated."""
    a = np.zeros((3, 2, 4))
    a[0, 0] = (0.2, 0.1, 0.0, 1.0)
    a[2, 1] = (0.0, 0.3, 0.05, 1.0)
    a[1, 0] = (0.1, 0.1, 0.1, 1.0)
    from brickcast import png

    b = png.to_bytes(png.add_background(png.rescale(a)).swapaxes(0, 1))
    assert b.shape == (2, 3, 4)
    s = 0.35  # the largest R+G+B
    m = 0.3 / s  # the largest channel after the rescale
    assert tuple(b[0, 0]) == (int(0.2 / s / m * 255), int(0.1 / s / m * 255), 0, 255)
    assert tuple(b[1, 2]) == (0, 255, int(0.05 / s / m * 255), 255)
    fn = png.write_yt_png(a, tmp_path / "x")
    assert fn.endswith("x.png") and (tmp_path / "x.png").read_bytes()[:4] == b"\x89PNG"


def test_errors_are_python_exceptions_and_the_interpreter_lives(tmp_path):
    with pytest.raises(brickcast.FileError) as e:
        brickcast.load(tmp_path / "missing.h5")
    assert isinstance(e.value, OSError) and "missing.h5" in str(e.value)
    tf = brickcast.ColorTransferFunction((0.0, 1.0))
    with pytest.raises(brickcast.InputError) as e:
        tf.add_layers(3, colormap="no_such_map")
    assert isinstance(e.value, ValueError) and "no_such_map" in str(e.value)
    with pytest.raises(ValueError):
        brickcast.ColorTransferFunction((1.0, 0.0))
    ds = brickcast.load("demo")
    with pytest.raises(brickcast.InputError) as e:
        ds.all_data().quantities.extrema("no_such_field")
    assert "no_such_field" in str(e.value)
    cam = ds.camera([0.5, 0.5, 0.5], [1.0, 1.0, 1.0], 0.5, 16, tf, fields=["no_such_field"])
    with pytest.raises(brickcast.Error):
        cam.snapshot()
    for n in (1, 0, 2.5, (16,)):
        with pytest.raises(brickcast.InputError):
            ds.camera([0.5, 0.5, 0.5], [1.0, 1.0, 1.0], 0.5, n, tf)
    with pytest.raises(brickcast.InputError) as e:
        ds.camera([0.5, 0.5, 0.5], [1.0, 1.0, 1.0], 0.5, 100000, tf, fields=["density"]).snapshot()
    assert "100000x100000" in str(e.value)
    # Still usable after the errors.
    mi, ma = ds.all_data().quantities.extrema("density")
    tf = brickcast.ColorTransferFunction((np.log10(mi), np.log10(ma)))
    tf.add_layers(4, 0.05, colormap="viridis")
    im = ds.camera([0.5, 0.5, 0.5], [1.0, 1.0, 1.0], 0.5, 16, tf, fields=["density"], log_fields=[True]).snapshot()
    assert im.shape == (16, 16, 4) and np.asarray(im).max() > 0


def test_the_package_needs_only_numpy():
    """Importing brickcast pulls in no third-party module but numpy."""
    code = (
        "import sys, brickcast; "
        "mods = {m.split('.')[0] for m in sys.modules}; "
        "std = set(sys.stdlib_module_names) | {'brickcast', 'numpy', '_distutils_hack'}; "
        "print(sorted(m for m in mods - std if not m.startswith('_')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout


def test_field_names_and_units_are_yts(enzo):
    """extrema in yt's units: Enzo's density in g/cm**3 (the parameter
    file's cosmology), temperature in K, Density in code units; values
    measured with yt 4.4.3 (17 digits)."""
    ds = brickcast.load(enzo)
    cases = {
        "density": (3.0864077594816619e-31, 2.5695658584214862e-26, "g/cm**3"),
        ("gas", "density"): (3.0864077594816619e-31, 2.5695658584214862e-26, "g/cm**3"),
        "temperature": (1.0, 13222486.0, "K"),
        "Density": (0.012364131398499012, 1029.3665771484375, "code"),
    }
    for field, (lo, hi, units) in cases.items():
        mi, ma = ds.all_data().quantities.extrema(field)
        assert abs(mi / lo - 1) < 1e-12 and abs(ma / hi - 1) < 1e-12, (field, mi, ma)
        assert mi.units == units, (field, mi.units)
    # Lengths: 0.3 of the domain in yt's conversions.
    w = ds.quan(0.3, "unitary")
    assert ds._code_length(w) == pytest.approx(0.3, rel=1e-15)
    assert ds._code_length(ds.quan(1.9666869277340069e25, "cm")) == pytest.approx(0.3, rel=1e-14)
    assert ds._code_length(ds.quan(6.3735982653140963, "Mpc")) == pytest.approx(0.3, rel=1e-14)
    assert ds._code_length(ds.quan(6373.5982653140954, "kpc")) == pytest.approx(0.3, rel=1e-14)
    with pytest.raises(brickcast.InputError):
        ds.quan(1.0, "furlong")


def test_non_cosmological_enzo_units():
    path = shared("data/enzo_collapse3spheres_amr/DD0000/DD0000")
    ds = brickcast.load(path)
    mi, ma = ds.all_data().quantities.extrema("density")
    # yt 4.4.3: 1.6730000000000004e-20 .. 2.5095000000000008e-18 g/cm**3.
    assert abs(mi / 1.6730000000000004e-20 - 1) < 1e-12 and abs(ma / 2.5095000000000008e-18 - 1) < 1e-12
