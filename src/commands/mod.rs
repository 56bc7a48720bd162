//! The five commands (`render`, `project`, `movie`, `tf`, `info`), each a
//! thin client of the library: validated settings in; the dataset opened,
//! the outputs checked, a [`Scene`](crate::scene::Scene) prepared, frames
//! made and written out.
//!
//! Phases (as [`fault::enter`] names them): open, metadata, read, build,
//! render, composite.R, gather, write, commit. Outputs and resources are checked
//! after `metadata`, before any field data is read.

mod info;
mod metrics;
mod movie;
mod project;
mod render;
mod tf;

pub use info::info;
pub use movie::movie;
pub use project::{project, ProjectOutcome};
pub use render::{ineffective_settings, render, render_outputs, RenderOutcome};
pub use tf::{tf_helper, TfOutcome};

use crate::amr::Dataset;
use crate::comm::Comm;
use crate::error::Result;
use crate::fault;
use crate::output::metadata::Metadata;
use crate::output::plan::{Kind, OutputPlan};
use crate::settings::DataSettings;
use crate::telemetry::Telemetry;
use std::path::{Path, PathBuf};

/// Open the dataset of `d` and apply `--max-level`.
pub fn load(d: &DataSettings) -> Result<Dataset> {
    let mut ds = match d.format {
        Some(f) => Dataset::open_as(&d.dataset, f)?,
        None => Dataset::open(&d.dataset)?,
    };
    if let Some(l) = d.max_level {
        ds.hierarchy.truncate_levels(l);
    }
    Ok(ds)
}

/// The phases `open` and `metadata`: the dataset and the resolved field
/// (the first of `--field A,B,...`; every one of them must exist).
fn open_dataset(comm: &dyn Comm, d: &DataSettings, tel: &mut Telemetry) -> Result<(Dataset, String)> {
    let me = comm.rank();
    fault::enter("open", me)?;
    let ds = tel.time("load", || load(d))?;
    fault::enter("metadata", me)?;
    let list = d.field_list();
    for f in list.iter().skip(1) {
        ds.hierarchy.resolve_field(f)?;
    }
    let field = ds.hierarchy.resolve_field(list.first().map(String::as_str).unwrap_or(&ds.hierarchy.fields[0]))?;
    // Before the outputs are validated, as every check of the settings.
    crate::scene::check_io(&ds, comm, d.io, &field, &d.dataset)?;
    Ok((ds, field))
}

/// Every file a run reads: the dataset's files, the transfer function's
/// tables and the scene file.
fn input_files(ds: &Dataset, d: &DataSettings, tf: &[PathBuf]) -> Vec<PathBuf> {
    let mut v = ds.source.files();
    let (file, _) = crate::data::split_spec(&d.dataset);
    if d.dataset != "demo" {
        v.push(PathBuf::from(file));
    }
    v.extend(tf.iter().cloned());
    v.extend(d.scene_file.iter().cloned());
    v
}

/// The outputs of a run, validated (see [`crate::output::plan`]); the
/// temporary files are removed on drop unless committed.
struct Outputs {
    plan: OutputPlan,
    /// The destinations, in the order the run listed them.
    dests: Vec<PathBuf>,
    committed: bool,
}

impl Outputs {
    fn of(comm: &dyn Comm, list: &[(&'static str, PathBuf, Kind)], inputs: &[PathBuf]) -> Result<Outputs> {
        let list: Vec<(&'static str, &Path, Kind)> = list.iter().map(|(f, p, k)| (*f, p.as_path(), *k)).collect();
        let dests = list.iter().map(|o| o.1.to_path_buf()).collect();
        Ok(Outputs { plan: OutputPlan::agreed(comm, &list, inputs)?, dests, committed: false })
    }
    fn tmp(&self, flag: &str) -> &Path {
        self.plan.tmp(flag).expect("validated output")
    }
    /// Record the run in the text chunks of its PNGs (the outputs of the
    /// flags `pngs`) and in its `--metadata` sidecar: rank 0, with the
    /// timings so far and every destination.
    fn write_metadata(
        &self,
        comm: &dyn Comm,
        meta: &Metadata,
        dataset: &str,
        field: &str,
        tel: &Telemetry,
        pngs: &[&str],
    ) -> Result<()> {
        if comm.rank() != 0 {
            return Ok(());
        }
        let threads = rayon::current_num_threads();
        let rec = crate::output::metadata::record(meta, dataset, field, comm.size(), threads, &tel.phases, &self.dests);
        let pngs: Vec<&Path> = pngs.iter().filter_map(|f| self.plan.tmp(f)).collect();
        crate::output::metadata::emit(&rec, &pngs, self.plan.tmp("--metadata"))
    }
    /// Every rank enters the write phase; no file is created until all
    /// have. A rank that fails before the write (or as it enters it) then
    /// leaves no temporary file behind on another rank: rank 0 waits here,
    /// holding nothing, until the job is stopped.
    fn begin(&self, comm: &dyn Comm) -> Result<()> {
        fault::enter("write", comm.rank())?;
        comm.barrier()
    }
    /// Every rank reaches the write phase's end (every file is complete),
    /// then enters the commit; once all have, rank 0 moves every finished
    /// file into place. A rank that fails as it enters the commit removes
    /// the complete temporaries itself (their names are every rank's).
    fn commit(&mut self, comm: &dyn Comm) -> Result<()> {
        comm.barrier()?;
        fault::enter("commit", comm.rank())?;
        comm.barrier()?;
        if comm.rank() == 0 {
            self.plan.commit()?;
        }
        self.committed = true;
        Ok(())
    }
}

impl Drop for Outputs {
    fn drop(&mut self) {
        if !self.committed {
            self.plan.discard();
        }
    }
}

/// Add a frame's telemetry to a run's: its phases (summed by name), frames,
/// bytes sent, kernel counts and peak image bytes.
fn absorb(run: &mut Telemetry, frame: &Telemetry) {
    for (name, s) in &frame.phases {
        match run.phases.iter_mut().find(|p| p.0 == *name) {
            Some(p) => p.1 += s,
            None => run.phases.push((name, *s)),
        }
    }
    run.frames += frame.frames;
    run.bytes_sent += frame.bytes_sent;
    run.wait_s += frame.wait_s;
    run.peak_image_bytes = run.peak_image_bytes.max(frame.peak_image_bytes);
    run.kernel += frame.kernel;
    run.samples += frame.samples;
    run.bricks = frame.bricks;
    run.cells = frame.cells;
}

/// Warn (rank 0 holds the image) when `what` came out empty: no pixel with
/// a finite non-zero value in its first three channels (`channels` per
/// pixel), so a user does not take a black file for a result.
pub fn warn_if_empty<T: Copy + Into<f64>>(what: &str, data: &[T], channels: usize) -> bool {
    let shown = channels.min(3);
    let mut nan = 0usize;
    let mut drawn = 0usize;
    for px in data.chunks(channels) {
        if px[..shown].iter().any(|&v| v.into().is_nan()) {
            nan += 1;
        } else if px[..shown].iter().any(|&v| v.into() != 0.0 && v.into().is_finite()) {
            drawn += 1;
        }
    }
    if drawn > 0 {
        return false;
    }
    let pixels = data.len() / channels.max(1);
    let why = if nan > 0 {
        format!("{nan} of {pixels} pixels are not a number (the data may hold NaN)")
    } else {
        "every pixel is zero: check --bounds against `brickcast tf`, the transfer function, and the view (--width, --fov, --center)".to_string()
    };
    tracing::warn!("{what} is empty: {why}");
    true
}
