//! `_brickcast.ColorTransferFunction`: yt's colour transfer function (its
//! tables, its building blocks with yt's arguments and defaults), and the
//! colormaps by name.

use crate::errors::{invalid, IntoPy};
use brickcast::transfer::{ColorTransferFunction, Colormap};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::prelude::*;

#[pyclass(name = "ColorTransferFunction", module = "brickcast._brickcast", subclass)]
#[derive(Clone)]
pub struct PyColorTransferFunction {
    pub(crate) inner: ColorTransferFunction,
}

fn cmap(name: &str) -> PyResult<Colormap> {
    Colormap::by_name(name).py_err()
}

fn rgba4(v: Vec<f64>, what: &str) -> PyResult<[f64; 4]> {
    <[f64; 4]>::try_from(v.as_slice())
        .map_err(|_| invalid(format!("{what}: needs 4 values (r, g, b, alpha), got {}", v.len())))
}

const CHANNELS: [&str; 4] = ["red", "green", "blue", "alpha"];

#[pymethods]
impl PyColorTransferFunction {
    /// `ColorTransferFunction(x_bounds, nbins=256, grey_opacity=False)`.
    #[new]
    #[pyo3(signature = (x_bounds, nbins=256, grey_opacity=false))]
    fn new(x_bounds: (f64, f64), nbins: usize, grey_opacity: bool) -> PyResult<Self> {
        Ok(PyColorTransferFunction { inner: ColorTransferFunction::new(x_bounds, nbins, grey_opacity).py_err()? })
    }

    #[getter]
    fn x_bounds(&self) -> (f64, f64) {
        self.inner.x_bounds
    }

    #[getter]
    fn nbins(&self) -> usize {
        self.inner.nbins
    }

    #[getter]
    fn grey_opacity(&self) -> bool {
        self.inner.grey_opacity
    }

    #[setter]
    fn set_grey_opacity(&mut self, v: bool) {
        self.inner.grey_opacity = v;
    }

    /// A copy over other bounds, the same tables (a field's values in other
    /// units: the tables placed on the converted values).
    fn with_bounds(&self, x_bounds: (f64, f64)) -> PyResult<Self> {
        let mut tf = ColorTransferFunction::new(x_bounds, self.inner.nbins, self.inner.grey_opacity).py_err()?;
        tf.tables = self.inner.tables.clone();
        tf.color_scale = self.inner.color_scale;
        Ok(PyColorTransferFunction { inner: tf })
    }

    /// The bin centres `linspace(lo, hi, nbins)`.
    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.inner.x())
    }

    /// One table (`"red"`, `"green"`, `"blue"` or `"alpha"`), a copy.
    fn table<'py>(&self, py: Python<'py>, channel: &str) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let c = channel_index(channel)?;
        Ok(PyArray1::from_slice(py, &self.inner.tables[c]))
    }

    /// Replace one table (`nbins` values).
    fn set_table(&mut self, channel: &str, values: PyReadonlyArray1<'_, f64>) -> PyResult<()> {
        let c = channel_index(channel)?;
        let v = values.as_slice()?;
        if v.len() != self.inner.nbins {
            return Err(invalid(format!("table '{channel}': {} values for {} bins", v.len(), self.inner.nbins)));
        }
        self.inner.tables[c] = v.to_vec();
        Ok(())
    }

    /// The four tables as an `(4, nbins)` array (R, G, B, alpha).
    fn tables<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let n = self.inner.nbins;
        let flat: Vec<f64> = self.inner.tables.iter().flatten().copied().collect();
        PyArray1::from_vec(py, flat).reshape([4, n])
    }

    /// `add_gaussian(location, width, height)`: `height` is (r, g, b, alpha).
    fn add_gaussian(&mut self, location: f64, width: f64, height: Vec<f64>) -> PyResult<()> {
        let h = rgba4(height, "add_gaussian height")?;
        self.inner.add_gaussian(location, width, h);
        Ok(())
    }

    /// `add_step(start, stop, value)`: `value` is (r, g, b, alpha).
    fn add_step(&mut self, start: f64, stop: f64, value: Vec<f64>) -> PyResult<()> {
        let v = rgba4(value, "add_step value")?;
        self.inner.add_step(start, stop, v);
        Ok(())
    }

    /// `sample_colormap(v, w, alpha=None, colormap="gist_stern",
    /// col_bounds=None)`: `alpha` None takes the colormap's alpha.
    #[pyo3(signature = (v, w, alpha=None, colormap="gist_stern", col_bounds=None))]
    fn sample_colormap(
        &mut self,
        v: f64,
        w: f64,
        alpha: Option<f64>,
        colormap: &str,
        col_bounds: Option<(f64, f64)>,
    ) -> PyResult<()> {
        let c = cmap(colormap)?;
        self.inner.sample_colormap(v, w, alpha, &c, col_bounds);
        Ok(())
    }

    /// `add_layers(N, w=None, mi=None, ma=None, alpha=None,
    /// colormap="gist_stern", col_bounds=None)`, yt's defaults.
    #[pyo3(signature = (N, w=None, mi=None, ma=None, alpha=None, colormap="gist_stern", col_bounds=None))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn add_layers(
        &mut self,
        N: usize,
        w: Option<f64>,
        mi: Option<f64>,
        ma: Option<f64>,
        alpha: Option<Vec<f64>>,
        colormap: &str,
        col_bounds: Option<(f64, f64)>,
    ) -> PyResult<()> {
        let c = cmap(colormap)?;
        self.inner.add_layers(N, w, mi, ma, alpha, &c, col_bounds).py_err()
    }

    /// `map_to_colormap(mi, ma, scale=1.0, colormap="gist_stern")` (the
    /// Python class adds `scale_func`).
    #[pyo3(signature = (mi, ma, scale=1.0, colormap="gist_stern"))]
    fn map_to_colormap(&mut self, mi: f64, ma: f64, scale: f64, colormap: &str) -> PyResult<()> {
        let c = cmap(colormap)?;
        self.inner.map_to_colormap(mi, ma, scale, &c);
        Ok(())
    }

    /// The tables at `x`, yt's rule (0 outside the bounds, linear in a bin):
    /// an `(n, 4)` array.
    fn evaluate<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let x = x.as_slice()?;
        let v: Vec<f64> =
            x.iter().flat_map(|&x| (0..4).map(move |c| (c, x))).map(|(c, x)| self.inner.eval_table(c, x)).collect();
        PyArray1::from_vec(py, v).reshape([x.len(), 4])
    }

    fn __repr__(&self) -> String {
        format!(
            "<brickcast ColorTransferFunction bounds={:?} nbins={} grey_opacity={}>",
            self.inner.x_bounds, self.inner.nbins, self.inner.grey_opacity
        )
    }
}

fn channel_index(channel: &str) -> PyResult<usize> {
    CHANNELS
        .iter()
        .position(|c| *c == channel)
        .ok_or_else(|| invalid(format!("unknown table '{channel}' (red, green, blue or alpha)")))
}

/// Every colormap name brickcast knows: matplotlib's registry as yt 4.4.3
/// has it (with each `_r`), and cmyt's maps.
#[pyfunction]
pub fn colormap_names() -> Vec<&'static str> {
    brickcast::transfer::colormap::names().collect()
}

/// `colormap(name, x)`: RGBA of colormap `name` at each `x`, as
/// matplotlib's `get_cmap(name)(x)`: an `(n, 4)` array.
#[pyfunction]
pub fn colormap<'py>(py: Python<'py>, name: &str, x: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let c = cmap(name)?;
    let x = x.as_slice()?;
    let v: Vec<f64> = x.iter().flat_map(|&t| c.rgba(t)).collect();
    PyArray1::from_vec(py, v).reshape([x.len(), 4])
}
