//! `brickcast project`: the projection's arguments (the shared groups, with
//! help texts of its own) and their checks into [`ProjectSettings`].

use super::camera::CameraArgs;
use super::data::DataArgs;
use super::groups::{ImageOutputArgs, SamplingArgs, SceneArgs, TileArgs};
use crate::error::{Error, Result};
use crate::settings::ProjectSettings;
use clap::Args;
use std::path::PathBuf;

// The shared groups' help texts are render's; `project` words its own.
#[derive(Args, Debug)]
#[command(
    mut_arg("output", |a| a.help("Output PNG (log colormap)")),
    mut_arg("raw", |a| a.help("Raw float32 [H][W] .npy")),
    mut_arg("samples_per_cell", |a| a.help("Samples per cell crossing with --interpolate")),
    mut_arg("tile_size", |a| a.help("Images larger than TILE^2 pixels are projected tile by tile and never held whole")),
    mut_arg("scene", |a| a.help(
        "Read the settings from a TOML scene file ([data], [camera], [project], [output] tables; docs/scene.md); \
         flags given beside it override its values"
    )),
    mut_arg("no_scene_outputs", |a| a.help(
        "Write none of the --scene file's outputs (-o, --raw, --fits, ...): only those named on the command line"
    )),
)]
pub struct ProjectArgs {
    #[command(flatten)]
    pub data: DataArgs,
    #[command(flatten)]
    pub camera: CameraArgs,
    /// Weight field: the result is sum(f w dl) / sum(w dl).
    #[arg(long)]
    pub weight: Option<String>,
    #[command(flatten)]
    pub outputs: ImageOutputArgs,
    /// Colormap of the PNG.
    #[arg(long, default_value = "viridis")]
    pub cmap: String,
    /// integrate (the line integral), max (yt's mip) or min along each ray.
    #[arg(long, default_value = "integrate")]
    pub method: String,
    /// Integrate the trilinear interpolant (samples per cell crossing from
    /// --samples-per-cell) instead of the piecewise-constant cells.
    #[arg(long)]
    pub interpolate: bool,
    #[command(flatten)]
    pub sampling: SamplingArgs,
    /// FITS float64 image with the field, units, view and a WCS in the header.
    #[arg(long)]
    pub fits: Option<PathBuf>,
    /// A colorbar on the PNG, labelled in the projected quantity's values and units.
    #[arg(long)]
    pub colorbar: bool,
    #[command(flatten)]
    pub tiles: TileArgs,
    #[command(flatten)]
    pub scene: SceneArgs,
    /// A JSON sidecar of the run's metadata (as `render --metadata`).
    #[arg(long)]
    pub metadata: Option<PathBuf>,
}

impl ProjectArgs {
    pub fn settings(&self) -> Result<ProjectSettings> {
        crate::transfer::Colormap::by_name(&self.cmap)?;
        let mut data = self.data.settings()?;
        if self.data.brick_size.is_none() && !self.interpolate {
            data.brick_size = crate::budget::PROJECT_BRICK_SIZE;
        }
        // The scene file is an input: no output may replace it.
        data.scene_file = self.scene.scene.clone();
        Ok(ProjectSettings {
            data,
            camera: self.camera.settings()?,
            weight: self.weight.clone(),
            output: self.outputs.output.clone(),
            raw: self.outputs.raw.clone(),
            fits: self.fits.clone(),
            metadata: crate::output::metadata::Metadata {
                command: "project".into(),
                sidecar: self.metadata.clone(),
                ..Default::default()
            },
            colorbar: self.colorbar,
            tile_size: self.tiles.tile_size()?,
            cmap: self.cmap.clone(),
            options: crate::raycast::ProjectOptions {
                method: match self.method.as_str() {
                    "integrate" => crate::raycast::ProjectMethod::Integrate,
                    "max" | "mip" => crate::raycast::ProjectMethod::Max,
                    "min" => crate::raycast::ProjectMethod::Min,
                    m => return Err(Error::invalid(format!("--method '{m}': expected integrate, max or min"))),
                },
                interpolate: if self.interpolate { Some(self.sampling.samples_per_cell()?) } else { None },
                // (The CLI's `BRICKCAST_SIMD` replaces it: `main`.)
                simd: crate::raycast::Simd::detect(),
            },
        })
    }
}
