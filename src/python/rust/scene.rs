//! `_brickcast.Scene`: a dataset decomposed over the ranks, with this
//! rank's bricks of its fields built once; `render` makes frames from it
//! with any camera, lens and transfer function, reading nothing again.
//! The GIL is released while preparing and rendering.

use crate::dataset::PyDataset;
use crate::errors::{invalid, IntoPy};
use crate::multi::PyMultiVariate;
use crate::tf::PyColorTransferFunction;
use crate::view::PyView;
use brickcast::camera::Camera;
use brickcast::camera::Lens;
use brickcast::raycast::{PathUnit, ProjectMethod, ProjectOptions};
use brickcast::scene::{FieldRequest, FrameOptions, PrepareOptions, ProjectRequest, Scene};
use brickcast::settings::{movie_views, LightSettings, MovieSettings};
use brickcast::transfer::TransferFunction;
use brickcast::volume::Scaling;
use glam::DVec3;
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::collections::HashMap;

/// Moves a value across `Python::detach`, which runs its closure on this
/// same thread: the communicator inside a `Scene` never changes threads
/// under MPI ([`run_frame`] moves a frame to another thread only without
/// MPI).
struct SameThread<T>(T);
// SAFETY: `Python::detach` calls the closure on the calling thread and
// returns before anything else touches the value; `run_frame` moves one
// to a scoped thread only when the communicator is `SingleComm`.
unsafe impl<T> Send for SameThread<T> {}

impl<T> SameThread<T> {
    /// The value (a method, so that a closure captures the whole wrapper,
    /// not its fields).
    fn get(self) -> T {
        self.0
    }
}

/// Run `job` (a frame: `SameThread` around the scene and its settings)
/// with the GIL released, so that Ctrl-C stops it: without MPI the frame
/// runs on a scoped thread while this one waits, running Python's signal
/// handlers every 20 ms; a KeyboardInterrupt (or any exception a handler
/// raises) asks the frame to stop ([`brickcast::interrupt`]), which it does
/// within a block of rows, and is raised once the frame has ended. Under
/// MPI the frame stays on this thread (the communicator's), and Ctrl-C is
/// the launcher's: it ends the job.
fn run_frame<T, F>(py: Python<'_>, mpi: bool, job: SameThread<F>) -> PyResult<T>
where
    F: FnOnce() -> T,
{
    if mpi {
        return Ok(py.detach(move || SameThread((job.get())())).0);
    }
    brickcast::interrupt::clear();
    let (out, raised) = std::thread::scope(|s| {
        // SAFETY (of moving the job to this thread): without MPI the scene's
        // communicator is `SingleComm`, which has no thread affinity, and
        // this thread touches nothing of the job until it is joined.
        let h = s.spawn(move || SameThread((job.get())()));
        let mut raised = None;
        while !h.is_finished() {
            py.detach(|| std::thread::sleep(std::time::Duration::from_millis(20)));
            if raised.is_none() {
                if let Err(e) = py.check_signals() {
                    brickcast::interrupt::request();
                    raised = Some(e);
                }
            }
        }
        (h.join(), raised)
    });
    brickcast::interrupt::clear();
    if let Some(e) = raised {
        return Err(e);
    }
    match out {
        Ok(v) => Ok(v.0),
        Err(p) => std::panic::resume_unwind(p),
    }
}

/// A frame's telemetry, as Python sees it (`bytes_read`, `samples`, ...).
type Telemetry = HashMap<&'static str, f64>;

#[pyclass(name = "Scene", module = "brickcast._brickcast", unsendable)]
pub struct PyScene {
    inner: Scene<'static>,
}

fn scaling(log: Option<bool>) -> Option<Scaling> {
    log.map(|l| if l { Scaling::Log10 } else { Scaling::Linear })
}

fn vec3(v: [f64; 3]) -> DVec3 {
    DVec3::from_array(v)
}

/// The frame options of `render` and `movie`.
fn frame_options(
    sub_samples: usize,
    path_unit: &str,
    light: Option<([f64; 3], [f64; 3])>,
    yt_light: bool,
    early_termination: Option<f64>,
    preintegrate: bool,
    (domain, grids, line_alpha): (bool, Option<u32>, Option<f64>),
) -> PyResult<FrameOptions> {
    let path_unit = match path_unit {
        "code" => PathUnit::Code,
        "depth" => PathUnit::Depth,
        other => return Err(invalid(format!("unknown path_unit '{other}' (code or depth)"))),
    };
    let max = brickcast::budget::MAX_SAMPLES_PER_CELL;
    if !(1..=max).contains(&sub_samples) {
        return Err(invalid(format!("sub_samples {sub_samples}: must be from 1 to {max}")));
    }
    let mut opts = FrameOptions {
        samples_per_cell: sub_samples,
        path_unit,
        early_termination,
        preintegrate,
        ..Default::default()
    };
    opts.light = light.map(|(dir, rgb)| LightSettings { dir: vec3(dir), rgb, yt: yt_light });
    opts.annotations.domain = domain;
    opts.annotations.grids = grids;
    if let Some(a) = line_alpha {
        opts.annotations.alpha = a;
    }
    Ok(opts)
}

/// The library's transfer function for `render`'s `tf` argument.
fn transfer_function(
    tf: Option<&Bound<'_, PyAny>>,
    field: Option<String>,
    log: Option<bool>,
    bounds: Option<(f64, f64)>,
    grey_opacity: bool,
) -> PyResult<TransferFunction> {
    let tf = match tf {
        None => {
            let fields: Vec<String> = field.into_iter().collect();
            TransferFunction::parse(None, None, &fields, scaling(log), bounds, grey_opacity).py_err()?
        }
        Some(tf) => {
            if let Ok(t) = tf.cast::<PyColorTransferFunction>() {
                TransferFunction::Table { field, scaling: scaling(log), tf: t.borrow().inner.clone() }
            } else if let Ok(m) = tf.cast::<PyMultiVariate>() {
                TransferFunction::MultiVariate(m.get().inner.clone())
            } else if let Ok(spec) = tf.extract::<String>() {
                let fields: Vec<String> = field.into_iter().collect();
                TransferFunction::parse(Some(&spec), None, &fields, scaling(log), bounds, grey_opacity).py_err()?
            } else {
                return Err(invalid(format!(
                    "tf: a ColorTransferFunction, a MultiVariate, --tf text or None, not {}",
                    tf.get_type().name()?
                )));
            }
        }
    };
    Ok(tf)
}

/// A frame's telemetry as a dict.
fn telemetry(t: &brickcast::telemetry::Telemetry) -> Telemetry {
    HashMap::from([("bytes_read", t.bytes_read as f64), ("samples", t.samples as f64), ("builds", t.builds as f64)])
}

impl PyScene {
    /// `view` (default: the default `View`) resolved against the dataset,
    /// and refused when its image is larger than this module returns.
    fn camera(&self, view: Option<PyRef<'_, PyView>>) -> PyResult<Camera> {
        let settings = view.map(|v| v.inner.clone()).unwrap_or_default();
        let cam = settings.resolve(self.inner.hierarchy()).py_err()?;
        check_size(&cam)?;
        Ok(cam)
    }

    /// Render one frame (building the fields `tf` needs first): the image
    /// on rank 0, the telemetry, and the lines' display scale.
    #[allow(clippy::type_complexity)]
    fn frame<'py>(
        &mut self,
        py: Python<'py>,
        cam: Camera,
        tf: &TransferFunction,
        opts: &FrameOptions,
    ) -> PyResult<(Option<Bound<'py, PyArray3<f32>>>, Telemetry, Option<f64>)> {
        let mpi = self.inner.comm().mpi().is_some();
        let before = self.inner.dataset().source.bytes_read();
        let scene = &mut self.inner;
        let frame = run_frame(
            py,
            mpi,
            SameThread(move || scene.add_fields_for(tf).and_then(|_| scene.render(&cam, tf, opts))),
        )?
        .py_err()?;
        // What the frame read, building a field it lacked included.
        let mut tel = telemetry(&frame.telemetry);
        tel.insert("bytes_read", (self.inner.dataset().source.bytes_read() - before) as f64);
        let line_scale = frame.line_scale;
        let (w, h) = (frame.width, frame.height);
        let image = match frame.into_image() {
            Some(img) => Some(PyArray1::from_vec(py, img.data).reshape([h, w, 4])?),
            None => None,
        };
        Ok((image, tel, line_scale))
    }
}

/// Refuse a frame larger than this module returns whole.
fn check_size(cam: &Camera) -> PyResult<()> {
    let (nx, ny) = cam.resolution();
    let tile = FrameOptions::default().tile_size;
    if nx as u64 * ny as u64 > (tile * tile) as u64 {
        // A larger frame stays distributed in tiles (FramePixels::Bands),
        // which this module cannot hand back as one array yet.
        return Err(invalid(format!(
            "resolution {nx}x{ny}: over {tile}x{tile} pixels, which brickcast keeps distributed in tiles; \
             the Python module returns whole images only (use `brickcast render --tile-size` for larger ones)"
        )));
    }
    Ok(())
}

/// A movie's frames, rendered one per step (`Scene.movie`).
#[pyclass(name = "Movie", module = "brickcast._brickcast", unsendable)]
pub struct PyMovie {
    scene: Py<PyScene>,
    cams: Vec<Camera>,
    tf: TransferFunction,
    opts: FrameOptions,
    next: usize,
}

#[pymethods]
impl PyMovie {
    fn __len__(&self) -> usize {
        self.cams.len()
    }

    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    /// The next frame: `(image or None, telemetry)`.
    #[allow(clippy::type_complexity)]
    fn __next__<'py>(&mut self, py: Python<'py>) -> PyResult<Option<(Option<Bound<'py, PyArray3<f32>>>, Telemetry)>> {
        let Some(cam) = self.cams.get(self.next).cloned() else {
            return Ok(None);
        };
        let mut scene = self.scene.bind(py).try_borrow_mut()?;
        let (image, tel, line_scale) = scene.frame(py, cam, &self.tf, &self.opts)?;
        if self.next == 0 {
            self.opts.line_scale = line_scale;
        }
        self.next += 1;
        Ok(Some((image, tel)))
    }
}

#[pymethods]
impl PyScene {
    /// Prepare `fields` of `dataset` (collective under MPI): decompose,
    /// read this rank's subtree once, build its bricks. `log_fields[i]`:
    /// log10 (True), linear (False) or the default (None: log10 when the
    /// field is positive over two decades). `no_ghost=True` is yt's
    /// per-grid vertex centring; False gives seamless bricks.
    #[new]
    #[pyo3(signature = (dataset, fields, log_fields=None, no_ghost=false, brick_size=None))]
    fn new(
        py: Python<'_>,
        dataset: &PyDataset,
        fields: Vec<String>,
        log_fields: Option<Vec<Option<bool>>>,
        no_ghost: bool,
        brick_size: Option<i64>,
    ) -> PyResult<Self> {
        let logs = log_fields.unwrap_or_else(|| vec![None; fields.len()]);
        if logs.len() != fields.len() {
            return Err(invalid(format!("{} log_fields for {} fields", logs.len(), fields.len())));
        }
        let reqs: Vec<FieldRequest> = fields
            .iter()
            .zip(&logs)
            .map(|(f, l)| match scaling(*l) {
                Some(s) => FieldRequest::scaled(f, s),
                None => FieldRequest::new(f),
            })
            .collect();
        let mut options = PrepareOptions { ghost_zones: !no_ghost, ..PrepareOptions::default() };
        if let Some(b) = brick_size {
            options.brick_size = b;
        }
        let comm = crate::comm::comm()?;
        let ds = dataset.inner.clone();
        let job = SameThread((ds, reqs, options, comm));
        let scene = py.detach(move || {
            let (ds, reqs, options, comm) = job.get();
            SameThread(Scene::prepare(ds, &reqs, comm, options))
        });
        Ok(PyScene { inner: scene.0.py_err()? })
    }

    /// Add fields (building only what the scene lacks).
    #[pyo3(signature = (fields, log_fields=None))]
    fn add_fields(
        &mut self,
        py: Python<'_>,
        fields: Vec<String>,
        log_fields: Option<Vec<Option<bool>>>,
    ) -> PyResult<()> {
        let logs = log_fields.unwrap_or_else(|| vec![None; fields.len()]);
        let reqs: Vec<FieldRequest> = fields
            .iter()
            .zip(logs.iter().chain(std::iter::repeat(&None)))
            .map(|(f, l)| match scaling(*l) {
                Some(s) => FieldRequest::scaled(f, s),
                None => FieldRequest::new(f),
            })
            .collect();
        let job = SameThread((&mut self.inner, reqs));
        py.detach(move || {
            let (scene, reqs) = job.get();
            SameThread(scene.add_fields(&reqs))
        })
        .0
        .py_err()
    }

    /// `(min, max, smallest positive)` of a prepared field over all ranks.
    fn extrema(&self, field: &str) -> PyResult<(f64, f64, f64)> {
        let e = self.inner.extrema(field).py_err()?;
        Ok((e.min, e.max, e.min_positive))
    }

    /// What preparing did: `builds`, `bytes_read` (this rank).
    fn telemetry(&self) -> HashMap<&'static str, u64> {
        let t = self.inner.telemetry();
        HashMap::from([("builds", t.builds), ("bytes_read", t.bytes_read), ("bricks", t.bricks as u64)])
    }

    /// Render `view` (a `View`; None: the default one) through `tf`: a
    /// `ColorTransferFunction` on `field` (default the first prepared
    /// field; `log` its scaling, default the prepared one's), a
    /// `MultiVariate` (its own fields), or `brickcast render --tf` text
    /// (`bounds` and `grey_opacity` then apply). Fields the scene lacks are
    /// built first (a read); otherwise nothing is read. Returns the float32
    /// RGBA image `(height, width, 4)` on rank 0 and None on the other
    /// ranks, and the frame's telemetry.
    #[pyo3(signature = (
        tf, view=None, *, field=None, log=None, bounds=None, grey_opacity=false, sub_samples=5,
        path_unit="code", light=None, yt_light=false, early_termination=Some(brickcast::raycast::RenderOptions::DEFAULT_TERMINATION), preintegrate=false, domain=false, grids=None,
        line_alpha=None
    ))]
    #[allow(clippy::too_many_arguments)]
    fn render<'py>(
        &mut self,
        py: Python<'py>,
        tf: Option<&Bound<'py, PyAny>>,
        view: Option<PyRef<'py, PyView>>,
        field: Option<String>,
        log: Option<bool>,
        bounds: Option<(f64, f64)>,
        grey_opacity: bool,
        sub_samples: usize,
        path_unit: &str,
        light: Option<([f64; 3], [f64; 3])>,
        yt_light: bool,
        early_termination: Option<f64>,
        preintegrate: bool,
        domain: bool,
        grids: Option<u32>,
        line_alpha: Option<f64>,
    ) -> PyResult<(Option<Bound<'py, PyArray3<f32>>>, Telemetry)> {
        let cam = self.camera(view)?;
        let opts = frame_options(
            sub_samples,
            path_unit,
            light,
            yt_light,
            early_termination,
            preintegrate,
            (domain, grids, line_alpha),
        )?;
        let tf = transfer_function(tf, field, log, bounds, grey_opacity)?;
        let (image, tel, _) = self.frame(py, cam, &tf, &opts)?;
        Ok((image, tel))
    }

    /// The frames of a movie (collective under MPI): from `view` (None:
    /// the default), `frames` of them along an `orbit` (degrees over the
    /// movie, about the view's up axis through its focus), a `zoom` (the
    /// last frame zoomed by this factor) and/or a keyframed path
    /// (`keyframes`: `(t, position, focus, up, fov)` each; Catmull-Rom
    /// positions, slerped orientations), as `brickcast movie` makes them.
    /// `tf` and the options are `render`'s. Returns an iterator of
    /// `(image or None, telemetry)`, one frame rendered per step; lines are
    /// scaled as in the first frame throughout.
    #[pyo3(signature = (
        tf, view=None, *, frames, orbit=None, zoom=None, keyframes=None, field=None, log=None, bounds=None,
        grey_opacity=false, sub_samples=5, path_unit="code", light=None, yt_light=false, early_termination=Some(brickcast::raycast::RenderOptions::DEFAULT_TERMINATION), preintegrate=false,
        domain=false, grids=None, line_alpha=None
    ))]
    #[allow(clippy::too_many_arguments, clippy::type_complexity)]
    fn movie(
        slf: &Bound<'_, Self>,
        tf: Option<&Bound<'_, PyAny>>,
        view: Option<PyRef<'_, PyView>>,
        frames: usize,
        orbit: Option<f64>,
        zoom: Option<f64>,
        keyframes: Option<Vec<crate::scenefile::KeyframeTuple>>,
        field: Option<String>,
        log: Option<bool>,
        bounds: Option<(f64, f64)>,
        grey_opacity: bool,
        sub_samples: usize,
        path_unit: &str,
        light: Option<([f64; 3], [f64; 3])>,
        yt_light: bool,
        early_termination: Option<f64>,
        preintegrate: bool,
        domain: bool,
        grids: Option<u32>,
        line_alpha: Option<f64>,
    ) -> PyResult<PyMovie> {
        let opts = frame_options(
            sub_samples,
            path_unit,
            light,
            yt_light,
            early_termination,
            preintegrate,
            (domain, grids, line_alpha),
        )?;
        let tf = transfer_function(tf, field, log, bounds, grey_opacity)?;
        let keyframes = keyframes
            .unwrap_or_default()
            .into_iter()
            .map(|(t, p, f, u, fov)| brickcast::motion::Keyframe {
                t,
                position: vec3(p),
                focus: vec3(f),
                up: vec3(u),
                fov,
            })
            .collect();
        let m = MovieSettings { frames, orbit, zoom, keyframes, fps: 30.0, ..Default::default() };
        let settings = view.map(|v| v.inner.clone()).unwrap_or_default();
        let me = slf.borrow();
        let cams = movie_views(&settings, &m, me.inner.hierarchy()).py_err()?;
        for c in &cams {
            check_size(c)?;
        }
        Ok(PyMovie { scene: slf.clone().unbind(), cams, tf, opts, next: 0 })
    }

    /// Project `field` through `view` (None: the default one): `method`
    /// "integrate" (the exact line integral of the cells, or with
    /// `weight` the weighted mean along the ray), "max" or "min";
    /// `interpolate=n` integrates the trilinear interpolant at n samples
    /// per cell instead. Builds the cell bricks it needs (a read the first
    /// time). Returns the float64 image `(height, width)` on rank 0 (None
    /// elsewhere), the telemetry, and what a FITS header records of it
    /// (the view as resolved, the method, the units).
    #[allow(clippy::type_complexity)]
    #[pyo3(signature = (field, view=None, *, weight=None, method="integrate", interpolate=None))]
    fn project<'py>(
        &mut self,
        py: Python<'py>,
        field: String,
        view: Option<PyRef<'py, PyView>>,
        weight: Option<String>,
        method: &str,
        interpolate: Option<usize>,
    ) -> PyResult<(Option<Bound<'py, PyArray2<f64>>>, Telemetry, Bound<'py, PyDict>)> {
        let settings = view.as_ref().map(|v| v.inner.clone()).unwrap_or_default();
        let cam = self.camera(view)?;
        let method_name = method.to_string();
        let method = match method {
            "integrate" => ProjectMethod::Integrate,
            "max" | "mip" => ProjectMethod::Max,
            "min" => ProjectMethod::Min,
            other => return Err(invalid(format!("unknown projection method '{other}' (integrate, max or min)"))),
        };
        let max = brickcast::budget::MAX_SAMPLES_PER_CELL;
        if let Some(n) = interpolate {
            if !(1..=max).contains(&n) {
                return Err(invalid(format!("interpolate {n}: samples per cell must be from 1 to {max}")));
            }
        }
        let field = self.inner.hierarchy().resolve_field(&field).py_err()?;
        let weight = weight.map(|w| self.inner.hierarchy().resolve_field(&w)).transpose().py_err()?;
        let req = ProjectRequest {
            field,
            weight,
            options: ProjectOptions { method, interpolate, ..ProjectOptions::default() },
        };
        let weighted = req.weight.is_some();
        let mpi = self.inner.comm().mpi().is_some();
        let before = self.inner.dataset().source.bytes_read();
        let scene = &mut self.inner;
        let frame = run_frame(
            py,
            mpi,
            SameThread(move || {
                scene.add_fields(&req.fields()).and_then(|_| scene.project(&cam, &req, &FrameOptions::default()))
            }),
        )?
        .py_err()?;
        let mut tel = telemetry(&frame.telemetry);
        tel.insert("bytes_read", (self.inner.dataset().source.bytes_read() - before) as f64);
        // The view as resolved (the dataset's defaults filled in), for a
        // FITS header: what `brickcast project --fits` records.
        let header = PyDict::new(py);
        if let Ok(plane) = settings.resolve_plane(self.inner.hierarchy()) {
            header.set_item("center", plane.center.to_array())?;
            header.set_item("normal", plane.normal.to_array())?;
            header.set_item("north", plane.up.to_array())?;
            header.set_item("width", plane.width)?;
            header.set_item("depth", plane.depth)?;
        }
        let interpolated = if interpolate.is_some() { " (trilinear)" } else { "" };
        header.set_item("method", format!("{method_name}{interpolated}"))?;
        let units =
            if !weighted && method == ProjectMethod::Integrate { "code units x code_length" } else { "code units" };
        header.set_item("units", units)?;
        let (w, h) = (frame.width, frame.height);
        let image = match frame.into_values() {
            Some(img) => Some(PyArray1::from_vec(py, img.data).reshape([h, w])?),
            None => None,
        };
        Ok((image, tel, header))
    }

    /// The prepared fields (file names), in preparation order.
    #[getter]
    fn fields(&self) -> Vec<String> {
        let mut v: Vec<String> = Vec::new();
        for b in self.inner.bricks() {
            if !v.contains(&b.name) {
                v.push(b.name.clone());
            }
        }
        v
    }

    /// This rank and the number of ranks.
    #[getter]
    fn rank(&self) -> (usize, usize) {
        let c = self.inner.comm();
        (c.rank(), c.size())
    }
}
