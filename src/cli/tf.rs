//! `brickcast tf`: the transfer-function helper's arguments (the data and
//! TF groups, with help texts of its own) and their settings.

use super::data::DataArgs;
use super::groups::TfFlags;
use crate::error::{Error, Result};
use clap::Args;
use std::path::PathBuf;

// The shared groups' help texts are render's; `tf` words its own.
#[derive(Args, Debug, Clone)]
#[command(
    mut_arg("log", |a| a.help("log10 scaling (default: when the field is positive over two decades or more)")),
    mut_arg("linear", |a| a.help(None::<&str>)),
    mut_arg("bounds", |a| a.help("Histogram and transfer-function bounds LO,HI (in log10 with --log)")),
    mut_arg("tf", |a| a.help("The transfer function to plot (the render's --tf syntax)")),
)]
pub struct TfArgs {
    #[command(flatten)]
    pub data: DataArgs,
    #[command(flatten)]
    pub transfer: TfFlags,
    /// Grey opacity (for the default transfer function's alphas).
    #[arg(long)]
    pub grey_opacity: bool,
    /// Histogram bins.
    #[arg(long, default_value_t = 128)]
    pub bins: usize,
    /// Weight cells by their volume, or count them.
    #[arg(long, default_value = "volume")]
    pub weight: String,
    /// The plot (PNG).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// The histogram as CSV: lo,hi,weight per bin.
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

impl TfArgs {
    pub fn settings(&self) -> Result<crate::settings::TfSettings> {
        if !(1..=1_000_000).contains(&self.bins) {
            return Err(Error::invalid(format!("--bins {}: must be from 1 to 1000000", self.bins)));
        }
        let bounds = self.transfer.bounds()?;
        if let Some(spec) = &self.transfer.tf {
            crate::transfer::parse_spec(spec, bounds.unwrap_or((0.0, 1.0)), self.grey_opacity)?;
        }
        Ok(crate::settings::TfSettings {
            data: self.data.settings()?,
            scaling: self.transfer.scaling(),
            bounds,
            tf: self.transfer.tf.clone(),
            grey_opacity: self.grey_opacity,
            bins: self.bins,
            weight: self.weight.parse()?,
            output: self.output.clone(),
            csv: self.csv.clone(),
        })
    }
}
