//! The process's communicator. Under an MPI launcher (mpirun, mpiexec,
//! srun) the first use initialises MPI, or adopts it when another module
//! (mpi4py) already has; otherwise a single rank. MPI calls come from the
//! thread that first used brickcast (rsmpi's communicator is not `Send`);
//! rendering threads never call MPI.

use brickcast::comm::{Comm, MpiComm, SingleComm};
use pyo3::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::OnceLock;
use std::thread::ThreadId;

struct Held {
    comm: &'static dyn Comm,
    /// `Some(initialised by us)` under MPI.
    mpi: Option<bool>,
    thread: ThreadId,
}

// SAFETY: the communicator is only handed out on the thread that made it
// (`comm()` checks `thread`); `SingleComm` has no state.
unsafe impl Send for Held {}
unsafe impl Sync for Held {}

static HELD: OnceLock<Held> = OnceLock::new();
static FINALIZED: AtomicBool = AtomicBool::new(false);

fn make() -> brickcast::Result<Held> {
    let thread = std::thread::current().id();
    if !MpiComm::launched_by_mpi() && !mpi_initialized() {
        return Ok(Held { comm: &SingleComm, mpi: None, thread });
    }
    let ours = !mpi_initialized();
    let comm = if ours { MpiComm::init()? } else { MpiComm::adopt()? };
    Ok(Held { comm: Box::leak(Box::new(comm)), mpi: Some(ours), thread })
}

fn mpi_initialized() -> bool {
    MpiComm::is_initialized()
}

/// The process's communicator, made on first use.
pub fn comm() -> PyResult<&'static dyn Comm> {
    if FINALIZED.load(Ordering::SeqCst) {
        return Err(super::errors::to_py(brickcast::Error::Comm("MPI was finalised (at interpreter exit)".into())));
    }
    let held = match HELD.get() {
        Some(h) => h,
        None => {
            let h = make().map_err(super::errors::to_py)?;
            HELD.get_or_init(|| h)
        }
    };
    if held.mpi.is_some() && held.thread != std::thread::current().id() {
        return Err(super::errors::to_py(brickcast::Error::Comm(
            "under MPI, brickcast is used from the thread that first used it".into(),
        )));
    }
    Ok(held.comm)
}

/// This process's rank.
#[pyfunction]
pub fn rank() -> PyResult<usize> {
    Ok(comm()?.rank())
}

/// The number of ranks.
#[pyfunction]
pub fn size() -> PyResult<usize> {
    Ok(comm()?.size())
}

/// What the communicator is ("MPI, 3 ranks (Open MPI ...)", "one rank").
#[pyfunction]
pub fn describe() -> PyResult<String> {
    Ok(comm()?.describe())
}

/// Finalise MPI if brickcast initialised it (`atexit` calls this; an
/// adopted MPI is left to its owner). Idempotent.
#[pyfunction]
pub fn finalize() {
    if let Some(Held { mpi: Some(true), .. }) = HELD.get() {
        if !FINALIZED.swap(true, Ordering::SeqCst) {
            MpiComm::finalize();
        }
    }
}

/// End the whole MPI job with exit status `code` (MPI_Abort on the world),
/// after flushing this process's output: what an uncaught exception on
/// one rank does under MPI (`brickcast/__init__.py`), so the other ranks
/// do not wait forever in a collective. Without MPI, exits the process.
#[pyfunction]
pub fn abort(code: i32) {
    use std::io::Write;
    let _ = std::io::stdout().flush();
    let _ = std::io::stderr().flush();
    match HELD.get() {
        Some(h) if h.mpi.is_some() && !FINALIZED.load(Ordering::SeqCst) => h.comm.abort(code),
        _ => std::process::exit(code),
    }
}
