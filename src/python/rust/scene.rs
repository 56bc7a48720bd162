//! `_brickcast.Scene`: a dataset decomposed over the ranks, with this
//! rank's bricks of its fields built once; `render` makes frames from it
//! with any camera, lens and transfer function, reading nothing again.
//! The GIL is released while preparing and rendering.

use crate::dataset::PyDataset;
use crate::errors::{invalid, IntoPy};
use crate::tf::PyColorTransferFunction;
use brickcast::camera::{Lens, LensKind};
use brickcast::raycast::PathUnit;
use brickcast::scene::{FieldRequest, FrameOptions, PrepareOptions, Scene};
use brickcast::settings::{CameraSettings, LightSettings};
use brickcast::transfer::TransferFunction;
use brickcast::volume::Scaling;
use glam::DVec3;
use numpy::{PyArray1, PyArray3, PyArrayMethods};
use pyo3::prelude::*;
use std::collections::HashMap;

/// Moves a value across `Python::detach`, which runs its closure on this
/// same thread: the communicator inside a `Scene` never changes threads.
struct SameThread<T>(T);
// SAFETY: `Python::detach` calls the closure on the calling thread and
// returns before anything else touches the value.
unsafe impl<T> Send for SameThread<T> {}

impl<T> SameThread<T> {
    /// The value (a method, so that a closure captures the whole wrapper,
    /// not its fields).
    fn get(self) -> T {
        self.0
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

fn lens_kind(name: &str) -> PyResult<LensKind> {
    LensKind::ALL.into_iter().find(|k| k.name() == name).ok_or_else(|| {
        let names: Vec<&str> = LensKind::ALL.iter().map(|k| k.name()).collect();
        invalid(format!("unknown lens '{name}' (one of {})", names.join(", ")))
    })
}

fn vec3(v: [f64; 3]) -> DVec3 {
    DVec3::from_array(v)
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

    /// Render with a colour transfer function on `field` (default the
    /// first prepared field; `log` its scaling, default the prepared
    /// one's). Returns the float32 RGBA image `(height, width, 4)` on rank
    /// 0 and None on the other ranks, and the frame's telemetry.
    #[pyo3(signature = (
        tf, *, field=None, log=None, center=None, normal=[1.0, 1.0, 1.0], north=[0.0, 0.0, 1.0],
        width=None, depth=None, resolution=(512, 512), lens="plane-parallel", fov=None, position=None,
        near=None, far=None, yt_lens=false, eye_offset=0.0, sub_samples=5, path_unit="code",
        light=None, yt_light=false, early_termination=None, domain=false, grids=None, line_alpha=None
    ))]
    #[allow(clippy::too_many_arguments)]
    fn render<'py>(
        &self,
        py: Python<'py>,
        tf: &PyColorTransferFunction,
        field: Option<String>,
        log: Option<bool>,
        center: Option<[f64; 3]>,
        normal: [f64; 3],
        north: [f64; 3],
        width: Option<(f64, f64)>,
        depth: Option<f64>,
        resolution: (usize, usize),
        lens: &str,
        fov: Option<f64>,
        position: Option<[f64; 3]>,
        near: Option<f64>,
        far: Option<f64>,
        yt_lens: bool,
        eye_offset: f64,
        sub_samples: usize,
        path_unit: &str,
        light: Option<([f64; 3], [f64; 3])>,
        yt_light: bool,
        early_termination: Option<f64>,
        domain: bool,
        grids: Option<u32>,
        line_alpha: Option<f64>,
    ) -> PyResult<(Option<Bound<'py, PyArray3<f32>>>, Telemetry)> {
        let settings = CameraSettings {
            center: center.map(vec3),
            normal: vec3(normal),
            north: vec3(north),
            width,
            depth,
            resolution,
            lens: lens_kind(lens)?,
            position: position.map(vec3),
            fov,
            near,
            far,
            yt_lens,
            eye_offset,
        };
        let cam = settings.resolve(self.inner.hierarchy()).py_err()?;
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
        let path_unit = match path_unit {
            "code" => PathUnit::Code,
            "depth" => PathUnit::Depth,
            other => return Err(invalid(format!("unknown path_unit '{other}' (code or depth)"))),
        };
        let max = brickcast::budget::MAX_SAMPLES_PER_CELL;
        if !(1..=max).contains(&sub_samples) {
            return Err(invalid(format!("sub_samples {sub_samples}: must be from 1 to {max}")));
        }
        let mut opts =
            FrameOptions { samples_per_cell: sub_samples, path_unit, early_termination, ..Default::default() };
        opts.light = light.map(|(dir, rgb)| LightSettings { dir: vec3(dir), rgb, yt: yt_light });
        opts.annotations.domain = domain;
        opts.annotations.grids = grids;
        if let Some(a) = line_alpha {
            opts.annotations.alpha = a;
        }
        let tf = TransferFunction::Table { field, scaling: scaling(log), tf: tf.inner.clone() };
        let job = SameThread((&self.inner, cam, tf, opts));
        let frame = py
            .detach(move || {
                let (scene, cam, tf, opts) = job.get();
                SameThread(scene.render(&cam, &tf, &opts))
            })
            .0
            .py_err()?;
        let tel = HashMap::from([
            ("bytes_read", frame.telemetry.bytes_read as f64),
            ("samples", frame.telemetry.samples as f64),
            ("builds", frame.telemetry.builds as f64),
        ]);
        let (w, h) = (frame.width, frame.height);
        let image = match frame.into_image() {
            Some(img) => Some(PyArray1::from_vec(py, img.data).reshape([h, w, 4])?),
            None => None,
        };
        Ok((image, tel))
    }

    /// This rank and the number of ranks.
    #[getter]
    fn rank(&self) -> (usize, usize) {
        let c = self.inner.comm();
        (c.rank(), c.size())
    }
}
