"""yt's multivariate, Planck and projection transfer functions, sample_colormap
and lighting from Python.

The Planck and multivariate references of ``../shared/reference/yt-seed``
are re-run from the yt calls recorded in their params files, with brickcast
standing in for yt (only the import lines change), and must return yt's
array; the projection function is checked against the exact line integral
of the same interpolant."""

import json
import re

import numpy as np
import pytest

import brickcast
from conftest import shared


def run_yt_calls(name):
    """Execute the reference's recorded yt calls with brickcast as yt; O
    and the reference array."""
    params = json.loads(shared(f"reference/yt-seed/{name}_params.json").read_text())
    want = np.load(shared(f"reference/yt-seed/{name}.npy")).astype(np.float64)
    ds = brickcast.load(shared(params["dataset"]))
    code = []
    for line in params["yt_calls"]:
        # Only the imports change: yt's modules are brickcast's.
        line = re.sub(r"^from yt\.visualization\.volume_rendering\.transfer_functions import", "from brickcast import", line)
        line = line.replace("from yt.visualization.volume_rendering import old_camera as oc", "import brickcast as oc")
        code.append(line)
    text = "\n".join(code)
    if "mv = MultiVariateTransferFunction" in text:
        # The params file records the camera's argument as `tf`; it is `mv`.
        text = text.replace("transfer_function=tf", "transfer_function=mv")
    ns = {"yt": brickcast, "np": np, "ds": ds}
    exec(text, ns)
    return ns, ns["O"], want


def rel_errors(got, want):
    return [np.abs(got[..., c] - want[..., c]).max() / max(np.abs(want[..., c]).max(), 1e-300) for c in range(4)]


@pytest.mark.parametrize(
    "name",
    [
        "enzo_DD0018_planck_rgba",
        "enzo_DD0018_multivariate_rgba",
        "amr3_light_rgba",
        "amr3_lightgrey_rgba",
        "amr3_samplecmap_rgba",
    ],
)
def test_yt_calls_give_yts_image(name):
    ns, got, want = run_yt_calls(name)
    assert isinstance(got, np.ndarray) and got.dtype == np.float64 and got.shape == want.shape
    errs = rel_errors(got, want)
    print(name, errs)
    for c in range(3):
        assert want[..., c].max() > 0, f"{name}: yt's channel {c} is empty"
        assert errs[c] < 1e-5, f"{name}: channel {c} differs from yt's by {errs[c]:.2e} of its peak"
    if want[..., 3].max() > 0:
        assert errs[3] < 1e-5, f"{name}: alpha differs from yt's by {errs[3]:.2e}"


def test_planck_tables_are_yts():
    """The tables yt normalised (params: `tables`) equal brickcast's."""
    params = json.loads(shared("reference/yt-seed/enzo_DD0018_planck_rgba_params.json").read_text())
    tf = brickcast.PlanckTransferFunction((2.0, 7.2), (-2.0, 3.1), red="R", green="V", blue="B", anorm=1e6)
    ref = params["transfer_function"]["tables"]
    assert len(tf.tables) == len(ref) == 6
    for i, (t, r) in enumerate(zip(tf.tables, ref)):
        y = np.asarray(r["y"])
        assert t.x_bounds == pytest.approx(r["x_bounds"]) and t.nbins == r["nbins"]
        assert np.abs(t.y - y).max() <= 1e-12 * max(np.abs(y).max(), 1e-300), f"table {i}"
    assert tf.field_table_ids == params["transfer_function"]["field_table_ids_channel_to_table"]


def test_planck_scattering_true_attenuates():
    """scattering=True (yt's intent; yt 4.4.3 ignores its tables) dims the image."""
    ns, yt_like, _ = run_yt_calls("enzo_DD0018_planck_rgba")
    cam = ns["cam"]
    cam.transfer_function = brickcast.PlanckTransferFunction(
        (2.0, 7.2), (-2.0, 3.1), red="R", green="V", blue="B", anorm=1e6, scattering=True
    )
    dim = cam.snapshot()
    for c in range(3):
        assert dim[..., c].max() < 0.999 * yt_like[..., c].max(), f"channel {c} is not attenuated"
        assert dim[..., c].max() > 0


def test_multivariate_errors_are_input_errors(enzo):
    ds = brickcast.load(enzo)
    mv = brickcast.MultiVariateTransferFunction()
    t = brickcast.TransferFunction((0.0, 1.0))
    mv.add_field_table(t, 3)  # field 3 of a two-field camera
    cam = ds.camera([0.5] * 3, [1, 1, 1], 1.0, 8, mv, fields=["Density", "Temperature"], log_fields=[True, True])
    with pytest.raises(brickcast.InputError, match="field_id 3"):
        cam.snapshot()
    with pytest.raises(brickcast.InputError, match="channel 7"):
        mv.link_channels(0, 7)
    with pytest.raises(brickcast.InputError, match="n_fields"):
        brickcast.ProjectionTransferFunction(n_fields=4)


def test_projection_tf_is_the_interpolants_line_integral(enzo):
    """ProjectionTransferFunction on a linear field: each channel is the
    sum of value * dt along the ray, i.e. (per unit depth) the line
    integral of the same trilinear interpolant the exact projection of
    `Scene.project(interpolate=n)` integrates; two fields land in R and G."""
    ds = brickcast.load(enzo)
    tf = brickcast.ProjectionTransferFunction(n_fields=2)
    c = [0.5, 0.5, 0.5]
    cam = ds.camera(c, [1.0, 0.6, 0.3], 0.8, (40, 30), tf, fields=["Density", "Temperature"],
                    log_fields=[False, False], sub_samples=8, no_ghost=False)
    got = cam.snapshot()
    assert got.shape == (40, 30, 4)
    assert np.all(got[..., 2] == 0), "no third field: blue stays 0"
    sc = ds.scene(["Density", "Temperature"], log_fields=[False, False])
    w = 0.8
    view = brickcast.View(center=c, normal=[-1.0, -0.6, -0.3], north=list(cam.north_vector),
                          width=(w * 40 / 39, w * 30 / 29), depth=w, resolution=(40, 30))
    for ch, field in ((0, "Density"), (1, "Temperature")):
        exact = np.asarray(sc.project(view, field, interpolate=8))
        # yt's array O is the standard view with -normal as O.T (its
        # CONVENTIONS), and dt is measured in units of the depth w.
        mine = got[..., ch].T * w
        err = np.abs(mine - exact).max() / exact.max()
        assert exact.max() > 0
        assert err < 1e-6, f"channel {ch} ({field}): {err:.2e} of the peak off the line integral"


def test_transfer_function_helper_is_yts(enzo):
    """TransferFunctionHelper: the same bounds (yt's non-zero extrema in
    g/cm**3), the 512-bin function and setup_default's tables as yt's."""
    yt = pytest.importorskip("yt")
    from yt.visualization.volume_rendering.transfer_function_helper import TransferFunctionHelper as YtTFH

    yt.set_log_level(40)
    mine = brickcast.TransferFunctionHelper(brickcast.load(enzo))
    theirs = YtTFH(yt.load(str(enzo)))
    for h in (mine, theirs):
        h.set_field("density")
        h.set_log(True)
        h.set_bounds()
        h.build_transfer_function()
        h.setup_default()
    assert mine.log and np.allclose(mine.bounds, [float(b) for b in theirs.bounds], rtol=1e-12, atol=0)
    assert mine.tf.nbins == 512 and tuple(mine.tf.x_bounds) == pytest.approx(tuple(theirs.tf.x_bounds), rel=1e-12)
    for c, name in enumerate(("red", "green", "blue", "alpha")):
        want = np.asarray(theirs.tf.funcs[c].y)
        got = mine.tf.table(name)
        assert np.abs(got - want).max() <= 1e-9 * max(want.max(), 1e-300), f"{name} table"
