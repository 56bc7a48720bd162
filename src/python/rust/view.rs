//! `_brickcast.View`: a camera of the native API, any lens. It holds the
//! library's `CameraSettings` (what `brickcast render`'s camera flags set);
//! `Scene.render` and `Scene.project` resolve it against the dataset.

use crate::errors::invalid;
use brickcast::camera::LensKind;
use brickcast::settings::CameraSettings;
use glam::DVec3;
use pyo3::prelude::*;

#[pyclass(name = "View", module = "brickcast._brickcast")]
#[derive(Clone)]
pub struct PyView {
    pub(crate) inner: CameraSettings,
}

fn lens_kind(name: &str) -> PyResult<LensKind> {
    LensKind::ALL.into_iter().find(|k| k.name() == name).ok_or_else(|| {
        let names: Vec<&str> = LensKind::ALL.iter().map(|k| k.name()).collect();
        invalid(format!("unknown lens '{name}' (one of {})", names.join(", ")))
    })
}

fn finite3(v: [f64; 3], what: &str) -> PyResult<DVec3> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(DVec3::from_array(v))
    } else {
        Err(invalid(format!("{what} {v:?}: needs 3 finite numbers")))
    }
}

#[pymethods]
impl PyView {
    /// `View(center=None, normal=(1, 1, 1), north=(0, 0, 1), width=None,
    /// depth=None, resolution=None, lens="plane-parallel", fov=None,
    /// position=None, near=None, far=None, yt_lens=False, eye_offset=0.0)`:
    /// the settings of `brickcast render`'s camera flags (None: from the
    /// dataset, as the CLI chooses). The eye looks along `normal`; a
    /// scalar `width` is both image widths.
    #[new]
    #[pyo3(signature = (
        center=None, normal=[1.0, 1.0, 1.0], north=[0.0, 0.0, 1.0], width=None, depth=None,
        resolution=None, lens="plane-parallel", fov=None, position=None, near=None, far=None,
        yt_lens=false, eye_offset=0.0
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        center: Option<[f64; 3]>,
        normal: [f64; 3],
        north: [f64; 3],
        width: Option<&Bound<'_, PyAny>>,
        depth: Option<f64>,
        resolution: Option<&Bound<'_, PyAny>>,
        lens: &str,
        fov: Option<f64>,
        position: Option<[f64; 3]>,
        near: Option<f64>,
        far: Option<f64>,
        yt_lens: bool,
        eye_offset: f64,
    ) -> PyResult<Self> {
        let width = match width {
            None => None,
            Some(w) => Some(match w.extract::<f64>() {
                Ok(x) => (x, x),
                Err(_) => {
                    w.extract::<(f64, f64)>().map_err(|_| invalid("width: a number or (horizontal, vertical)"))?
                }
            }),
        };
        let resolution = match resolution {
            None => (512, 512),
            Some(r) => match r.extract::<usize>() {
                Ok(n) => (n, n),
                Err(_) => r
                    .extract::<(usize, usize)>()
                    .map_err(|_| invalid("resolution: a whole number or (width, height) in pixels"))?,
            },
        };
        let inner = CameraSettings {
            center: center.map(|c| finite3(c, "center")).transpose()?,
            normal: finite3(normal, "normal")?,
            north: finite3(north, "north")?,
            width,
            depth,
            resolution,
            lens: lens_kind(lens)?,
            position: position.map(|p| finite3(p, "position")).transpose()?,
            fov,
            near,
            far,
            yt_lens,
            eye_offset,
        };
        Ok(PyView { inner })
    }

    #[getter]
    fn center(&self) -> Option<[f64; 3]> {
        self.inner.center.map(|c| c.to_array())
    }

    #[getter]
    fn normal(&self) -> [f64; 3] {
        self.inner.normal.to_array()
    }

    #[getter]
    fn north(&self) -> [f64; 3] {
        self.inner.north.to_array()
    }

    #[getter]
    fn width(&self) -> Option<(f64, f64)> {
        self.inner.width
    }

    #[getter]
    fn depth(&self) -> Option<f64> {
        self.inner.depth
    }

    #[getter]
    fn resolution(&self) -> (usize, usize) {
        self.inner.resolution
    }

    #[getter]
    fn lens(&self) -> &'static str {
        self.inner.lens.name()
    }

    #[getter]
    fn fov(&self) -> Option<f64> {
        self.inner.fov
    }

    #[getter]
    fn position(&self) -> Option<[f64; 3]> {
        self.inner.position.map(|c| c.to_array())
    }

    #[getter]
    fn near(&self) -> Option<f64> {
        self.inner.near
    }

    #[getter]
    fn far(&self) -> Option<f64> {
        self.inner.far
    }

    #[getter]
    fn yt_lens(&self) -> bool {
        self.inner.yt_lens
    }

    #[getter]
    fn eye_offset(&self) -> f64 {
        self.inner.eye_offset
    }

    fn __repr__(&self) -> String {
        let s = &self.inner;
        format!(
            "<brickcast View lens={} center={:?} normal={:?} north={:?} width={:?} depth={:?} resolution={:?} fov={:?} position={:?}>",
            s.lens.name(),
            s.center.map(|c| c.to_array()),
            s.normal.to_array(),
            s.north.to_array(),
            s.width,
            s.depth,
            s.resolution,
            s.fov,
            s.position.map(|c| c.to_array())
        )
    }
}
