"""Scene files from Python: dump_scene writes what `brickcast render
--scene` renders bit for bit as Scene.render did; read_scene parses a
file as the CLI does (a movie's keyframes too) and renders it the same."""

import numpy as np
import pytest

import brickcast
from conftest import cli, shared


def test_dump_scene_renders_the_same_with_the_cli(tmp_path):
    ds = brickcast.load("demo")
    sc = ds.scene(["density"])
    views = [
        brickcast.View(normal=(1, 0.3, 0.2), north=(0, 0, 1), resolution=(40, 30), width=(0.7, 0.5), depth=0.1),
        brickcast.View(lens="perspective", fov=50, position=(1.6, 0.9, 0.7), normal=(-1, -0.4, -0.2), resolution=(36, 28)),
        brickcast.View(lens="fisheye", fov=200, resolution=32),
    ]
    for k, v in enumerate(views):
        im = sc.render(v, "layers n=5 cmap=viridis", bounds=(-2.0, 0.5), sub_samples=3, early_termination=None)
        toml = tmp_path / f"s{k}.toml"
        brickcast.dump_scene(toml, ds, v, tf="layers n=5 cmap=viridis", bounds=(-2.0, 0.5), sub_samples=3,
                             early_termination=None)
        raw = tmp_path / f"s{k}.npy"
        cli("render", "--scene", toml, "--raw", raw, "--quiet")
        assert np.array_equal(np.load(raw), im), f"view {k}: brickcast render --scene differs"
        again = brickcast.read_scene(toml).render(sc)
        assert np.array_equal(again, im), f"view {k}: read_scene's render differs"


def test_read_scene_of_a_cli_dump_and_of_a_movie(tmp_path):
    toml = tmp_path / "a.toml"
    cli("render", "demo", "--normal", "0.2,1,0.5", "--resolution", "30x24", "--tf", "layers n=4 cmap=magma",
        "--grey-opacity", "--dump-scene", toml)
    s = brickcast.read_scene(toml)
    assert s.dataset == "demo" and s.view.resolution == (30, 24) and s.grey_opacity and s.tf == "layers n=4 cmap=magma"
    raw = tmp_path / "a.npy"
    cli("render", "--scene", toml, "--raw", raw, "--quiet")
    assert np.array_equal(s.render(), np.load(raw))
    # A movie with a keyframed path.
    movie = tmp_path / "m.toml"
    movie.write_text(
        "[camera]\nlens = 'perspective'\nresolution = [28, 20]\n[movie]\nframes = 4\n"
        "[[movie.keyframe]]\nt = 0\nposition = [1.7, 0.5, 0.5]\nfocus = [0.5, 0.5, 0.5]\n"
        "[[movie.keyframe]]\nt = 1\nposition = [0.5, 1.7, 0.6]\nfocus = [0.5, 0.5, 0.5]\nfov = 45\n"
    )
    with pytest.raises(brickcast.InputError, match="no dataset"):
        brickcast.read_scene(movie)
    m = brickcast.read_scene(movie, dataset="demo")
    assert m.movie_settings["frames"] == 4 and len(m.movie_settings["keyframes"]) == 2
    frames = list(m.movie(brickcast.load("demo").scene(["density"])))
    out = tmp_path / "frames"
    out.mkdir()
    cli("movie", "demo", "--scene", movie, "--raw", out / "f_%02d.npy", "--no-mp4", "--quiet")
    for i, f in enumerate(frames):
        assert np.array_equal(f, np.load(out / f"f_{i:02d}.npy")), f"frame {i}"


def test_scene_file_errors_name_the_key_and_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[camera]\nresolution = 32\nfovv = 3\n")
    with pytest.raises(brickcast.InputError, match=r"camera.fovv.*|fovv.*line 3"):
        brickcast.read_scene(bad)
    with pytest.raises(brickcast.Error, match="no-such.toml"):
        brickcast.read_scene(tmp_path / "no-such.toml")
    with pytest.raises(brickcast.InputError, match="fov"):
        brickcast.dump_scene(tmp_path / "x.toml", "demo", brickcast.View(lens="perspective", fov=-5))
    assert not (tmp_path / "x.toml").exists()
    with pytest.raises(brickcast.InputError, match="--tf text"):
        brickcast.dump_scene(tmp_path / "x.toml", "demo", tf=brickcast.ColorTransferFunction((0.0, 1.0)))
    # Never over the dataset.
    data = tmp_path / "amr3.h5"
    data.write_bytes(shared("reference/data/amr3.h5").read_bytes())
    size = data.stat().st_size
    with pytest.raises(brickcast.Error):
        brickcast.dump_scene(data, data)
    assert data.stat().st_size == size
