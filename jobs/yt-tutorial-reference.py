"""yt 4.4.3's own image of the seed's volume-rendering tutorial on Enzo DD0018.

../shared/reference/seed-tutorial/tutorial.py, verbatim but for three things:
the dataset (DD0018, the Enzo output we have), `ds.camera` (gone in yt 4:
the same class is `old_camera.Camera`, given `ds=ds`), and the snapshot is
taken without writing a PNG (`fn=None`; the returned array is the same).

Run in the venv of jobs/py-venv.sh, from the repository root:
    target/pyvenv/bin/python jobs/yt-tutorial-reference.py [SHARED]
SHARED defaults to ../shared. Writes tests/reference/tutorial_DD0018.npy
(the float image as float32, shape (256, 256, 4), yt's index order),
tutorial_DD0018_domain.npy and tutorial_DD0018_grids.npy (the tutorial's
`cam.draw_domain(im)` and `cam.draw_grids(im)`, float32) and
tests/reference/tutorial_DD0018.json (every parameter, the camera yt made,
yt's transfer-function tables, the versions, this command).
"""

import hashlib
import json
import pathlib
import platform
import sys

import cmyt
import h5py
import matplotlib
import numpy as np
import unyt
import yt
from yt.visualization.volume_rendering.old_camera import Camera

ROOT = pathlib.Path(__file__).resolve().parent.parent
SHARED = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else ROOT.parent / "shared")
DATASET = "data/enzo_tiny_cosmology_DD0018/DD0018/DD0018"
OUT = ROOT / "tests" / "reference"

ds = yt.load(str(SHARED / DATASET))
# Choose a field
field = "density"
# Do you want the log of the field?
use_log = True

# Find the bounds in log space of for your field
dd = ds.all_data()
mi, ma = dd.quantities.extrema(field)

if use_log:
    mi, ma = np.log10(mi), np.log10(ma)

# Instantiate the ColorTransferfunction.
tf = yt.ColorTransferFunction((mi, ma))

# Set up the camera parameters: center, looking direction, width, resolution
c = (ds.domain_right_edge + ds.domain_left_edge) / 2.0
L = np.array([1.0, 1.0, 1.0])
W = ds.quan(0.3, "unitary")
N = 256

# Create a camera object (the tutorial's `ds.camera(...)`)
cam = Camera(c, L, W, N, tf, fields=[field], log_fields=[use_log], ds=ds)

# Now let's add some isocontours, and take a snapshot
tf.add_layers(10, 0.01, colormap="RdBu_r")
im = cam.snapshot(fn=None)

arr = np.asarray(im, dtype=np.float64)
OUT.mkdir(parents=True, exist_ok=True)
npy = OUT / "tutorial_DD0018.npy"
np.save(npy, arr.astype(np.float32))
# The tutorial's line drawings, on the same image.
np.save(OUT / "tutorial_DD0018_domain.npy", np.asarray(cam.draw_domain(im), dtype=np.float64).astype(np.float32))
np.save(OUT / "tutorial_DD0018_grids.npy", np.asarray(cam.draw_grids(im), dtype=np.float64).astype(np.float32))
east, up, normal = (np.asarray(v, dtype=np.float64).tolist() for v in cam.orienter.unit_vectors)


def f(x):
    return float(np.asarray(x))


params = {
    "what": "yt 4.4.3's image of ../shared/reference/seed-tutorial/tutorial.py on Enzo DD0018",
    "command": "target/pyvenv/bin/python jobs/yt-tutorial-reference.py  (venv: bash jobs/py-venv.sh)",
    "versions": {
        "python": platform.python_version(),
        "yt": yt.__version__,
        "numpy": np.__version__,
        "matplotlib": matplotlib.__version__,
        "cmyt": cmyt.__version__,
        "unyt": unyt.__version__,
        "h5py": h5py.__version__,
    },
    "dataset": DATASET,
    "dataset_root": "the shared folder (../shared from the repository root)",
    "field": list(cam.fields[0]) if isinstance(cam.fields[0], tuple) else cam.fields[0],
    "field_resolved": list(dd._determine_fields(field)[0]),
    # ('gas', 'density') is ('enzo', 'Density') times this (g/cm^3 per code density).
    "density_unit_g_cm3": f(ds.quan(1.0, "code_mass/code_length**3").to("g/cm**3")),
    "extrema_code_density": [f(x) for x in dd.quantities.extrema(("enzo", "Density"))],
    "use_log": use_log,
    "extrema_log10": [f(mi), f(ma)],
    "transfer_function": {
        "type": "ColorTransferFunction",
        "x_bounds": [f(tf.x_bounds[0]), f(tf.x_bounds[1])],
        "nbins": int(tf.nbins),
        "grey_opacity": bool(tf.grey_opacity),
        "add_layers": {"N": 10, "w": 0.01, "colormap": "RdBu_r"},
        "tables": {k: [float(v) for v in t.y] for k, t in zip(["red", "green", "blue", "alpha"], tf.funcs)},
    },
    "camera": {
        "class": "yt.visualization.volume_rendering.old_camera.Camera",
        "center_code_length": [f(x) for x in c.to("code_length")],
        "normal_vector": [1.0, 1.0, 1.0],
        "normal_unit": normal,
        "north_unit": up,
        "width_unitary": 0.3,
        "width_code_length": [f(x) for x in cam.width.to("code_length")],
        "resolution": [N, N],
        "sub_samples": int(cam.sub_samples),
        "no_ghost": bool(cam.no_ghost),
        "unit_vectors_east_north_normal": [east, up, normal],
    },
    "output": {
        "file": npy.name,
        "dtype": "float32 (yt's float64 rounded to nearest)",
        "shape": list(arr.shape),
        "index_order": "O[a, b, ch] = raw[a, Ny-1-b, ch] (snapshot flips axis 1); raw[i, j]: i along east, j along "
        "north; the standard view is S[r, c] = O[c, r] with the normal reversed (the old Camera's eye is on "
        "the +normal side)",
        "max_per_channel": [float(arr[..., k].max()) for k in range(arr.shape[-1])],
        "sha256": hashlib.sha256(npy.read_bytes()).hexdigest(),
    },
    "lines": {
        "tutorial_DD0018_domain.npy": "cam.draw_domain(im) (alpha 0.3), float32",
        "tutorial_DD0018_grids.npy": "cam.draw_grids(im) (alpha 0.3, cmyt.arbre, grids in yt's order: by data file, then id), float32",
    },
}
(OUT / "tutorial_DD0018.json").write_text(json.dumps(params, indent=1) + "\n")
print(f"wrote {npy} and tutorial_DD0018.json; max per channel {params['output']['max_per_channel']}")
