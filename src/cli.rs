//! Command-line interface: raw arguments are parsed once (clap) and turned
//! into validated pipeline settings; nothing else reads the arguments.

use crate::camera::LensKind;
use crate::composite::Strategy;
use crate::error::{Error, Result};
use crate::raycast::PathUnit;
use crate::scaling;
use crate::settings::{CameraSettings, DataSettings, IoMode, ProjectSettings, RenderSettings, Stereo, StereoMode};
use crate::volume::Scaling;
use clap::builder::PossibleValue;
use clap::{Args, Parser, Subcommand, ValueEnum};
use glam::DVec3;
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(name = "brickcast", version, about = "MPI-first volume renderer for AMR simulation data")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Volume-render a field (emission/absorption through a transfer function).
    Render(RenderArgs),
    /// Render the frames of a camera motion from one build of the bricks
    /// (-o DIR/frame_%04d.png), and an MP4 with ffmpeg.
    Movie(MovieArgs),
    /// Off-axis projection: the line integral of a field (optionally weighted).
    Project(ProjectArgs),
    /// Describe a dataset: levels, grids, cells, fields, domain, extrema.
    Info(InfoArgs),
    /// Transfer-function helper: the finest data's extrema and histogram,
    /// recommended bounds, and a plot of the transfer function over it.
    Tf(TfArgs),
    /// Scaling studies from --metrics records: `report` (CSV, plots and a
    /// summary of the runs) and `predict` (a cost model calibrated on the
    /// runs, extrapolated to other rank counts and images; docs/tuning.md).
    Scaling(ScalingArgs),
}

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

#[derive(Args, Debug, Clone)]
pub struct CameraArgs {
    /// Focus point X,Y,Z (default: domain centre).
    #[arg(long, allow_hyphen_values = true)]
    pub center: Option<String>,
    /// View direction X,Y,Z (from the eye into the scene).
    #[arg(long, default_value = "1,1,1", allow_hyphen_values = true)]
    pub normal: String,
    /// Up direction X,Y,Z.
    #[arg(long, default_value = "0,0,1", allow_hyphen_values = true)]
    pub north: String,
    /// Image width W, or W,H (code length; default: the domain's largest extent).
    #[arg(long)]
    pub width: Option<String>,
    /// Slab depth along the normal (default: the width).
    #[arg(long)]
    pub depth: Option<f64>,
    /// N or WxH pixels (spherical: N gives N x N/2).
    #[arg(long, default_value = "512")]
    pub resolution: String,
    /// Lens: plane-parallel (orthographic), perspective (pinhole), fisheye
    /// (equidistant, dome master) or spherical (equirectangular all-sky).
    #[arg(long, value_enum, default_value_t = LensKind::PlaneParallel)]
    pub lens: LensKind,
    /// Eye X,Y,Z of a central lens; it looks at --center (default:
    /// perspective backs off along -normal until the default width fills
    /// the fov; fisheye and spherical sit at the centre, looking along
    /// --normal).
    #[arg(long, allow_hyphen_values = true)]
    pub position: Option<String>,
    /// Field of view in degrees: horizontal for perspective (default 60, <
    /// 180), of the disc for fisheye (default 180, up to 360).
    #[arg(long, allow_negative_numbers = true)]
    pub fov: Option<f64>,
    /// Near clipping distance of a central lens (along the view for
    /// perspective, along the ray otherwise; default 0).
    #[arg(long, allow_negative_numbers = true)]
    pub near: Option<f64>,
    /// Far clipping distance of a central lens (default: none).
    #[arg(long, allow_negative_numbers = true)]
    pub far: Option<f64>,
    /// yt 4.4.3's rays for the central lens (docs/cameras.md): --position
    /// is yt's center, --normal its view, --depth its ray length (W2, the
    /// fisheye radius or W0) and --width the perspective image plane.
    #[arg(long)]
    pub yt_lens: bool,
}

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

// The domain enums as flag values (clap stays in the CLI): each value's
// name, and its help where `--help` lists one.

impl ValueEnum for LensKind {
    fn value_variants<'a>() -> &'a [Self] {
        &LensKind::ALL
    }
    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(self.name()))
    }
}

impl ValueEnum for StereoMode {
    fn value_variants<'a>() -> &'a [Self] {
        &[StereoMode::Pair, StereoMode::SideBySide, StereoMode::TopBottom]
    }
    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(match self {
            StereoMode::Pair => "pair",
            StereoMode::SideBySide => "side-by-side",
            StereoMode::TopBottom => "top-bottom",
        }))
    }
}

impl ValueEnum for PathUnit {
    fn value_variants<'a>() -> &'a [Self] {
        &[PathUnit::Code, PathUnit::Depth]
    }
    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(match self {
            PathUnit::Code => PossibleValue::new("code").help("Code length"),
            PathUnit::Depth => PossibleValue::new("depth").help("Fractions of the slab depth (yt's convention)"),
        })
    }
}

impl ValueEnum for Strategy {
    fn value_variants<'a>() -> &'a [Self] {
        &[Strategy::BinarySwap, Strategy::Tree]
    }
    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(match self {
            Strategy::BinarySwap => PossibleValue::new("binary-swap")
                .help("Binary swap (radix-k for non-powers of two): each rank ends with 1/P of the image"),
            Strategy::Tree => {
                PossibleValue::new("tree").help("Tree reduction (yt's scheme): full images travel up a binary tree")
            }
        })
    }
}

/// A flag parsed by its settings type's `FromStr` (`--io`), refusing a bad
/// value with that type's own message, as the settings checks do (not
/// clap's "invalid value ... for ...").
#[derive(Clone, Debug)]
struct SettingParser<T>(std::marker::PhantomData<T>);

impl<T> Default for SettingParser<T> {
    fn default() -> Self {
        SettingParser(std::marker::PhantomData)
    }
}

impl<T> clap::builder::TypedValueParser for SettingParser<T>
where
    T: std::str::FromStr<Err = Error> + Clone + Send + Sync + 'static,
{
    type Value = T;
    fn parse_ref(
        &self,
        cmd: &clap::Command,
        _arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> std::result::Result<T, clap::Error> {
        let text = value.to_str().ok_or_else(|| clap::Error::new(clap::error::ErrorKind::InvalidUtf8).with_cmd(cmd))?;
        text.parse().map_err(|e: Error| clap::Error::raw(clap::error::ErrorKind::InvalidValue, e))
    }
}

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

#[derive(Args, Debug)]
pub struct MovieArgs {
    #[command(flatten)]
    pub render: RenderArgs,
    /// Number of frames.
    #[arg(long, default_value_t = 36)]
    pub frames: usize,
    /// Orbit about the up axis through the focus: frame i of N turned by DEG*i/N
    /// degrees (360 loops).
    #[arg(long, allow_hyphen_values = true)]
    pub orbit: Option<f64>,
    /// Zoom by F over the movie (frame i by F^(i/(N-1))): the eye moves towards the
    /// focus (plane-parallel: the width shrinks).
    #[arg(long, allow_negative_numbers = true)]
    pub zoom: Option<f64>,
    /// Render only frame I (the image the whole movie gives it).
    #[arg(long)]
    pub frame: Option<usize>,
    /// Frames per second of the MP4.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// The MP4 to write (default: the frame pattern without its number, .mp4).
    #[arg(long)]
    pub mp4: Option<PathBuf>,
    /// Write frames only, no MP4.
    #[arg(long, conflicts_with = "mp4")]
    pub no_mp4: bool,
    /// Split the ranks into G groups, each holding the whole decomposition over
    /// its ranks and rendering every G-th frame (throughput at scale).
    #[arg(long, default_value_t = 1)]
    pub frame_groups: usize,
    /// Longest ffmpeg may take for the MP4, seconds (default 60 + 1 a
    /// frame); it is stopped after that and the run fails.
    #[arg(long)]
    pub mp4_timeout: Option<f64>,
}

impl MovieArgs {
    pub fn settings(&self) -> Result<(RenderSettings, crate::settings::MovieSettings)> {
        let r = self.render.settings()?;
        if self.frame_groups == 0 {
            return Err(Error::invalid("--frame-groups 0: must be at least 1"));
        }
        if let Some(i) = self.frame.filter(|&i| i >= self.frames) {
            return Err(Error::invalid(format!(
                "--frame {i}: the movie has frames 0 to {}",
                self.frames.saturating_sub(1)
            )));
        }
        let m = crate::settings::MovieSettings {
            frames: self.frames,
            orbit: self.orbit.map(|d| finite("orbit", d)).transpose()?,
            zoom: self.zoom.map(|d| finite("zoom", d)).transpose()?,
            keyframes: Vec::new(),
            only_frame: self.frame,
            fps: finite("fps", self.fps)?,
            mp4: self.mp4.clone(),
            no_mp4: self.no_mp4,
            frame_groups: self.frame_groups,
            mp4_timeout: match self.mp4_timeout {
                Some(t) if t > 0.0 && t <= 1e6 => Some(std::time::Duration::from_secs_f64(t)),
                Some(t) => return Err(Error::invalid(format!("--mp4-timeout {t}: must be in (0, 1e6] seconds"))),
                None => None,
            },
        };
        m.check()?;
        Ok((r, m))
    }
}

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

fn parse_vec(name: &str, s: &str) -> Result<DVec3> {
    let e = crate::scene_file::echo(s);
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| Error::invalid(format!("--{name} '{e}': expected X,Y,Z")))?;
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        return Err(Error::invalid(format!("--{name} '{e}': expected three finite numbers X,Y,Z")));
    }
    Ok(DVec3::new(v[0], v[1], v[2]))
}

/// `A` or `A,B` (`single` allows the one-number form, meaning `A,A`), finite.
fn parse_pair(name: &str, s: &str, single: bool) -> Result<(f64, f64)> {
    let e = crate::scene_file::echo(s);
    let form = if single { "W or W,H" } else { "LO,HI" };
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| Error::invalid(format!("--{name} '{e}': expected {form} (numbers)")))?;
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(Error::invalid(format!("--{name} '{e}': {x} is not a finite number")));
    }
    match v.as_slice() {
        [a] if single => Ok((*a, *a)),
        [a, b] => Ok((*a, *b)),
        _ => Err(Error::invalid(format!("--{name} '{e}': expected {form}"))),
    }
}

fn parse_resolution(s: &str) -> Result<(usize, usize)> {
    let e = crate::scene_file::echo(s);
    let bad = || Error::invalid(format!("--resolution '{e}': expected N or WxH with positive integers"));
    let (w, h) = match s.split_once(['x', 'X']) {
        Some((a, b)) => (a.trim().parse::<usize>().map_err(|_| bad())?, b.trim().parse::<usize>().map_err(|_| bad())?),
        None => {
            let n = s.trim().parse::<usize>().map_err(|_| bad())?;
            (n, n)
        }
    };
    if w == 0 || h == 0 {
        return Err(Error::invalid(format!("--resolution '{e}': must be at least 1x1")));
    }
    let max = crate::budget::MAX_IMAGE_SIDE;
    if w > max || h > max {
        return Err(Error::invalid(format!("--resolution '{e}': each side must be at most {max} pixels")));
    }
    Ok((w, h))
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

/// A flag's value must be a finite number.
fn finite(flag: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::invalid(format!("--{flag} {v}: must be a finite number")))
    }
}

impl CameraArgs {
    pub fn settings(&self) -> Result<CameraSettings> {
        let width = self.width.as_deref().map(|w| parse_pair("width", w, true)).transpose()?;
        if let Some((a, b)) = width {
            if !(a > 0.0 && b > 0.0) {
                return Err(Error::invalid(format!("--width {a},{b}: must be positive lengths")));
            }
        }
        if let Some(d) = self.depth {
            if !(d > 0.0 && d.is_finite()) {
                return Err(Error::invalid(format!("--depth {d}: must be a finite positive length")));
            }
        }
        let normal = parse_vec("normal", &self.normal)?;
        if !(normal.length() > 0.0 && normal.length().is_finite()) {
            return Err(Error::invalid(format!("--normal {}: must be a non-zero finite vector", self.normal)));
        }
        let north = parse_vec("north", &self.north)?;
        if !(north.length() > 0.0 && north.length().is_finite()) {
            return Err(Error::invalid(format!("--north {}: must be a non-zero finite vector", self.north)));
        }
        let np = north - north.dot(normal.normalize()) * normal.normalize();
        if np.length() <= 1e-9 * north.length() || north.length() == 0.0 {
            return Err(Error::invalid(format!(
                "--north {} is parallel to --normal {}: choose another north",
                self.north, self.normal
            )));
        }
        // What can be checked without the dataset, checked here (so a
        // dumped scene is a valid one); the rest when the camera is resolved.
        let fov = self.fov.map(|f| finite("fov", f)).transpose()?;
        if let Some(f) = fov {
            self.lens.check_fov(f)?;
        }
        let near = self.near.map(|f| finite("near", f)).transpose()?;
        let far = self.far.map(|f| finite("far", f)).transpose()?;
        if near.is_some_and(|n| n < 0.0) || matches!((near, far), (n, Some(f)) if f <= n.unwrap_or(0.0)) {
            return Err(Error::invalid(format!(
                "--near {} and --far {}: need 0 <= near < far",
                near.unwrap_or(0.0),
                far.map_or("none".to_string(), |f| f.to_string())
            )));
        }
        Ok(CameraSettings {
            center: self.center.as_deref().map(|c| parse_vec("center", c)).transpose()?,
            normal,
            north,
            width,
            depth: self.depth,
            resolution: parse_resolution(&self.resolution)?,
            lens: self.lens,
            position: self.position.as_deref().map(|c| parse_vec("position", c)).transpose()?,
            fov,
            near,
            far,
            yt_lens: self.yt_lens,
            eye_offset: 0.0,
        })
    }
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
            // (The CLI's `BRICKCAST_SIMD` replaces it: `main`.)
            simd: crate::raycast::Simd::detect(),
            output: self.outputs.output.clone(),
            raw: self.outputs.raw.clone(),
            tf_plot: self.tf_plot.clone(),
            exr: self.exr.clone(),
            metadata: crate::output::metadata::Metadata { sidecar: self.metadata.clone(), ..Default::default() },
            sigma_clip: if self.display_max { None } else { Some(self.sigma_clip) },
            png16: self.png16,
            tile_size,
            composite: self.composite,
        })
    }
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
    use clap::CommandFactory;

    fn parse(args: &[&str]) -> std::result::Result<Cli, clap::Error> {
        Cli::try_parse_from([&["brickcast"][..], args].concat())
    }

    /// The settings error of a command line that parses.
    fn refused(args: &[&str]) -> String {
        let e = match parse(args).unwrap().command {
            Command::Render(a) => a.settings().map(|_| ()),
            Command::Movie(a) => a.settings().map(|_| ()),
            Command::Project(a) => a.settings().map(|_| ()),
            Command::Tf(a) => a.settings().map(|_| ()),
            _ => Ok(()),
        };
        e.err().map(|e| e.to_string()).unwrap_or_default()
    }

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

    #[test]
    fn every_command_checks_its_tile_size_and_samples() {
        let o = ["-o", "f_%03d.png"];
        for cmd in ["render", "movie", "project"] {
            let at = |flag: &str, v: &str, extra: &[&str]| refused(&[&[cmd, "demo", flag, v][..], &o, extra].concat());
            assert!(at("--tile-size", "0", &[]).contains("--tile-size 0: must be from 1"), "{cmd}");
            assert_eq!(at("--tile-size", &MAX_IMAGE_SIDE.to_string(), &[]), "", "{cmd}");
            let interpolate: &[&str] = if cmd == "project" { &["--interpolate"] } else { &[] };
            assert!(
                at("--samples-per-cell", "0", interpolate).contains("--samples-per-cell 0: must be from 1"),
                "{cmd}"
            );
            let most = MAX_SAMPLES_PER_CELL.to_string();
            assert_eq!(at("--samples-per-cell", &most, interpolate), "", "{cmd}");
        }
        // Projections without --interpolate take no samples.
        assert_eq!(refused(&["project", "demo", "--samples-per-cell", "0"]), "");
    }

    #[test]
    fn lenses_and_other_domain_values_parse_from_their_names() {
        for k in LensKind::ALL {
            let Command::Render(a) = parse(&["render", "demo", "--lens", k.name()]).unwrap().command else { panic!() };
            assert_eq!(a.camera.settings().unwrap().lens, k);
        }
        let Command::Render(a) = parse(&["render", "demo"]).unwrap().command else { panic!() };
        assert_eq!(
            (a.camera.lens, a.path_unit, a.composite, a.stereo),
            (LensKind::PlaneParallel, PathUnit::Code, Strategy::BinarySwap, None)
        );
        assert_eq!(a.data.io, IoMode::Independent);
        let args = [
            "render",
            "demo",
            "--path-unit",
            "depth",
            "--composite",
            "tree",
            "--stereo",
            "side-by-side",
            "--io",
            "collective",
        ];
        let Command::Render(a) = parse(&args).unwrap().command else { panic!() };
        assert_eq!(
            (a.path_unit, a.composite, a.stereo),
            (PathUnit::Depth, Strategy::Tree, Some(StereoMode::SideBySide))
        );
        assert_eq!(a.data.io, IoMode::Collective);
        // The lens's own fov range, before any data is read.
        assert_eq!(
            refused(&["render", "demo", "--lens", "fisheye", "--fov", "361"]),
            "invalid setting: --fov 361: a fisheye fov must lie in (0, 360] degrees"
        );
        assert_eq!(refused(&["render", "demo", "--lens", "spherical", "--fov", "400"]), "");
    }

    #[test]
    fn a_bad_io_mode_is_refused_with_the_settings_message() {
        let e = parse(&["tf", "demo", "--io", "bogus"]).unwrap_err();
        assert_eq!(e.kind(), clap::error::ErrorKind::InvalidValue);
        let text = e.render().to_string();
        assert_eq!(
            text.lines().next().unwrap(),
            "error: invalid setting: --io 'bogus': expected independent or collective"
        );
    }

    #[test]
    fn shared_flags_keep_each_command_s_help() {
        let cli = Cli::command();
        let help = |cmd: &str, id: &str| {
            let sub = cli.find_subcommand(cmd).unwrap();
            let arg = sub.get_arguments().find(|a| a.get_id() == id).unwrap_or_else(|| panic!("{cmd} --{id}"));
            arg.get_help().map(|h| h.to_string()).unwrap_or_default()
        };
        assert_eq!(
            help("render", "tile_size"),
            "Images larger than N x N pixels are rendered, composited and written in N x N tiles"
        );
        assert_eq!(help("movie", "tile_size"), help("render", "tile_size"));
        assert_eq!(
            help("project", "tile_size"),
            "Images larger than TILE^2 pixels are projected tile by tile and never held whole"
        );
        assert_eq!(help("render", "samples_per_cell"), "Samples per cell crossing");
        assert_eq!(help("project", "samples_per_cell"), "Samples per cell crossing with --interpolate");
        assert_eq!(help("render", "raw"), "Raw float32 [H][W][4] RGBA .npy");
        assert_eq!(help("project", "raw"), "Raw float32 [H][W] .npy");
        assert_eq!(help("project", "output"), "Output PNG (log colormap)");
        assert!(help("project", "scene")
            .starts_with("Read the settings from a TOML scene file ([data], [camera], [project]"));
        assert!(help("project", "no_scene_outputs")
            .ends_with("(-o, --raw, --fits, ...): only those named on the command line"));
        assert_eq!(help("render", "log"), "Render log10 of the field (default when the field is positive)");
        assert_eq!(help("tf", "log"), "log10 scaling (default: when the field is positive over two decades or more)");
        assert_eq!(help("tf", "linear"), "");
        assert_eq!(help("tf", "tf"), "The transfer function to plot (the render's --tf syntax)");
        assert_eq!(help("tf", "bounds"), "Histogram and transfer-function bounds LO,HI (in log10 with --log)");
    }
}
