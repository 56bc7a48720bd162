//! Scaling studies from `--metrics` records: `brickcast scaling report`
//! (a CSV of runs, plots of phases, speed-up and the ranks x threads sweep,
//! a markdown summary) and `brickcast scaling predict` (a cost model
//! calibrated on measured runs, extrapolated to other rank counts and image
//! sizes). The model is stated in docs/tuning.md.
//!
//! A *run* is one job: one record per rank, ranks 0..P-1, as `--metrics`
//! writes them. A file holds one run, or several one after another (files
//! concatenated): a new run starts where the configuration changes, a rank
//! repeats, or the previous run has all its ranks. Runs of the same
//! configuration (command, dataset, image, ranks, threads) are repeats; the
//! plots and speed-ups use the fastest of them.
//!
//! This is an offline tool: it needs no MPI and reads no command line. The
//! CLI turns its `scaling` flags into an [`Action`] and calls [`run`]; a
//! library caller builds the same options itself. The parts, one a file:
//! `records` (the JSONL records and the runs they make), `fit` (least
//! squares), `model` (the cost model: calibrate and predict), `analysis`
//! (speed-up, weak-scaling and hybrid series), `report` (the CSV and the
//! markdown summary), `plot` (the PNG plots), `predict` (the predict
//! command's text), `outdir` (the report's output directory) and `format`
//! (number formatting shared by the texts).

mod analysis;
mod fit;
mod format;
mod model;
mod outdir;
mod plot;
mod predict;
mod records;
mod report;

pub use analysis::{analyse, Analysis, Hybrid, Series};
pub use fit::least_squares;
pub use model::{
    gather_bytes, image_bytes, rounds, swap_bytes, Case, Model, Prediction, FULL_IMAGE_BYTES_PER_PIXEL, PIXEL_BYTES,
};
pub use predict::predict_text;
pub use records::{load_runs, tiles_of, Record, Run, MAX_METRICS_BYTES};
pub use report::report;

use crate::error::Result;
use std::path::PathBuf;

/// Phase names, in the order of a record's `phases` (the telemetry's).
const PHASES: [&str; 6] = crate::telemetry::Telemetry::PHASES;
const LOAD: usize = 0;
const BUILD: usize = 1;
const RENDER: usize = 2;
const COMPOSITE: usize = 3;
const WRITE: usize = 4;
const TOTAL: usize = 5;

/// Default rank counts of `scaling predict --ranks`.
pub const DEFAULT_RANKS: &str = "1,8,64,512,4096";
/// Default images of `scaling predict --resolution`.
pub const DEFAULT_RESOLUTION: &str = "2048,16384";
/// Default tile size of `scaling predict --tile-size` (as render's).
pub const DEFAULT_TILE_SIZE: usize = 2048;

/// What `brickcast scaling` does.
#[derive(Clone, Debug)]
pub enum Action {
    /// Tabulate and plot runs ([`report`]), printing notes and the files
    /// written.
    Report(ReportOptions),
    /// Fit the cost model and print its predictions ([`predict_text`]).
    Predict(PredictOptions),
}

/// Options of `scaling report`.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// `--metrics` JSONL files (one record per rank per run), or
    /// directories of them (*.jsonl, searched recursively).
    pub results: Vec<PathBuf>,
    /// The output directory (created if absent; never an existing file).
    pub output: PathBuf,
}

/// Options of `scaling predict`. The lists are texts as the flags take
/// them, checked by [`predict_text`] (its messages name the flags).
#[derive(Clone, Debug)]
pub struct PredictOptions {
    /// The measured runs to fit: `--metrics` JSONL files or directories of them.
    pub calibrate: Vec<PathBuf>,
    /// Rank counts to predict, comma-separated.
    pub ranks: String,
    /// Images to predict: N (N x N) or WxH, comma-separated.
    pub resolution: String,
    /// Threads per rank (`None`: the calibration runs' most common).
    pub threads: Option<usize>,
    /// Bricks of the dataset to predict for: the data read scales with them
    /// (`None`: the calibration dataset's).
    pub bricks: Option<u64>,
    /// Tile size of the predicted renders.
    pub tile_size: usize,
    /// The dataset to calibrate on, when the runs are of several.
    pub dataset: Option<String>,
    /// The composite latency alpha (seconds per binary-swap round), fixed
    /// instead of fitted.
    pub alpha: Option<f64>,
}

impl PredictOptions {
    /// The options of `scaling predict --calibrate ...` with every other
    /// flag at its default.
    pub fn new(calibrate: Vec<PathBuf>) -> PredictOptions {
        PredictOptions {
            calibrate,
            ranks: DEFAULT_RANKS.to_string(),
            resolution: DEFAULT_RESOLUTION.to_string(),
            threads: None,
            bricks: None,
            tile_size: DEFAULT_TILE_SIZE,
            dataset: None,
            alpha: None,
        }
    }
}

/// `brickcast scaling ...`: run `action`, printing what it prints (the
/// report's notes and files on stderr unless quiet, the prediction on
/// stdout).
pub fn run(action: &Action) -> Result<()> {
    match action {
        Action::Report(a) => run_report(a),
        Action::Predict(a) => {
            print!("{}", predict_text(a)?);
            Ok(())
        }
    }
}

fn run_report(a: &ReportOptions) -> Result<()> {
    let (an, written) = report(&a.results, &a.output)?;
    {
        for n in &an.notes {
            eprintln!("note: {n}");
        }
        eprintln!("{} run(s)", an.runs.len());
        for p in written {
            eprintln!("wrote {}", p.display());
        }
    }
    Ok(())
}
