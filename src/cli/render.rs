//! `brickcast render`: the volume render's arguments (also the first part
//! of `movie`'s) and their checks into [`RenderSettings`], before any data
//! is read.

use super::camera::CameraArgs;
use super::data::DataArgs;
use super::groups::{ImageOutputArgs, SamplingArgs, SceneArgs, TfFlags, TileArgs};
use super::parse::{finite, parse_vec};
use crate::composite::Strategy;
use crate::error::{Error, Result};
use crate::raycast::PathUnit;
use crate::settings::{RenderSettings, Stereo, StereoMode};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct RenderArgs {
    #[command(flatten)]
    pub data: DataArgs,
    #[command(flatten)]
    pub camera: CameraArgs,
    #[command(flatten)]
    pub transfer: TfFlags,
    /// A multivariate transfer function from a TOML file (fields, tables,
    /// weights, channel links: docs/transfer-functions.md).
    #[arg(long, conflicts_with = "tf")]
    pub tf_file: Option<PathBuf>,
    /// Grey opacity: one absorption for all channels (occludes).
    #[arg(long)]
    pub grey_opacity: bool,
    /// Gradient lighting: emission shaded by the angle between the field's
    /// gradient and the light (no shadows).
    #[arg(long)]
    pub light: bool,
    /// Light direction in the camera frame (up, towards the viewer, right), as yt's light_dir.
    #[arg(long, default_value = "1,1,1", allow_hyphen_values = true)]
    pub light_dir: String,
    /// Light colour: the strength of the diffuse term per channel.
    #[arg(long, default_value = "1,1,1")]
    pub light_rgb: String,
    /// yt 4.4.3's lighting model (finite differences, emission quadratic in the table).
    #[arg(long)]
    pub yt_light: bool,
    #[command(flatten)]
    pub sampling: SamplingArgs,
    /// Unit of the path length in the opacity update.
    #[arg(long, value_enum, default_value_t = PathUnit::Code)]
    pub path_unit: PathUnit,
    /// Sample every brick and cell, also those whose values the transfer
    /// function maps to nothing (empty-space skipping is exact; this is for
    /// measuring it).
    #[arg(long)]
    pub no_skip_empty: bool,
    /// Integrate every ray to its end, however opaque.
    #[arg(long)]
    pub no_early_termination: bool,
    /// Pre-integrated segments (Engel et al. 2001): each sample takes the
    /// transfer function's mean over the values its segment spans, so thin
    /// layers are not missed between samples (a colour transfer function
    /// without --light; a portable kernel, slower than the sampled one).
    #[arg(long)]
    pub preintegrate: bool,
    /// Early termination: stop a ray once every channel's transmittance is
    /// below EPS / max(1, largest colour value); what it leaves out is at
    /// most EPS per channel and rank.
    #[arg(long, default_value_t = crate::raycast::RenderOptions::DEFAULT_TERMINATION, allow_negative_numbers = true)]
    pub termination: f64,
    #[command(flatten)]
    pub outputs: ImageOutputArgs,
    /// Also plot the transfer function over the field's histogram (PNG), as `brickcast tf` does.
    #[arg(long)]
    pub tf_plot: Option<PathBuf>,
    /// OpenEXR float RGBA (the raw values, like --raw).
    #[arg(long)]
    pub exr: Option<PathBuf>,
    /// A JSON sidecar of the run's metadata (scene, dataset, version, git
    /// revision, ranks x threads, timings); `--scene FILE.json` reads it back.
    #[arg(long)]
    pub metadata: Option<PathBuf>,
    /// PNG display scaling: mean + SIGMA std of the non-zero values (yt's sigma_clip).
    #[arg(long, default_value_t = 4.0, conflicts_with = "display_max")]
    pub sigma_clip: f64,
    /// PNG display scaling by the maximum (yt's default when no sigma_clip is given).
    #[arg(long)]
    pub display_max: bool,
    /// Write a 16-bit PNG.
    #[arg(long)]
    pub png16: bool,
    /// PNG: clip each channel to full brightness on its own, as yt's
    /// write_png does (bright colours drift in hue). Default: hue-true, a
    /// colour above 0.8 of the exposure is dimmed as a whole by a smooth
    /// shoulder, keeping its hue (docs/usage.md).
    #[arg(long)]
    pub clip_channels: bool,
    #[command(flatten)]
    pub tiles: TileArgs,
    /// Compositing across ranks.
    #[arg(long, value_enum, default_value_t = Strategy::BinarySwap)]
    pub composite: Strategy,
    /// Draw the domain box into the volume (at its depth: gas in front hides it).
    #[arg(long)]
    pub draw_domain: bool,
    /// Draw grid outlines coloured by level, levels up to MAXLEVEL (default all).
    #[arg(long, num_args = 0..=1, default_missing_value = "1000")]
    pub draw_grids: Option<u32>,
    /// Draw a coordinate-axes triad at the domain's lower corner (x red, y green, z blue).
    #[arg(long)]
    pub draw_axes: bool,
    /// Draw a colorbar of the transfer function with the field, scaling and units (PNG only).
    #[arg(long)]
    pub colorbar: bool,
    /// Width of the drawn lines, pixels.
    #[arg(long, default_value_t = 1.5, allow_negative_numbers = true)]
    pub line_width: f64,
    /// Opacity of the drawn lines.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub line_alpha: f64,
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Write the scene these flags describe as TOML (docs/scene.md); with
    /// no -o/--raw, only that.
    #[arg(long)]
    pub dump_scene: Option<PathBuf>,
    /// Stereo: two eyes, written as OUT_left/OUT_right (pair) or in one
    /// image (side-by-side, top-bottom). Perspective: parallel eyes;
    /// spherical: omni-directional stereo.
    #[arg(long, value_enum)]
    pub stereo: Option<StereoMode>,
    /// Distance between the stereo eyes (code length; default: the view
    /// width / 200).
    #[arg(long, requires = "stereo", allow_negative_numbers = true)]
    pub eye_separation: Option<f64>,
}

impl RenderArgs {
    pub fn settings(&self) -> Result<RenderSettings> {
        if !(self.sigma_clip > 0.0 && self.sigma_clip.is_finite()) {
            return Err(Error::invalid(format!("--sigma-clip {}: must be a finite positive number", self.sigma_clip)));
        }
        let tile_size = self.tiles.tile_size()?;
        let samples_per_cell = self.sampling.samples_per_cell()?;
        if !(self.termination > 0.0 && self.termination < 1.0) {
            return Err(Error::invalid(format!("--termination {}: must be above 0 and below 1", self.termination)));
        }
        let bounds = self.transfer.bounds()?;
        // The transfer function's syntax and tables, before any data is read
        // (its final bounds come from the data).
        if let Some(spec) = &self.transfer.tf {
            match (crate::transfer::multi::PlanckSpec::parse(spec), crate::transfer::multi::ProjectionSpec::parse(spec))
            {
                (Some(p), _) => {
                    p?;
                }
                (_, Some(p)) => {
                    p?;
                }
                _ if spec.trim().starts_with("multivariate") => {}
                _ => {
                    crate::transfer::parse_spec(spec, bounds.unwrap_or((0.0, 1.0)), self.grey_opacity)?;
                }
            }
        }
        if !(self.line_width > 0.0 && self.line_width <= 100.0) {
            return Err(Error::invalid(format!("--line-width {}: must be in (0, 100] pixels", self.line_width)));
        }
        if !(0.0..=1.0).contains(&self.line_alpha) {
            return Err(Error::invalid(format!("--line-alpha {}: must be in [0, 1]", self.line_alpha)));
        }
        let mut data = self.data.settings()?;
        data.scene_file = self.scene.scene.clone();
        Ok(RenderSettings {
            annotations: crate::annotate::Annotations {
                domain: self.draw_domain,
                grids: self.draw_grids,
                axes: self.draw_axes,
                width: self.line_width,
                alpha: self.line_alpha,
                colorbar: self.colorbar,
            },
            data,
            camera: self.camera.settings()?,
            stereo: self
                .stereo
                .map(|mode| -> Result<Stereo> {
                    Ok(Stereo {
                        mode,
                        separation: self.eye_separation.map(|d| finite("eye-separation", d)).transpose()?,
                    })
                })
                .transpose()?,
            scaling: self.transfer.scaling(),
            bounds,
            tf: self.transfer.tf.clone(),
            tf_file: self.tf_file.clone(),
            grey_opacity: self.grey_opacity,
            light: if self.light || self.yt_light {
                let dir = parse_vec("light-dir", &self.light_dir)?;
                // Finite components (parse_vec): the length is never NaN.
                if dir.length() <= 0.0 {
                    return Err(Error::invalid(format!("--light-dir {}: must be a non-zero vector", self.light_dir)));
                }
                let rgb = parse_vec("light-rgb", &self.light_rgb)?;
                if rgb.min_element() < 0.0 || rgb.max_element() > 1e6 {
                    return Err(Error::invalid(format!("--light-rgb {}: each must be from 0 to 1e6", self.light_rgb)));
                }
                Some(crate::settings::LightSettings { dir, rgb: rgb.to_array(), yt: self.yt_light })
            } else {
                None
            },
            samples_per_cell,
            path_unit: self.path_unit,
            skip_empty: !self.no_skip_empty,
            early_termination: (!self.no_early_termination).then_some(self.termination),
            preintegrate: self.preintegrate,
            // (The CLI's `BRICKCAST_SIMD` replaces it: `main`.)
            simd: crate::raycast::Simd::detect(),
            output: self.outputs.output.clone(),
            raw: self.outputs.raw.clone(),
            tf_plot: self.tf_plot.clone(),
            exr: self.exr.clone(),
            metadata: crate::output::metadata::Metadata { sidecar: self.metadata.clone(), ..Default::default() },
            sigma_clip: if self.display_max { None } else { Some(self.sigma_clip) },
            png16: self.png16,
            display: if self.clip_channels { crate::output::Display::Clip } else { crate::output::Display::Hue },
            tile_size,
            composite: self.composite,
        })
    }
}
