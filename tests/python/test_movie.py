"""Movies from Python: Scene.movie makes the frames `brickcast movie` makes
(orbit, zoom, keyframed path), bit for bit, from one prepared scene that
reads nothing again; Movie.save writes them (and an MP4 with ffmpeg)."""

import shutil

import numpy as np
import pytest

import brickcast
from conftest import cli


def cli_frames(tmp, n, *args):
    out = tmp / "cli"
    out.mkdir()
    cli("movie", "demo", "--no-mp4", "--quiet", "--raw", out / "f_%04d.npy", *args)
    return [np.load(out / f"f_{i:04d}.npy") for i in range(n)]


def test_orbit_and_zoom_equal_the_cli(tmp_path):
    ds = brickcast.load("demo")
    sc = ds.scene(["density"])
    view = brickcast.View(normal=(1.0, 0.4, 0.2), north=(0, 0, 1), resolution=(40, 32), width=0.6)
    frames = list(sc.movie(view, "layers n=6 cmap=viridis", frames=5, orbit=360, zoom=2.0))
    assert len(frames) == 5 and all(isinstance(f, brickcast.Image) for f in frames)
    assert all(f.telemetry["bytes_read"] == 0 for f in frames)
    want = cli_frames(tmp_path, 5, "--normal", "1,0.4,0.2", "--north", "0,0,1", "--resolution", "40x32",
                      "--width", "0.6", "--tf", "layers n=6 cmap=viridis", "--frames", "5", "--orbit", "360",
                      "--zoom", "2")
    for i, (f, w) in enumerate(zip(frames, want)):
        assert np.array_equal(np.asarray(f), w), f"frame {i} differs from brickcast movie's"
    # The frames differ (it moves), and the first is the view itself.
    assert not np.array_equal(frames[0], frames[1])
    assert np.array_equal(frames[0], sc.render(view, "layers n=6 cmap=viridis"))


def test_a_keyframed_path_equals_the_cli(tmp_path):
    keys = [
        brickcast.Keyframe(0.0, (1.6, 0.5, 0.5), (0.5, 0.5, 0.5), fov=50),
        brickcast.Keyframe(1.0, (0.5, 1.6, 0.6), (0.5, 0.5, 0.5), fov=40),
        (2.5, (-0.6, 0.5, 0.7), (0.5, 0.5, 0.45), (0, 0, 1), 55.0),
    ]
    ds = brickcast.load("demo")
    sc = ds.scene(["density"])
    view = brickcast.View(lens="perspective", resolution=(36, 30))
    frames = list(sc.movie(view, "layers n=5 cmap=magma", frames=6, keyframes=keys))
    toml = tmp_path / "path.toml"
    lines = ["[camera]", 'lens = "perspective"', "resolution = [36, 30]", "[render]", 'tf = "layers n=5 cmap=magma"',
             "[movie]", "frames = 6"]
    for k in keys:
        t, p, f, u, fov = k.astuple() if isinstance(k, brickcast.Keyframe) else k
        lines += ["[[movie.keyframe]]", f"t = {t}", f"position = {list(p)}", f"focus = {list(f)}",
                  f"up = {list(u)}", f"fov = {fov}"]
    toml.write_text("\n".join(lines) + "\n")
    want = cli_frames(tmp_path, 6, "--scene", toml)
    for i, (f, w) in enumerate(zip(frames, want)):
        assert np.array_equal(np.asarray(f), w), f"frame {i} differs from brickcast movie's"
    assert len({f.tobytes() for f in frames}) == 6


def test_save_writes_every_frame_and_an_mp4(tmp_path):
    ds = brickcast.load("demo")
    sc = ds.scene(["density"])
    movie = sc.movie(brickcast.View(resolution=(32, 24)), frames=3, orbit=90)
    assert len(movie) == 3
    mp4 = tmp_path / "m.mp4"
    n = movie.save(str(tmp_path / "f_%03d.png"), raw=str(tmp_path / "f_%03d.npy"), mp4=str(mp4), fps=10)
    assert n == 3
    for i in range(3):
        assert (tmp_path / f"f_{i:03d}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert np.load(tmp_path / f"f_{i:03d}.npy").shape == (24, 32, 4)
    if shutil.which("ffmpeg"):
        assert mp4.read_bytes()[4:8] == b"ftyp", "not an MP4"
    else:
        assert not mp4.exists()
    with pytest.raises(brickcast.InputError, match="pattern"):
        sc.movie(frames=2).save(str(tmp_path / "nopattern.png"))
    for t in (float("nan"), 0.0, -5.0, 1e9):
        with pytest.raises(brickcast.InputError, match="timeout"):
            brickcast._brickcast.make_mp4(str(tmp_path / "f_%03d.png"), str(tmp_path / "t.mp4"), 10.0, t)
    with pytest.raises(brickcast.InputError, match="fps"):
        movie.save(str(tmp_path / "g_%03d.png"), mp4=str(tmp_path / "g.mp4"), fps=float("nan"))
    for bad, match in (
        (dict(frames=0), "frames"),
        (dict(frames=3, zoom=-1.0), "zoom"),
        (dict(frames=3, keyframes=[brickcast.Keyframe(0, (1, 1, 1), (1, 1, 1))] * 2), "keyframe"),
    ):
        with pytest.raises(brickcast.InputError, match=match):
            sc.movie(**bad)


def _exposure(png, raw):
    """The exposure an 8-bit PNG shows: raw rgb*alpha over the PNG value,
    where the brightest channel is below the display's knee."""
    from PIL import Image

    p = np.asarray(Image.open(png).convert("RGB"), dtype=np.float64) / 255.0
    v = raw[..., :3].astype(np.float64) * raw[..., 3:4]
    m = p.max(-1)
    c = p.argmax(-1)
    sel = (m > 0.2) & (m < 0.75)
    vv = np.take_along_axis(v, c[..., None], -1)[..., 0]
    return float(np.median(vv[sel] / m[sel]))


def test_save_gives_the_movie_one_exposure(tmp_path):
    ds = brickcast.load("demo")
    sc = ds.scene(["density"])
    view = brickcast.View(normal=(1.0, 0.4, 0.2), north=(0, 0, 1), resolution=(48, 40), width=1.0)
    one, own = tmp_path / "one", tmp_path / "own"
    one.mkdir()
    own.mkdir()
    movie = sc.movie(view, "layers n=6 cmap=viridis", frames=5, zoom=3.0)
    assert movie.save(str(one / "f_%02d.png"), raw=str(one / "f_%02d.npy")) == 5
    movie = sc.movie(view, "layers n=6 cmap=viridis", frames=5, zoom=3.0)
    assert movie.save(str(own / "f_%02d.png"), raw=str(own / "f_%02d.npy"), frame_exposure=True) == 5
    # Nothing but the frames is left (the held frames' directory is gone).
    assert sorted(p.name for p in one.iterdir()) == sorted([f"f_{i:02d}.png" for i in range(5)] + [f"f_{i:02d}.npy" for i in range(5)])
    raws = [np.load(one / f"f_{i:02d}.npy") for i in range(5)]
    k_one = [_exposure(one / f"f_{i:02d}.png", r) for i, r in enumerate(raws)]
    k_own = [_exposure(own / f"f_{i:02d}.png", r) for i, r in enumerate(raws)]
    assert max(k_own) / min(k_own) > 1.2, k_own
    assert max(k_one) / min(k_one) < 1.02, k_one
    most = max(brickcast._brickcast.display_scale(np.ascontiguousarray(r), None) for r in raws)
    assert abs(k_one[0] / most - 1) < 0.02, (k_one, most)
