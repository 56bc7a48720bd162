//! `_brickcast.MultiVariate`: yt's `MultiVariateTransferFunction` (field
//! tables, weight fields, weight tables, channel links) as the library
//! holds it, and the Planck and projection functions built on it. The
//! Python classes of the seed API (`brickcast.MultiVariateTransferFunction`,
//! `PlanckTransferFunction`, `ProjectionTransferFunction`) assemble one.

use crate::errors::{invalid, IntoPy};
use brickcast::transfer::multi::{FieldRef, FieldTable, MultiVariate, Scattering};
use pyo3::prelude::*;

/// One table: `(x_bounds, y, field, weight_field, weight_table)`.
type TableTuple = ((f64, f64), Vec<f64>, usize, Option<usize>, Option<usize>);

#[pyclass(name = "MultiVariate", module = "brickcast._brickcast", frozen)]
#[derive(Clone)]
pub struct PyMultiVariate {
    pub(crate) inner: MultiVariate,
}

#[pymethods]
impl PyMultiVariate {
    /// `MultiVariate(fields, tables, channels, grey_opacity=False,
    /// extinction=False, emission_only=False)`: `fields` a list of
    /// `(name, log10)`, `tables` a list of `(x_bounds, y, field,
    /// weight_field, weight_table)` (None: no weight), `channels` the table
    /// of each of the six channels (R, G, B, A, 4, 5). Checked now.
    #[new]
    #[pyo3(signature = (fields, tables, channels, grey_opacity=false, extinction=false, emission_only=false))]
    fn new(
        fields: Vec<(String, bool)>,
        tables: Vec<TableTuple>,
        channels: [usize; 6],
        grey_opacity: bool,
        extinction: bool,
        emission_only: bool,
    ) -> PyResult<Self> {
        let mut ts = Vec::with_capacity(tables.len());
        for (i, (x_bounds, y, field, weight_field, weight_table)) in tables.into_iter().enumerate() {
            let mut t = FieldTable::new(x_bounds, y.len(), field).map_err(|e| invalid(format!("table {i}: {e}")))?;
            t.y = y;
            t.weight_field = weight_field;
            t.weight_table = weight_table;
            ts.push(t);
        }
        let inner = MultiVariate {
            fields: fields.into_iter().map(|(name, log)| FieldRef { name, log }).collect(),
            tables: ts,
            channels,
            grey_opacity,
            extinction,
            emission_only,
        };
        inner.validate().py_err()?;
        Ok(PyMultiVariate { inner })
    }

    /// yt's `PlanckTransferFunction(T_bounds, rho_bounds, red, green, blue,
    /// anorm)` on fields `temperature` (log10 K) and `density` (linear):
    /// Johnson filters by name; `scattering=False` is yt 4.4.3's (its
    /// scattering tables are never read), True attenuates each channel by
    /// Rayleigh scattering as yt intends.
    #[staticmethod]
    #[pyo3(signature = (temperature, density, t_bounds, rho_bounds, filters=("R".to_string(), "V".to_string(), "B".to_string()), anorm=1e6, scattering=true))]
    fn planck(
        temperature: &str,
        density: &str,
        t_bounds: (f64, f64),
        rho_bounds: (f64, f64),
        filters: (String, String, String),
        anorm: f64,
        scattering: bool,
    ) -> PyResult<Self> {
        let f = [filters.0.as_str(), filters.1.as_str(), filters.2.as_str()];
        let s = if scattering { Scattering::Extinction } else { Scattering::None };
        let inner = MultiVariate::planck(temperature, density, t_bounds, rho_bounds, f, anorm, s).py_err()?;
        Ok(PyMultiVariate { inner })
    }

    /// A multivariate transfer function file (TOML, `--tf-file`;
    /// docs/transfer-functions.md).
    #[staticmethod]
    fn from_file(path: &str) -> PyResult<Self> {
        let inner = MultiVariate::from_toml_file(std::path::Path::new(path)).py_err()?;
        inner.validate().py_err()?;
        Ok(PyMultiVariate { inner })
    }

    /// The fields, `[(name, log10)]`.
    #[getter]
    fn fields(&self) -> Vec<(String, bool)> {
        self.inner.fields.iter().map(|f| (f.name.clone(), f.log)).collect()
    }

    /// The tables, `[(x_bounds, y, field, weight_field, weight_table)]`.
    #[getter]
    fn tables(&self) -> Vec<TableTuple> {
        self.inner.tables.iter().map(|t| (t.x_bounds, t.y.clone(), t.field, t.weight_field, t.weight_table)).collect()
    }

    /// The table of each channel (R, G, B, A, 4, 5).
    #[getter]
    fn channels(&self) -> [usize; 6] {
        self.inner.channels
    }

    #[getter]
    fn grey_opacity(&self) -> bool {
        self.inner.grey_opacity
    }

    #[getter]
    fn extinction(&self) -> bool {
        self.inner.extinction
    }

    #[getter]
    fn emission_only(&self) -> bool {
        self.inner.emission_only
    }

    fn __repr__(&self) -> String {
        let names: Vec<String> = self
            .inner
            .fields
            .iter()
            .map(|f| if f.log { format!("log10 {}", f.name) } else { f.name.clone() })
            .collect();
        format!(
            "<brickcast MultiVariate fields=[{}] tables={} channels={:?} grey_opacity={}>",
            names.join(", "),
            self.inner.tables.len(),
            self.inner.channels,
            self.inner.grey_opacity
        )
    }
}
