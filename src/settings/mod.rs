//! Validated settings: what the CLI (or a library caller) asks of a run,
//! converted once from the raw arguments. Only these flow into the
//! commands ([`crate::commands`]).

mod camera;
mod movie;

pub use crate::camera::LensKind;
pub use camera::CameraSettings;
pub use movie::{ffmpeg_limit, frame_path, movie_cameras, movie_views, MovieSettings};

use crate::camera::Camera;
use crate::composite::Strategy;
use crate::error::{Error, Result};
use crate::raycast::{self, PathUnit};
use crate::volume::Scaling;
use glam::DVec3;
use std::path::PathBuf;

#[derive(Clone, Debug)]
pub struct DataSettings {
    pub dataset: String,
    pub field: Option<String>,
    pub max_level: Option<u32>,
    pub ghost_zones: bool,
    pub brick_size: i64,
    /// Force an input format instead of detecting it.
    pub format: Option<crate::data::Format>,
    /// The scene file the settings came from (an input: no output may
    /// replace it).
    pub scene_file: Option<PathBuf>,
    /// Independent or collective (MPI-IO) reads.
    pub io: IoMode,
    /// `--metrics FILE.jsonl`.
    pub metrics: Option<PathBuf>,
    /// `--quiet`: no progress bars or lines.
    pub quiet: bool,
}

/// Gradient lighting: the light's direction in the camera frame (up,
/// towards the viewer, right: yt's `light_dir`, which moves with the
/// camera), its per-channel strength, and the model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LightSettings {
    pub dir: DVec3,
    pub rgb: [f64; 3],
    /// yt 4.4.3's model (`--yt-light`), see [`raycast::Light`].
    pub yt: bool,
}

impl LightSettings {
    /// The light for `cam`: its direction in world coordinates.
    pub fn for_camera(&self, cam: &Camera) -> raycast::Light {
        let (forward, up, right) = match cam {
            Camera::PlaneParallel(p) => (p.normal, p.up, p.right),
            Camera::Central(c) => (c.forward, c.up, c.right),
        };
        let d = self.dir.x * up - self.dir.y * forward + self.dir.z * right;
        raycast::Light { dir: d.normalize(), rgb: self.rgb, yt: self.yt }
    }
}

/// How ranks read their data (`--io`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum IoMode {
    /// Each rank reads its own boxes with its own calls.
    #[default]
    Independent,
    /// The ranks that share a file read it together, through parallel HDF5
    /// (MPI-IO two-phase aggregation); see [`crate::data::collective`].
    Collective,
}

impl std::str::FromStr for IoMode {
    type Err = Error;
    fn from_str(s: &str) -> Result<IoMode> {
        match s {
            "independent" => Ok(IoMode::Independent),
            "collective" => Ok(IoMode::Collective),
            _ => Err(Error::invalid(format!("--io '{s}': expected independent or collective"))),
        }
    }
}

/// How a stereo render lays out its two eyes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StereoMode {
    /// Two images, `OUT_left.png` and `OUT_right.png` (yt's `split`).
    Pair,
    /// One image twice as wide: left eye on the left.
    SideBySide,
    /// One image twice as high: left eye on top.
    TopBottom,
}

/// Stereo: two eyes `separation` apart (code length; default the view
/// width / 200, yt's relative separation 0.005), left eye at `-separation/2`
/// along `right`. The perspective lens shifts its eye (parallel axes); the
/// spherical lens makes omni-directional stereo.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stereo {
    pub mode: StereoMode,
    pub separation: Option<f64>,
}

/// A volume render.
#[derive(Clone, Debug)]
pub struct RenderSettings {
    pub data: DataSettings,
    pub camera: CameraSettings,
    /// Stereo eyes (`None`: one image).
    pub stereo: Option<Stereo>,
    /// Lines drawn into the volume (domain box, grids, axes).
    pub annotations: crate::annotate::Annotations,
    /// `None`: log10 when the field is positive.
    pub scaling: Option<Scaling>,
    pub bounds: Option<(f64, f64)>,
    pub tf: Option<String>,
    /// A multivariate transfer function file (`--tf-file`).
    pub tf_file: Option<PathBuf>,
    pub grey_opacity: bool,
    /// Gradient lighting (`--light`).
    pub light: Option<LightSettings>,
    pub samples_per_cell: usize,
    pub path_unit: PathUnit,
    /// Empty-space skipping (`--no-skip-empty` turns it off).
    pub skip_empty: bool,
    /// Early termination's threshold (`None`: `--no-early-termination`).
    pub early_termination: Option<f64>,
    /// Pre-integrated segments (`--preintegrate`).
    pub preintegrate: bool,
    /// The sampling kernel's instructions (the CLI's: `BRICKCAST_SIMD`).
    pub simd: raycast::Simd,
    pub output: Option<PathBuf>,
    pub raw: Option<PathBuf>,
    /// The transfer function over the field's histogram (`--tf-plot`).
    pub tf_plot: Option<PathBuf>,
    /// OpenEXR float RGBA (`--exr`).
    pub exr: Option<PathBuf>,
    /// What the outputs record about the run (PNG text, `--metadata`).
    pub metadata: crate::output::metadata::Metadata,
    pub sigma_clip: Option<f64>,
    pub png16: bool,
    /// How the PNG shows colours above its exposure (hue-true by default).
    pub display: crate::output::Display,
    pub composite: Strategy,
    /// Images of more than `tile_size^2` pixels are rendered and composited
    /// in tiles of `tile_size^2`, and written without a gather.
    pub tile_size: usize,
}

/// An off-axis projection.
#[derive(Clone, Debug)]
pub struct ProjectSettings {
    pub data: DataSettings,
    pub camera: CameraSettings,
    pub weight: Option<String>,
    pub output: Option<PathBuf>,
    pub raw: Option<PathBuf>,
    /// FITS float64 image (`--fits`).
    pub fits: Option<PathBuf>,
    /// What the outputs record about the run (PNG text, `--metadata`).
    pub metadata: crate::output::metadata::Metadata,
    /// A colorbar on the PNG (`--colorbar`).
    pub colorbar: bool,
    /// Images of more than `tile_size^2` pixels are projected tile by tile
    /// and never held whole.
    pub tile_size: usize,
    pub cmap: String,
    /// Method (integrate, max, min) and interpolation.
    pub options: raycast::ProjectOptions,
}

/// The transfer-function helper (`brickcast tf`).
#[derive(Clone, Debug)]
pub struct TfSettings {
    pub data: DataSettings,
    pub scaling: Option<Scaling>,
    pub bounds: Option<(f64, f64)>,
    pub tf: Option<String>,
    pub grey_opacity: bool,
    pub bins: usize,
    pub weight: crate::tfhelper::Weight,
    pub output: Option<PathBuf>,
    pub csv: Option<PathBuf>,
}

impl DataSettings {
    /// `--field A,B,...`: the fields a transfer function of several fields
    /// takes (the first is the render's field).
    pub fn field_list(&self) -> Vec<String> {
        self.field
            .as_deref()
            .map(|f| f.split(',').map(|x| x.trim().to_string()).filter(|x| !x.is_empty()).collect())
            .unwrap_or_default()
    }

    /// Refuse a `--field` list where one field is meant.
    pub fn one_field(&self, what: &str) -> Result<()> {
        if self.field_list().len() > 1 {
            return Err(Error::invalid(format!(
                "--field {}: {what} takes one field (a list is for --tf planck and --tf projection)",
                self.field.as_deref().unwrap_or("")
            )));
        }
        Ok(())
    }
}
