//! `brickcast scaling report|predict`: the arguments of the offline scaling
//! study, converted into the scaling module's own options (which know no
//! `clap`).

use crate::scaling;
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ScalingArgs {
    #[command(subcommand)]
    pub action: ScalingAction,
}

#[derive(Subcommand, Debug)]
pub enum ScalingAction {
    /// Tabulate and plot runs: DIR/scaling.csv, phases.png, speedup.png,
    /// hybrid.png (for a ranks x threads sweep) and summary.md.
    Report(ScalingReportArgs),
    /// Fit the cost model to measured runs and predict the phases' times and
    /// the memory per rank at other rank counts and resolutions.
    Predict(ScalingPredictArgs),
}

#[derive(Args, Debug)]
pub struct ScalingReportArgs {
    /// `--metrics` JSONL files (one record per rank per run), or directories
    /// of them (*.jsonl, searched recursively).
    #[arg(required = true)]
    pub results: Vec<PathBuf>,
    /// The output directory (created if absent; never an existing file).
    #[arg(short, long)]
    pub output: PathBuf,
}

#[derive(Args, Debug)]
pub struct ScalingPredictArgs {
    /// The measured runs to fit: `--metrics` JSONL files or directories of them.
    #[arg(long, required = true, num_args = 1..)]
    pub calibrate: Vec<PathBuf>,
    /// Rank counts to predict, comma-separated.
    #[arg(long, default_value = scaling::DEFAULT_RANKS, allow_hyphen_values = true)]
    pub ranks: String,
    /// Images to predict: N (N x N) or WxH, comma-separated.
    #[arg(long, default_value = scaling::DEFAULT_RESOLUTION, allow_hyphen_values = true)]
    pub resolution: String,
    /// Threads per rank (default: the calibration runs' most common).
    #[arg(long, allow_negative_numbers = true)]
    pub threads: Option<usize>,
    /// Bricks of the dataset to predict for: the data read scales with them
    /// (default: the calibration dataset's).
    #[arg(long, allow_negative_numbers = true)]
    pub bricks: Option<u64>,
    /// Tile size of the predicted renders (as render --tile-size).
    #[arg(long, default_value_t = scaling::DEFAULT_TILE_SIZE, allow_negative_numbers = true)]
    pub tile_size: usize,
    /// The dataset to calibrate on, when the runs are of several.
    #[arg(long)]
    pub dataset: Option<String>,
    /// Fix the composite latency alpha (seconds per binary-swap round)
    /// instead of fitting it.
    #[arg(long, allow_negative_numbers = true)]
    pub alpha: Option<f64>,
}

// The scaling module takes its own options: clap stays here.
impl From<&ScalingArgs> for scaling::Action {
    fn from(a: &ScalingArgs) -> Self {
        match &a.action {
            ScalingAction::Report(r) => scaling::Action::Report(r.into()),
            ScalingAction::Predict(p) => scaling::Action::Predict(p.into()),
        }
    }
}

impl From<&ScalingReportArgs> for scaling::ReportOptions {
    fn from(a: &ScalingReportArgs) -> Self {
        scaling::ReportOptions { results: a.results.clone(), output: a.output.clone() }
    }
}

impl From<&ScalingPredictArgs> for scaling::PredictOptions {
    fn from(a: &ScalingPredictArgs) -> Self {
        scaling::PredictOptions {
            calibrate: a.calibrate.clone(),
            ranks: a.ranks.clone(),
            resolution: a.resolution.clone(),
            threads: a.threads,
            bricks: a.bricks,
            tile_size: a.tile_size,
            dataset: a.dataset.clone(),
            alpha: a.alpha,
        }
    }
}
