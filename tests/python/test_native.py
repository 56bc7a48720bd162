"""The native API (brickcast.Scene, View, Image, Projection) and yt's
off_axis_projection, against yt's exact projections and known answers."""

import json
import os
import struct

import numpy as np
import pytest

import brickcast
from conftest import cli, shared


def rchar():
    with open("/proc/self/io") as f:
        return int(next(l for l in f if l.startswith("rchar")).split()[1])


def test_prepare_once_render_many_reads_nothing():
    ds = brickcast.load("demo")
    sc = ds.scene(["density"], log_fields=[True])
    tf = brickcast.ColorTransferFunction((-3.0, 1.0))
    tf.add_layers(6, 0.02, colormap="viridis")
    before = rchar()
    a = sc.render(brickcast.View(normal=(1, 1, 1), resolution=(48, 32)), tf)
    b = sc.render(brickcast.View(normal=(1, 0.2, 0), resolution=(48, 32), lens="perspective"), tf)
    c = sc.render(brickcast.View(resolution=(48, 32)), "layers n=4 cmap=magma")
    d = sc.render(brickcast.View(resolution=(48, 32)))  # the default layers
    read = rchar() - before
    for im in (a, b, c, d):
        assert isinstance(im, brickcast.Image) and im.shape == (32, 48, 4) and im.dtype == np.float32
        assert im[..., :3].max() > 0
        assert im.telemetry["bytes_read"] == 0
    assert not np.array_equal(a, b) and not np.array_equal(a, c)
    # The array is the library's buffer, not a copy of it.
    assert not a.flags.owndata
    # Four frames: no data read (a few kB of Python's own imports at most).
    assert read < 64 * 1024, f"rendering read {read} bytes"
    assert sc.telemetry()["builds"] == 1
    assert sc.fields == ["density"]
    # A frame that must build a field first counts that read.
    ds2 = brickcast.load(shared("reference/data/amr3.h5"))
    sc2 = ds2.scene(["density"])
    p = sc2.project(brickcast.View(resolution=16), "density")  # cell bricks: a read
    assert p.telemetry["bytes_read"] > 0
    assert sc2.project(brickcast.View(resolution=16), "density").telemetry["bytes_read"] == 0
    assert a.camera is not None and a.view(np.ndarray).base is not None  # numpy's view still works


def test_render_equals_the_seed_camera_and_tf_kinds_agree(enzo):
    """A ColorTransferFunction, the same one as `--tf` text, and as a
    MultiVariate (yt's reading of a colour TF) give one image."""
    ds = brickcast.load(enzo)
    sc = ds.scene(["Density"], log_fields=[True])
    view = brickcast.View(normal=(1, 0.5, 0.2), resolution=(40, 40), width=0.8)
    tf = brickcast.ColorTransferFunction((-1.0, 3.0))
    tf.add_layers(5, 0.02, colormap="viridis")
    a = sc.render(view, tf)
    t = tf.tables()
    mv = brickcast.MultiVariate(
        [("Density", True)],
        [((-1.0, 3.0), list(t[c]), 0, None, 3 if c < 3 else None) for c in range(4)],
        [0, 1, 2, 3, 0, 0],
    )
    b = sc.render(view, mv)
    assert a[..., :3].max() > 0
    assert np.abs(a - b).max() <= 1e-6 * a[..., :3].max()


def test_project_matches_yts_exact_projection():
    """yt's off_axis_projection (amr3, 64 x 48, W = D = 0.6), through
    brickcast's off_axis_projection with yt's own call, and through the
    native Scene.project."""
    params = json.loads(shared("reference/yt/amr3_proj_w06_64x48_params.json").read_text())
    want = np.load(shared("reference/yt/amr3_proj_w06_64x48.npy")).astype(np.float64)
    ds = brickcast.load(shared(params["dataset"]))
    ns = {"yt": brickcast, "ds": ds}
    exec(params["yt_call"], ns)
    got = ns["img"]
    assert got.shape == want.shape == (64, 48)
    err = np.abs(got - want).max() / want.max()
    assert err < 1e-6, f"off_axis_projection differs from yt by {err:.2e} of the peak"
    # The native API: the standard view (rows top down), S = P[::-1, ::-1].T.
    sc = ds.scene(["density"], log_fields=[False])
    w = 0.6
    view = brickcast.View(center=(0.5, 0.5, 0.5), normal=(1, 1, 1), north=(0, 0, 1),
                          width=(w * 64 / 63, w * 48 / 47), depth=w, resolution=(64, 48))
    p = sc.project(view, "density")
    assert isinstance(p, brickcast.Projection) and p.shape == (48, 64) and p.dtype == np.float64
    assert np.abs(p - want[::-1, ::-1].T).max() / want.max() < 1e-6
    # max: never above the largest cell value, and positive where the
    # integral is.
    m = sc.project(view, "density", method="max")
    assert np.all(m >= 0) and np.all((m > 0) == (p > 0))
    assert m.max() <= sc.extrema("density")[1] * (1 + 1e-12)


def test_images_save_and_show(tmp_path):
    ds = brickcast.load("demo")
    sc = ds.scene(["density"])
    view = brickcast.View(resolution=(40, 24))
    im = sc.render(view, "layers n=5 cmap=viridis")
    im.save(tmp_path / "a.npy")
    assert np.array_equal(np.load(tmp_path / "a.npy"), np.asarray(im))
    im.save(tmp_path / "a.png")
    im.save(tmp_path / "a.exr")
    png = (tmp_path / "a.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and struct.unpack(">II", png[16:24]) == (40, 24)
    assert (tmp_path / "a.exr").read_bytes()[:4] == b"\x76\x2f\x31\x01"  # OpenEXR's magic
    # Hue-true by default; yt's per-channel clip on request (a low
    # exposure puts many pixels above it, so the two differ).
    im.write_png(tmp_path / "clip.png", scale=float(im[..., :3].max()) / 8, display="clip")
    im.write_png(tmp_path / "hue.png", scale=float(im[..., :3].max()) / 8)
    assert (tmp_path / "clip.png").read_bytes() != (tmp_path / "hue.png").read_bytes()
    with pytest.raises(brickcast.InputError, match="display"):
        im.write_png(tmp_path / "x.png", display="bogus")
    shown = im._repr_png_()
    assert shown[:8] == b"\x89PNG\r\n\x1a\n" and struct.unpack(">II", shown[16:24]) == (40, 24)
    p = sc.project(view, "density")
    p.save(tmp_path / "p.fits")
    fits = (tmp_path / "p.fits").read_bytes()
    assert fits.startswith(b"SIMPLE  =") and b"FIELD   = 'density" in fits
    # The header holds the view as resolved (the dataset's default width).
    assert p.header["width"][0] > 0 and p.header["depth"] > 0 and p.header["center"] is not None
    assert b"WIDTHX  = 0." not in fits and b"BUNIT   = 'code units x code_length'" in fits
    assert len(fits) % 2880 == 0 and len(fits) >= 2880 + 40 * 24 * 8
    p.save(tmp_path / "p.npy")
    assert np.array_equal(np.load(tmp_path / "p.npy"), np.asarray(p))
    with pytest.raises(brickcast.InputError, match="saves as"):
        im.save(tmp_path / "a.fits")
    with pytest.raises(brickcast.FileError):
        im.save(tmp_path / "no-such-dir" / "a.png")
    assert not (tmp_path / "no-such-dir").exists()


def test_an_image_never_replaces_its_dataset(tmp_path):
    src = shared("reference/data/amr3.h5")
    data = tmp_path / "amr3.h5"
    data.write_bytes(src.read_bytes())
    ds = brickcast.load(data)
    sc = ds.scene(["density"])
    im = sc.render(brickcast.View(resolution=(16, 16)))
    size = data.stat().st_size
    for f in (im.save, im.write_png):
        with pytest.raises(brickcast.FileError, match="dataset"):
            f(data)
    assert data.stat().st_size == size


def test_bad_native_arguments_are_input_errors():
    ds = brickcast.load("demo")
    sc = ds.scene(["density"])
    for bad, match in (
        (lambda: brickcast.View(lens="pinhole"), "unknown lens"),
        (lambda: brickcast.View(center=(0, float("nan"), 0)), "finite"),
        (lambda: brickcast.View(resolution="big"), "resolution"),
        (lambda: sc.render(brickcast.View(resolution=8), 3.5), "tf:"),
        (lambda: sc.render(brickcast.View(resolution=8), "layers n=0"), "layers"),
        (lambda: sc.render("view", None), "View"),
        (lambda: sc.project(brickcast.View(resolution=8), "density", method="sum"), "method"),
        (lambda: sc.project(brickcast.View(resolution=8), "nosuch"), "nosuch"),
        (lambda: brickcast.MultiVariate([("density", True)], [((0.0, 1.0), [0.0, 1.0], 2, None, None)], [0] * 6), "field 2"),
    ):
        with pytest.raises(brickcast.InputError, match=match):
            bad()
    # The scene is still usable after the errors.
    assert sc.render(brickcast.View(resolution=8)).shape == (8, 8, 4)


def test_preintegrate_equals_the_cli_and_is_refused_with_light(tmp_path):
    ds = brickcast.load("demo")
    sc = ds.scene(["density"])
    view = brickcast.View(normal=(1.0, 0.3, 0.2), resolution=(40, 32))
    tf = "layers n=6 w=0.002 cmap=viridis"
    img = sc.render(view, tf, preintegrate=True)
    out = tmp_path / "pre.npy"
    cli("render", "demo", "--normal", "1,0.3,0.2", "--resolution", "40x32", "--tf", tf, "--preintegrate",
        "--quiet", "--raw", out)
    assert np.array_equal(np.asarray(img), np.load(out))
    # Pre-integration changes the image (thin layers between samples).
    assert not np.array_equal(np.asarray(img), np.asarray(sc.render(view, tf)))
    with pytest.raises(brickcast.InputError, match="--preintegrate works with a colour transfer function"):
        sc.render(view, tf, preintegrate=True, light=((1, 1, 1), (1, 1, 1)))


def test_a_projection_tf_png_takes_an_exposure_per_channel_as_the_cli(enzo, tmp_path):
    """DD0018's red (density) beside blue (temperature, 1e5 larger): one
    shared exposure left red black; per channel, both show, as the CLI's."""
    from PIL import Image as PILImage

    ds = brickcast.load(enzo)
    tf = "projection R=Density B=Temperature"
    sc = ds.scene(["Density", "Temperature"], log_fields=[False, False])
    view = brickcast.View(normal=(1, 0.5, 0.2), resolution=(48, 40), width=1.0)
    img = sc.render(view, tf)
    assert img.per_channel
    mine, cli_png = tmp_path / "py.png", tmp_path / "cli.png"
    img.write_png(str(mine))
    cli("render", enzo, "--normal", "1,0.5,0.2", "--resolution", "48x40", "--width", "1", "--tf", tf,
        "--display-max", "--quiet", "-o", cli_png)
    a = np.asarray(PILImage.open(mine).convert("RGB"))
    b = np.asarray(PILImage.open(cli_png).convert("RGB"))
    assert np.array_equal(a, b)
    assert a[..., 0].max() > 128 and a[..., 2].max() > 128, "a channel is dark"
    # A colour render keeps one exposure.
    assert not sc.render(view, "layers n=3", field="Density").per_channel
