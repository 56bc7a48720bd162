//! The dataset group every data command flattens in: what to open, which
//! field and levels, how bricks are built and read, threads, metrics and
//! quiet; checked into [`DataSettings`].

use super::values::SettingParser;
use crate::error::{Error, Result};
use crate::settings::{DataSettings, IoMode};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug, Clone)]
pub struct DataArgs {
    /// `demo`, FILE.h5 or FILE.h5:/path/to/dataset (may come from --scene).
    pub dataset: Option<String>,
    /// The dataset named by a scene file (set by --scene).
    #[arg(long, hide = true)]
    pub scene_dataset: Option<String>,
    /// Field to use (default: the dataset's first field).
    #[arg(long)]
    pub field: Option<String>,
    /// Use only levels <= L (fast previews).
    #[arg(long)]
    pub max_level: Option<u32>,
    /// Vertex-centre each grid on its own (yt's default; seams at grid faces).
    #[arg(long)]
    pub no_ghost: bool,
    /// Input format, instead of detecting it: demo, enzo, athena, flash, chombo, grids, plain.
    #[arg(long)]
    pub format: Option<String>,
    /// Largest brick edge, in cells (default 32 for renders, 256 for
    /// exact projections, whose bricks hold no vertices).
    #[arg(long)]
    pub brick_size: Option<i64>,
    /// Threads per rank (default: all cores given to this rank).
    #[arg(long)]
    pub threads: Option<usize>,
    /// How ranks read: independent (each on its own) or collective
    /// (parallel HDF5 / MPI-IO, ranks sharing a file read it together).
    #[arg(long, default_value = "independent", value_parser = SettingParser::<IoMode>::default())]
    pub io: IoMode,
    /// Metrics: one JSON record per rank (phase times, bytes read by our
    /// count and the OS's, bytes sent, peak RSS, P, threads, image and
    /// tile size, dataset, git revision, MPI library), one line each.
    #[arg(long)]
    pub metrics: Option<PathBuf>,
    /// No progress, no informational lines, no table: errors and warnings only.
    #[arg(long, short)]
    pub quiet: bool,
}

impl DataArgs {
    pub fn settings(&self) -> Result<DataSettings> {
        use crate::budget::{BRICK_SIZE, MAX_BRICK_SIZE, MAX_THREADS};
        if let Some(b) = self.brick_size {
            if !(1..=MAX_BRICK_SIZE).contains(&b) {
                return Err(Error::invalid(format!("--brick-size {b}: must be from 1 to {MAX_BRICK_SIZE} cells")));
            }
        }
        if let Some(t) = self.threads {
            if !(1..=MAX_THREADS).contains(&t) {
                return Err(Error::invalid(format!("--threads {t}: must be from 1 to {MAX_THREADS}")));
            }
        }
        Ok(DataSettings {
            dataset: self.dataset.clone().or_else(|| self.scene_dataset.clone()).ok_or_else(|| {
                Error::invalid(
                    "no dataset: give DATASET (demo, FILE.h5, FILE.h5:/path) or a --scene with [data] dataset",
                )
            })?,
            field: self.field.clone(),
            max_level: self.max_level,
            ghost_zones: !self.no_ghost,
            brick_size: self.brick_size.unwrap_or(BRICK_SIZE),
            format: self.format.as_deref().map(str::parse).transpose()?,
            scene_file: None,
            io: self.io,
            metrics: self.metrics.clone(),
            quiet: self.quiet,
        })
    }
}
