//! `brickcast info`: the dataset to describe; it needs no settings of its
//! own.

use clap::Args;

#[derive(Args, Debug)]
pub struct InfoArgs {
    pub dataset: String,
    /// Input format, instead of detecting it.
    #[arg(long)]
    pub format: Option<String>,
    /// Skip reading the data for field extrema.
    #[arg(long)]
    pub no_extrema: bool,
}
