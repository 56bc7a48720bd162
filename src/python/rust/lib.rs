//! `brickcast._brickcast`: the Python extension module, a thin layer over
//! the library's public API (`Dataset`, `Scene`, `ColorTransferFunction`,
//! colormaps). The Python package (`src/python/brickcast/`) builds yt's
//! seed API and the native API on it.
//!
//! One concept per file: [`comm`] (the process's communicator: MPI under a
//! launcher, one rank otherwise), [`errors`] (brickcast errors as Python
//! exceptions), [`image`] (yt's PNG bytes, line drawing, brickcast's PNG, EXR and FITS
//! writers), [`dataset`], [`scene`] (prepare once, render many), [`view`]
//! (a camera of any lens), [`tf`] (colour transfer functions and
//! colormaps) and [`multi`] (multivariate, Planck and projection ones).

use pyo3::prelude::*;

mod comm;
mod dataset;
mod errors;
mod image;
mod multi;
mod scene;
mod scenefile;
mod source;
mod tf;
mod view;

#[pymodule]
fn _brickcast(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // Rendering threads as the CLI has them: RAYON_NUM_THREADS if set, else
    // SLURM_CPUS_PER_TASK or OMP_NUM_THREADS, else this node's cores shared
    // among its ranks (several ranks of an MPI job on one node must not
    // each take every core).
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        let n = brickcast::budget::threads_per_rank(None, brickcast::budget::local_ranks());
        // Already built (by the embedding program): keep it.
        let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
    }
    m.add_class::<dataset::PyDataset>()?;
    m.add_class::<scene::PyScene>()?;
    m.add_class::<scene::PyMovie>()?;
    m.add_class::<tf::PyColorTransferFunction>()?;
    m.add_class::<multi::PyMultiVariate>()?;
    m.add_class::<view::PyView>()?;
    m.add_function(wrap_pyfunction!(tf::colormap_names, m)?)?;
    m.add_function(wrap_pyfunction!(tf::colormap, m)?)?;
    m.add_function(wrap_pyfunction!(image::write_png8, m)?)?;
    m.add_function(wrap_pyfunction!(image::draw_lines, m)?)?;
    m.add_function(wrap_pyfunction!(image::write_rgba, m)?)?;
    m.add_function(wrap_pyfunction!(image::display_scale, m)?)?;
    m.add_function(wrap_pyfunction!(image::display_scales, m)?)?;
    m.add_function(wrap_pyfunction!(image::write_values, m)?)?;
    m.add_function(wrap_pyfunction!(image::make_mp4, m)?)?;
    m.add_function(wrap_pyfunction!(comm::abort, m)?)?;
    m.add_function(wrap_pyfunction!(scenefile::read_scene, m)?)?;
    m.add_function(wrap_pyfunction!(scenefile::dump_scene, m)?)?;
    m.add_function(wrap_pyfunction!(comm::rank, m)?)?;
    m.add_function(wrap_pyfunction!(comm::size, m)?)?;
    m.add_function(wrap_pyfunction!(comm::finalize, m)?)?;
    m.add_function(wrap_pyfunction!(comm::describe, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
