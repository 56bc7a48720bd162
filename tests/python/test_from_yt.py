"""brickcast.from_yt: a dataset yt has loaded, rendered with brickcast's
kernels. On the shared datasets it equals brickcast's own readers; on a
dataset only yt reads (yt.load_amr_grids) its projection is the exact
column sum of the data."""

import os

import numpy as np
import pytest

import brickcast
from conftest import shared


@pytest.fixture(scope="module")
def yt():
    try:
        import yt
    except ImportError:
        if os.environ.get("BRICKCAST_REQUIRE_SHARED") == "1":
            pytest.fail("yt is not installed (jobs/py-venv.sh installs it)")
        log = os.environ.get("BRICKCAST_SKIP_LOG")
        if log:
            with open(log, "a") as f:
                f.write("python::test_from_yt\tyt is not installed\n")
        pytest.skip("yt is not installed")
    yt.set_log_level(40)
    return yt


def render(ds, field, log=True):
    lo, hi, pos = ds._extrema(field)
    lo = np.log10(pos) if log else float(lo)
    hi = np.log10(hi) if log else float(hi)
    tf = brickcast.ColorTransferFunction((lo, hi))
    tf.add_layers(6, 0.03, colormap="viridis")
    c = (ds.domain_left_edge + ds.domain_right_edge) / 2
    w = float(np.max(ds.domain_width)) * 0.9
    return ds.camera(c, [1.0, 0.6, 0.3], w, 48, tf, fields=[field], log_fields=[log]).snapshot()


@pytest.mark.parametrize(
    "rel, ytfield, native",
    [
        ("data/enzo_tiny_cosmology_DD0018/DD0018/DD0018", ("enzo", "Density"), "Density"),
        ("data/flashx_sedov3d_amr/sedov3d_hdf5_plt_cnt_0001", ("flash", "dens"), "dens"),
    ],
)
def test_from_yt_equals_the_native_reader(yt, rel, ytfield, native):
    path = shared(rel)
    b = brickcast.from_yt(yt.load(str(path)), fields=[ytfield])
    n = brickcast.load(path)
    assert b.domain_left_edge.tolist() == pytest.approx(n.domain_left_edge.tolist())
    assert b.max_level == n.max_level
    ex_b, ex_n = b._extrema(ytfield), n._extrema(native)
    assert float(ex_b[0]) == float(ex_n[0]) and float(ex_b[1]) == float(ex_n[1])
    got, want = render(b, ytfield), render(n, native)
    peak = want[..., :3].max()
    assert peak > 0
    err = np.abs(got - want).max() / peak
    assert err < 1e-6, f"{rel}: from_yt differs from the native reader by {err:.2e} of the peak"


def test_a_dataset_only_yt_reads(yt):
    """Two levels made in memory (yt.load_amr_grids): the projection along
    x, on pixels at the finest cells' centres, holds exactly the column
    sums of the finest composite field (in some order of the pixels), to
    the bricks' float32 rounding."""
    rng = np.random.default_rng(7)
    coarse = rng.uniform(1.0, 2.0, (16, 16, 16))
    fine = rng.uniform(3.0, 5.0, (16, 16, 16))
    grids = [
        dict(left_edge=[0.0] * 3, right_edge=[1.0] * 3, level=0, dimensions=[16] * 3, density=coarse),
        dict(left_edge=[0.25] * 3, right_edge=[0.75] * 3, level=1, dimensions=[16] * 3, density=fine),
    ]
    yds = yt.load_amr_grids(grids, [16, 16, 16])
    ds = brickcast.from_yt(yds)
    assert ds.max_level == 1 and ds._ds.grids()[0].tolist() == [0, 1]
    composite = np.repeat(np.repeat(np.repeat(coarse, 2, 0), 2, 1), 2, 2)
    composite[8:24, 8:24, 8:24] = fine
    columns = composite.sum(axis=0) / 32.0  # code length: the unit cube
    sc = ds.scene([("stream", "density")], log_fields=[False])
    p = sc.project(brickcast.View(center=(0.5, 0.5, 0.5), normal=(1, 0, 0), north=(0, 0, 1),
                                  width=1.0, depth=1.0, resolution=(32, 32)), "density")
    # To the float32 rounding of the bricks' values (6e-8).
    assert np.allclose(np.sort(p.ravel()), np.sort(columns.ravel()), rtol=2e-7, atol=0)
    assert np.isclose(p.sum(), composite.sum() / 32.0, rtol=2e-7)
    # And it renders (the seed camera through yt's field names).
    im = render(ds, ("stream", "density"))
    assert im.shape == (48, 48, 4) and im[..., :3].max() > 0


def test_from_yt_refuses_what_is_not_a_grid_dataset(yt):
    with pytest.raises(brickcast.InputError, match="not a grid dataset"):
        brickcast.from_yt(object())
    yds = yt.load_amr_grids(
        [dict(left_edge=[0.0] * 3, right_edge=[1.0] * 3, level=0, dimensions=[4] * 3, density=np.ones((4, 4, 4)))],
        [4, 4, 4],
    )
    with pytest.raises(brickcast.InputError, match="nosuch"):
        brickcast.from_yt(yds, fields=[("gas", "nosuch")])
