//! The small argument groups several commands flatten in: the transfer
//! function's flags, samples per cell, the tile size, the image outputs and
//! the scene file; each group's help is `render`'s, and a command that
//! words one differently says so with `mut_arg` where it flattens it.
//! The range checks of `--tile-size` and `--samples-per-cell` are here,
//! once for every command.

use super::parse::parse_pair;
use crate::error::{Error, Result};
use crate::volume::Scaling;
use clap::Args;
use std::path::PathBuf;

/// The transfer-function flags of `render` (and `movie`) and `tf`: the
/// field's scaling, the bounds and the transfer function.
#[derive(Args, Debug, Clone)]
pub struct TfFlags {
    /// Render log10 of the field (default when the field is positive).
    #[arg(long, conflicts_with = "linear")]
    pub log: bool,
    /// Render the field itself.
    #[arg(long)]
    pub linear: bool,
    /// Transfer-function bounds LO,HI (in log10 with --log).
    #[arg(long, allow_hyphen_values = true)]
    pub bounds: Option<String>,
    /// Transfer function, e.g. "layers n=8 cmap=viridis; gaussian x=-1 w=0.01 rgba=1/1/1/5".
    #[arg(long)]
    pub tf: Option<String>,
}

impl TfFlags {
    /// `--log`, `--linear`, or `None`: from the data.
    pub fn scaling(&self) -> Option<Scaling> {
        if self.log {
            Some(Scaling::Log10)
        } else if self.linear {
            Some(Scaling::Linear)
        } else {
            None
        }
    }

    /// `--bounds`, checked ([`parse_bounds`]).
    pub fn bounds(&self) -> Result<Option<(f64, f64)>> {
        parse_bounds(self.bounds.as_deref())
    }
}

/// Samples per cell crossing: `render`, `movie` and `project --interpolate`.
#[derive(Args, Debug, Clone)]
pub struct SamplingArgs {
    /// Samples per cell crossing.
    #[arg(long, default_value_t = 5)]
    pub samples_per_cell: usize,
}

impl SamplingArgs {
    /// `--samples-per-cell`, checked ([`check_samples_per_cell`]).
    pub fn samples_per_cell(&self) -> Result<usize> {
        check_samples_per_cell(self.samples_per_cell)
    }
}

/// The tile size of `render`, `movie` and `project`.
#[derive(Args, Debug, Clone)]
pub struct TileArgs {
    /// Images larger than N x N pixels are rendered, composited and written in N x N tiles.
    #[arg(long, default_value_t = 2048)]
    pub tile_size: usize,
}

impl TileArgs {
    /// `--tile-size`, checked ([`check_tile_size`]).
    pub fn tile_size(&self) -> Result<usize> {
        check_tile_size(self.tile_size)
    }
}

/// The image files of `render` (and `movie`) and `project`.
#[derive(Args, Debug, Clone)]
pub struct ImageOutputArgs {
    /// Output PNG.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Raw float32 [H][W][4] RGBA .npy.
    #[arg(long)]
    pub raw: Option<PathBuf>,
}

/// A scene file read by `render` (and `movie`) and `project`.
#[derive(Args, Debug, Clone)]
pub struct SceneArgs {
    /// Read the settings from a TOML scene file (docs/scene.md); flags given
    /// beside it override its values.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Write none of the --scene file's outputs (-o, --raw, --exr, ...):
    /// only those named on the command line. A --metadata sidecar's
    /// outputs are never replayed.
    #[arg(long)]
    pub no_scene_outputs: bool,
}

/// `--tile-size N`: from 1 to [`crate::budget::MAX_IMAGE_SIDE`].
pub fn check_tile_size(n: usize) -> Result<usize> {
    let max = crate::budget::MAX_IMAGE_SIDE;
    if !(1..=max).contains(&n) {
        return Err(Error::invalid(format!("--tile-size {n}: must be from 1 to {max}")));
    }
    Ok(n)
}

/// `--samples-per-cell N`: from 1 to [`crate::budget::MAX_SAMPLES_PER_CELL`].
pub fn check_samples_per_cell(n: usize) -> Result<usize> {
    let max = crate::budget::MAX_SAMPLES_PER_CELL;
    if !(1..=max).contains(&n) {
        return Err(Error::invalid(format!("--samples-per-cell {n}: must be from 1 to {max}")));
    }
    Ok(n)
}

/// `--bounds LO,HI`: two finite numbers, LO below HI, whose difference is
/// finite (one check for `render`, `project`, `movie` and `tf`).
fn parse_bounds(b: Option<&str>) -> Result<Option<(f64, f64)>> {
    let Some(text) = b else { return Ok(None) };
    let (a, b) = parse_pair("bounds", text, false)?;
    // Both finite (parse_pair), so no NaN to refuse.
    if b <= a {
        return Err(Error::invalid(format!("--bounds {text}: LO must be below HI")));
    }
    if !(b - a).is_finite() {
        return Err(Error::invalid(format!("--bounds {text}: HI - LO overflows; give a narrower range")));
    }
    Ok(Some((a, b)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::budget::{MAX_IMAGE_SIDE, MAX_SAMPLES_PER_CELL};

    #[test]
    fn tile_sizes_are_from_one_to_the_largest_image_side() {
        assert_eq!(check_tile_size(1).unwrap(), 1);
        assert_eq!(check_tile_size(MAX_IMAGE_SIDE).unwrap(), MAX_IMAGE_SIDE);
        assert_eq!(
            check_tile_size(0).unwrap_err().to_string(),
            format!("invalid setting: --tile-size 0: must be from 1 to {MAX_IMAGE_SIDE}")
        );
        let above = MAX_IMAGE_SIDE + 1;
        assert_eq!(
            check_tile_size(above).unwrap_err().to_string(),
            format!("invalid setting: --tile-size {above}: must be from 1 to {MAX_IMAGE_SIDE}")
        );
    }

    #[test]
    fn samples_per_cell_are_from_one_to_the_most() {
        assert_eq!(check_samples_per_cell(1).unwrap(), 1);
        assert_eq!(check_samples_per_cell(MAX_SAMPLES_PER_CELL).unwrap(), MAX_SAMPLES_PER_CELL);
        assert_eq!(
            check_samples_per_cell(0).unwrap_err().to_string(),
            format!("invalid setting: --samples-per-cell 0: must be from 1 to {MAX_SAMPLES_PER_CELL}")
        );
        let above = MAX_SAMPLES_PER_CELL + 1;
        assert_eq!(
            check_samples_per_cell(above).unwrap_err().to_string(),
            format!("invalid setting: --samples-per-cell {above}: must be from 1 to {MAX_SAMPLES_PER_CELL}")
        );
    }
}
