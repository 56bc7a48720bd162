//! A field source whose grids are read by a Python callable: what
//! `brickcast.from_yt` gives a dataset yt has loaded. The callable is
//! called only for the grids this rank's bricks need (as every reader is),
//! from the thread that builds them, holding the GIL for each call.

use brickcast::amr::{ByteCounter, Cells, FieldSource, GridMeta, IBox};
use brickcast::Error;
use numpy::{PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::prelude::*;

pub struct PySource {
    /// `reader(grid_key, field, lo, hi)`: the cells `lo..hi` (grid-local,
    /// end exclusive) of `field` in grid `grid_key`, as a float64 array in
    /// x-fastest order (`data[lo:hi].ravel(order="F")`).
    pub reader: Py<PyAny>,
    pub name: String,
    pub bytes: ByteCounter,
}

impl FieldSource for PySource {
    fn read_box_cells(&self, grid: &GridMeta, field: &str, cells: &IBox) -> brickcast::Result<Cells> {
        let local = cells.local_to(&grid.cells);
        let n = local.volume().max(0) as usize;
        let bad = |message: String| Error::Read {
            path: self.name.clone().into(),
            grid: grid.name.clone(),
            field: field.to_string(),
            message,
        };
        let values = Python::attach(|py| -> PyResult<Vec<f64>> {
            let out = self.reader.bind(py).call1((grid.key, field, local.lo, local.hi))?;
            let arr: PyReadonlyArray1<'_, f64> = out.extract()?;
            if arr.len() != n {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "the reader returned {} values for {n} cells",
                    arr.len()
                )));
            }
            Ok(arr.as_array().iter().copied().collect())
        })
        .map_err(|e| bad(format!("the Python reader failed: {e}")))?;
        self.bytes.add((values.len() * 8) as u64);
        Ok(Cells::F64(values))
    }

    fn bytes_read(&self) -> u64 {
        self.bytes.get()
    }
}
