//! `_brickcast.Dataset`: an opened dataset's metadata (domain, fields,
//! grids) and field extrema on demand. Opening reads no field data.

use crate::errors::IntoPy;
use brickcast::Dataset;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use std::sync::Arc;

#[pyclass(name = "Dataset", module = "brickcast._brickcast", frozen)]
pub struct PyDataset {
    pub(crate) inner: Arc<Dataset>,
}

#[pymethods]
impl PyDataset {
    /// Open `path` (a file or directory of a supported format, `FILE:FIELD`,
    /// or `demo`); `format` forces the frontend.
    #[new]
    #[pyo3(signature = (path, format=None))]
    fn new(py: Python<'_>, path: &str, format: Option<&str>) -> PyResult<Self> {
        let path = path.to_string();
        let format = match format {
            Some(f) => Some(f.parse::<brickcast::data::Format>().py_err()?),
            None => None,
        };
        let ds = py.detach(move || match format {
            Some(f) => Dataset::open_as(&path, f),
            None => Dataset::open(&path),
        });
        Ok(PyDataset { inner: Arc::new(ds.py_err()?) })
    }

    /// A dataset held elsewhere (yt's, for `brickcast.from_yt`): its
    /// hierarchy from `grids` (each `(name, level, left_edge, right_edge,
    /// dims)`, its index the key given to `reader`) over the domain, and its
    /// cells read by `reader(grid, field, lo, hi)` (grid-local cells
    /// `lo..hi`, end exclusive; a float64 array, x fastest), called only
    /// for the grids this rank needs.
    #[staticmethod]
    #[pyo3(signature = (name, domain_left_edge, domain_right_edge, domain_dimensions, refine_by, grids, fields, reader, notes=None))]
    #[allow(clippy::too_many_arguments, clippy::type_complexity)]
    fn from_grids(
        name: String,
        domain_left_edge: [f64; 3],
        domain_right_edge: [f64; 3],
        domain_dimensions: [i64; 3],
        refine_by: Vec<i64>,
        grids: Vec<(String, u32, [f64; 3], [f64; 3], [usize; 3])>,
        fields: Vec<String>,
        reader: Py<PyAny>,
        notes: Option<Vec<(String, String)>>,
    ) -> PyResult<Self> {
        let grids = grids
            .into_iter()
            .map(|(n, l, le, re, d)| (n, l, glam::DVec3::from_array(le), glam::DVec3::from_array(re), d))
            .collect();
        let mut h = brickcast::amr::Hierarchy::new(
            name.clone(),
            glam::DVec3::from_array(domain_left_edge),
            glam::DVec3::from_array(domain_right_edge),
            domain_dimensions,
            refine_by,
            grids,
            fields,
        )
        .py_err()?;
        h.notes.extend(notes.unwrap_or_default());
        let source = crate::source::PySource { reader, name, bytes: Default::default() };
        Ok(PyDataset { inner: Arc::new(Dataset { hierarchy: h, source: Box::new(source) }) })
    }

    /// The dataset's name (its path, or `demo`).
    #[getter]
    fn name(&self) -> String {
        self.inner.hierarchy.name.clone()
    }

    /// The fields it holds, as the file names them.
    #[getter]
    fn fields(&self) -> Vec<String> {
        self.inner.fields().to_vec()
    }

    /// The file's name of `field` (case-insensitive and alias match).
    fn resolve_field(&self, field: &str) -> PyResult<String> {
        self.inner.hierarchy.resolve_field(field).py_err()
    }

    /// Domain corners in code length.
    #[getter]
    fn domain_left_edge<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.hierarchy.domain_left.to_array())
    }

    #[getter]
    fn domain_right_edge<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.hierarchy.domain_right.to_array())
    }

    /// Cells of level 0 across the domain.
    #[getter]
    fn domain_dimensions(&self) -> [i64; 3] {
        self.inner.hierarchy.root_dims
    }

    /// The refinement levels (the finest is `max_level`).
    #[getter]
    fn max_level(&self) -> u32 {
        self.inner.hierarchy.max_level()
    }

    /// The grids: `(levels (n,), left edges (n, 3), right edges (n, 3))`.
    #[allow(clippy::type_complexity)]
    fn grids<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyArray1<u32>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        let g = &self.inner.hierarchy.grids;
        let levels: Vec<u32> = g.iter().map(|g| g.level).collect();
        let left: Vec<f64> = g.iter().flat_map(|g| g.left_edge.to_array()).collect();
        let right: Vec<f64> = g.iter().flat_map(|g| g.right_edge.to_array()).collect();
        Ok((
            PyArray1::from_vec(py, levels),
            PyArray1::from_vec(py, left).reshape([g.len(), 3])?,
            PyArray1::from_vec(py, right).reshape([g.len(), 3])?,
        ))
    }

    /// Each grid's `(file, key)`: the file its data lie in (None when the
    /// source cannot say) and its index as its frontend read it; sorted,
    /// this is yt's order of a dataset's grids (by file, then as listed).
    fn grid_files(&self) -> Vec<(Option<String>, usize)> {
        let h = &self.inner.hierarchy;
        let field = h.fields.first().cloned().unwrap_or_default();
        h.grids
            .iter()
            .map(|g| {
                let file = self.inner.source.request(g, &field, &g.cells).map(|r| r.file.display().to_string());
                (file, g.key)
            })
            .collect()
    }

    /// `(min, max, smallest positive)` of `field` over the cells no finer
    /// grid covers, in the file's units. Reads every grid.
    fn extrema(&self, py: Python<'_>, field: &str) -> PyResult<(f64, f64, f64)> {
        let f = self.inner.hierarchy.resolve_field(field).py_err()?;
        let ds = self.inner.clone();
        py.detach(move || ds.field_extrema(&f)).py_err()
    }

    /// Notes the frontend gives (units, code version, ...).
    #[getter]
    fn notes(&self) -> Vec<(String, String)> {
        self.inner.hierarchy.notes.clone()
    }

    fn __repr__(&self) -> String {
        let h = &self.inner.hierarchy;
        format!("<brickcast Dataset {} ({} grids, {} levels)>", h.name, h.grids.len(), h.max_level() + 1)
    }
}
