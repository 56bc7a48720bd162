//! The one place that knows the stage order:
//! load -> decompose -> read (build bricks) -> render -> composite -> write.
//!
//! Everything here works on validated [`RenderSettings`]/[`ProjectSettings`]
//! and a [`Comm`]; the CLI only builds settings. Rank 0 writes the outputs.

use crate::amr::{Dataset, Hierarchy};
use crate::camera::{Camera, Lens, PixelRect, PlaneParallel};
use crate::comm::{Comm, ReduceOp};
use crate::composite;
use crate::composite::Strategy;
use crate::decompose::Decomposition;
use crate::error::{Error, Result};
use crate::fault;
use crate::image::{RgbaImage, ScalarImage};
use crate::kdtree::KdTree;
use crate::output;
pub use crate::output::plan::Kind;
use crate::output::plan::OutputPlan;
use crate::raycast::{self, PathUnit, RenderOptions};
use crate::telemetry::Telemetry;
use crate::transfer::{self, ColorTransferFunction, Colormap};
use crate::volume::{Contents, Scaling, Volume, VolumeOptions};
use glam::DVec3;
use std::path::{Path, PathBuf};

/// Which lens a camera uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LensKind {
    #[default]
    PlaneParallel,
    Perspective,
    Fisheye,
    Spherical,
}

/// Camera settings; `None` means "from the dataset" (see [`CameraSettings::resolve`]).
#[derive(Clone, Debug)]
pub struct CameraSettings {
    pub center: Option<DVec3>,
    pub normal: DVec3,
    pub north: DVec3,
    pub width: Option<(f64, f64)>,
    pub depth: Option<f64>,
    pub resolution: (usize, usize),
    pub lens: LensKind,
    /// The eye of a central lens (default: see [`CameraSettings::resolve`]).
    pub position: Option<DVec3>,
    /// Field of view in degrees (perspective: horizontal, default 60;
    /// fisheye: of the disc, default 180).
    pub fov: Option<f64>,
    /// Clipping distances of a central lens (default 0 and unbounded).
    pub near: Option<f64>,
    pub far: Option<f64>,
    /// yt 4.4.3's rays for the central lenses (`--yt-lens`): the ray
    /// length is `depth` (perspective: W2, the image plane's distance, with
    /// `width` its extent; fisheye: the radius; spherical: W0), the view
    /// direction is `normal`.
    pub yt_lens: bool,
    /// A stereo eye: the eye moved by this much along `right` (perspective)
    /// or the omni-directional stereo offset (spherical); negative = left.
    pub eye_offset: f64,
}

impl Default for CameraSettings {
    fn default() -> Self {
        CameraSettings {
            center: None,
            normal: DVec3::new(1.0, 1.0, 1.0),
            north: DVec3::new(0.0, 0.0, 1.0),
            width: None,
            depth: None,
            resolution: (512, 512),
            lens: LensKind::PlaneParallel,
            position: None,
            fov: None,
            near: None,
            far: None,
            yt_lens: false,
            eye_offset: 0.0,
        }
    }
}

impl CameraSettings {
    /// The camera these settings describe for the dataset `h`.
    ///
    /// Plane-parallel: see [`CameraSettings::resolve_plane`]. Central
    /// lenses: the eye is `position`; without it, the perspective eye sits
    /// on the -normal side of the centre at the distance where the default
    /// width fills the fov, and the fisheye and spherical eyes at the
    /// centre. They look at `center` (default: the domain centre) when a
    /// position is given, else along `normal`.
    pub fn resolve(&self, h: &Hierarchy) -> Result<Camera> {
        use crate::camera::{Central, CentralKind, Compat};
        let kind = match self.lens {
            LensKind::PlaneParallel => {
                if self.position.is_some() || self.fov.is_some() || self.near.is_some() || self.far.is_some() {
                    return Err(Error::invalid(
                        "--position, --fov, --near and --far belong to --lens perspective, fisheye or spherical",
                    ));
                }
                if self.yt_lens {
                    return Err(Error::invalid("--yt-lens belongs to --lens perspective, fisheye or spherical"));
                }
                if self.eye_offset != 0.0 {
                    return Err(Error::invalid(
                        "--stereo needs --lens perspective or spherical (yt's plane-parallel pair: see docs/cameras.md)",
                    ));
                }
                return Ok(Camera::PlaneParallel(self.resolve_plane(h)?));
            }
            LensKind::Perspective => CentralKind::Perspective,
            LensKind::Fisheye => CentralKind::Fisheye,
            LensKind::Spherical => CentralKind::Spherical,
        };
        let (nx, mut ny) = self.resolution;
        if kind == CentralKind::Fisheye && nx != ny {
            return Err(Error::invalid(format!("--lens fisheye makes a square image: --resolution {nx}x{ny}")));
        }
        if kind == CentralKind::Spherical && nx == ny && !self.yt_lens {
            ny = (nx / 2).max(1); // 2:1 from one number
        }
        let fov = self.fov.unwrap_or(if kind == CentralKind::Fisheye { 180.0 } else { 60.0 });
        crate::camera::check_fov(kind, fov)?;
        let center = self.center.unwrap_or(0.5 * (h.domain_left + h.domain_right));
        let (eye, forward) = match self.position {
            Some(p) if self.yt_lens => (p, self.normal),
            Some(p) => {
                let d = center - p;
                if !(d.length() > 1e-12 * (h.domain_right - h.domain_left).length()) {
                    return Err(Error::invalid(format!(
                        "--position {:?} is at the focus --center {:?}: the eye needs a direction to look in",
                        p.to_array(),
                        center.to_array()
                    )));
                }
                (p, d)
            }
            None if kind == CentralKind::Perspective && !self.yt_lens => {
                let plane = self.resolve_plane(h)?;
                let dist = 0.5 * plane.width.0 / (fov.to_radians() / 2.0).tan();
                (plane.center - dist * plane.normal, plane.normal)
            }
            None => (center, self.normal),
        };
        let near = self.near.unwrap_or(0.0);
        let far = self.far.unwrap_or(f64::INFINITY);
        let mut c = Central::new(kind, eye, forward, self.north, fov, near, far, nx, ny)?;
        if self.yt_lens {
            let length = self.depth.filter(|d| *d > 0.0 && d.is_finite()).ok_or_else(|| {
                Error::invalid("--yt-lens needs --depth: yt's ray length (W2, the fisheye radius or W0)")
            })?;
            let width = self.width.unwrap_or((1.0, 1.0));
            c.compat = Compat::Yt { length, width };
        }
        match kind {
            CentralKind::Perspective => c.eye += self.eye_offset * c.right,
            // yt's left image has the offset +d (its s = +1).
            CentralKind::Spherical if self.yt_lens => c.ods = -self.eye_offset,
            CentralKind::Spherical => c.ods = self.eye_offset,
            CentralKind::Fisheye if self.eye_offset != 0.0 => {
                return Err(Error::invalid("--stereo needs --lens perspective or spherical, not fisheye"))
            }
            CentralKind::Fisheye => {}
        }
        Ok(Camera::Central(c))
    }

    /// The plane-parallel view. Defaults: the centre of the domain, and a
    /// width, height and depth that take in the whole domain from this
    /// direction (its projection onto the image plane, widened to square
    /// pixels; its extent along the normal).
    pub fn resolve_plane(&self, h: &Hierarchy) -> Result<PlaneParallel> {
        let (nx, ny) = self.resolution;
        if let (Some((fc, fw)), None, None) = (h.focus, self.center, self.width) {
            let aspect = nx.max(1) as f64 / ny.max(1) as f64;
            return PlaneParallel::new(
                fc,
                self.normal,
                self.north,
                (fw, fw / aspect),
                self.depth.unwrap_or(fw),
                nx,
                ny,
            );
        }
        let center = self.center.unwrap_or(0.5 * (h.domain_left + h.domain_right));
        // The basis of this view (also validates normal and north).
        let probe = PlaneParallel::new(center, self.normal, self.north, (1.0, 1.0), 1.0, nx.max(1), ny.max(1))?;
        let half = 0.5 * (h.domain_right - h.domain_left);
        let reach = |v: DVec3| half.x * v.x.abs() + half.y * v.y.abs() + half.z * v.z.abs();
        let (wh, wv) = (2.0 * reach(probe.right), 2.0 * reach(probe.up));
        let aspect = nx.max(1) as f64 / ny.max(1) as f64;
        // A small margin so the silhouette does not touch the frame.
        let w = 1.04 * wh.max(wv * aspect);
        let width = self.width.unwrap_or((w, w / aspect));
        let depth = self.depth.unwrap_or(if self.width.is_some() { width.0 } else { 2.0 * reach(probe.normal) });
        PlaneParallel::new(center, self.normal, self.north, width, depth, nx, ny)
    }
}

/// Settings shared by renders and projections.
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

/// What a run produced (rank 0 holds the image).
pub struct RenderOutcome {
    pub image: Option<RgbaImage>,
    pub telemetry: Telemetry,
    /// The single-field transfer function (`None` for multivariate ones).
    pub tf: Option<ColorTransferFunction>,
}

pub struct ProjectOutcome {
    pub image: Option<ScalarImage>,
    pub telemetry: Telemetry,
}

/// The phases `open` and `metadata`: the dataset and the resolved field.
/// `--field A,B,...`: the fields a transfer function of several fields
/// takes (the first is the render's field).
fn field_list(d: &DataSettings) -> Vec<String> {
    d.field
        .as_deref()
        .map(|f| f.split(',').map(|x| x.trim().to_string()).filter(|x| !x.is_empty()).collect())
        .unwrap_or_default()
}

/// Refuse a `--field` list where one field is meant.
fn one_field(d: &DataSettings, what: &str) -> Result<()> {
    if field_list(d).len() > 1 {
        return Err(Error::invalid(format!(
            "--field {}: {what} takes one field (a list is for --tf planck and --tf projection)",
            d.field.as_deref().unwrap_or("")
        )));
    }
    Ok(())
}

fn open_dataset(comm: &dyn Comm, d: &DataSettings, tel: &mut Telemetry) -> Result<(Dataset, String)> {
    let me = comm.rank();
    fault::enter("open", me)?;
    let ds = tel.time("load", || load(d))?;
    fault::enter("metadata", me)?;
    let list = field_list(d);
    for f in list.iter().skip(1) {
        ds.hierarchy.resolve_field(f)?;
    }
    let field = ds.hierarchy.resolve_field(list.first().map(String::as_str).unwrap_or(&ds.hierarchy.fields[0]))?;
    if d.io == IoMode::Collective {
        if comm.mpi().is_none() {
            return Err(Error::invalid(
                "--io collective needs the MPI world: start under mpirun or srun (one rank is fine), without --frame-groups",
            ));
        }
        let g = &ds.hierarchy.grids[0];
        if ds.source.request(g, &field, &g.cells).is_none() {
            return Err(Error::invalid(format!(
                "--io collective: dataset '{}' is not read through HDF5 hyperslabs; use --io independent",
                d.dataset
            )));
        }
    }
    Ok((ds, field))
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

pub struct TfOutcome {
    /// Rank 0's histogram (summed over ranks).
    pub histogram: crate::tfhelper::Histogram,
    pub extrema: (f64, f64, f64),
    /// What rank 0 prints: extrema, recommended scaling and bounds.
    pub summary: String,
    pub telemetry: Telemetry,
}

/// Extrema and histogram of the finest data of a field, distributed: each
/// rank histograms the cells of its own bricks (the finest data, each cell
/// once), the bins are summed over ranks. Recommends a scaling and bounds
/// (the 0.1 and 99.9 % quantiles of the weight) and plots the transfer
/// function over the histogram.
pub fn tf_helper(comm: &dyn Comm, s: &TfSettings) -> Result<TfOutcome> {
    use crate::tfhelper::{histogram, Weight};
    let mut tel = Telemetry::default();
    let t_all = std::time::Instant::now();
    let me = comm.rank();
    one_field(&s.data, "brickcast tf")?;
    if s.data.metrics.is_some() {
        return Err(Error::invalid("--metrics is for render and project"));
    }
    let (ds, field) = open_dataset(comm, &s.data, &mut tel)?;
    let list: Vec<(&'static str, PathBuf, Kind)> = [("-o", &s.output, Kind::Png), ("--csv", &s.csv, Kind::Csv)]
        .into_iter()
        .filter_map(|(f, p, k)| p.clone().map(|p| (f, p, k)))
        .collect();
    let mut outputs = Outputs::of(comm, &list, &input_files(&ds, &s.data, s.tf.as_deref()))?;
    let dec = decompose_within_budget(&ds, comm, "this histogram", crate::budget::VOLUME_BYTES_PER_CELL, &|_| 0)?;
    let tree = tree_for(&ds, &s.data, &dec, comm);
    fault::enter("read", me)?;
    let contents = Contents { vertices: false, cells: true, stats: true };
    let vol =
        tel.time("read+build", || build_volume(comm, &ds, &s.data, &dec, &field, Scaling::Linear, contents, tree))?;
    let (lo, hi, min_pos) = crate::tfhelper::cell_extrema(&vol);
    let mut ext = [lo, -hi, min_pos];
    comm.allreduce(&mut ext, ReduceOp::Min)?;
    let (lo, hi, min_pos) = (ext[0], -ext[1], ext[2]);
    if !(lo.is_finite() && hi.is_finite()) {
        return Err(Error::invalid(format!("field '{field}' has no finite values")));
    }
    let positive = lo > 0.0;
    let wide = positive && hi / lo >= 100.0;
    let scaling = s.scaling.unwrap_or(if wide { Scaling::Log10 } else { Scaling::Linear });
    let full = match scaling {
        Scaling::Log10 if min_pos.is_finite() => (min_pos.log10(), hi.log10()),
        Scaling::Log10 => return Err(Error::invalid(format!("--log on field '{field}', which has no positive value"))),
        Scaling::Linear => (lo, hi),
    };
    let full = if full.1 > full.0 { full } else { (full.0 - 0.5, full.1 + 0.5) };
    let (blo, bhi) = s.bounds.unwrap_or(full);
    fault::enter("render", me)?;
    let mut hist = tel.time("render", || histogram(&vol, scaling, blo, bhi, s.bins, s.weight));
    let mut v = hist.to_vec();
    comm.allreduce(&mut v, ReduceOp::Sum)?;
    hist.set_from_vec(&v);
    // The quantiles describe the data, not the bounds: they come from a fine
    // histogram over the data's own range, so bounds far wider than the data
    // (or holding none of it) cannot blur or invent them.
    let mut fine = histogram(&vol, scaling, full.0, full.1, QUANTILE_BINS, s.weight);
    let mut v = fine.to_vec();
    comm.allreduce(&mut v, ReduceOp::Sum)?;
    fine.set_from_vec(&v);
    let (q0, q1) = (fine.quantile(0.001), fine.quantile(0.999));
    let in_bounds: f64 = hist.bins.iter().sum();
    let flag = match scaling {
        Scaling::Log10 => "--log",
        Scaling::Linear => "--linear",
    };
    let what = match s.weight {
        Weight::Volume => "volume",
        Weight::Count => "cells",
    };
    let mut summary = String::new();
    summary += &format!(
        "field {field}: min {lo:e}, max {hi:e}, smallest positive {min_pos:e}
"
    );
    summary += &format!(
        "histogram: {} bins over [{blo}, {bhi}] ({}), weight {what}: {:e} in range, {:e} below, {:e} above, {:e} without a value
",
        s.bins,
        if scaling == Scaling::Log10 { "log10" } else { "linear" },
        hist.bins.iter().sum::<f64>(),
        hist.below,
        hist.above,
        hist.invalid
    );
    summary += &format!(
        "recommended: {flag} --bounds {:.6},{:.6} (the full range; 99.8% of the {what} lies in [{q0:.6}, {q1:.6}]){}
",
        full.0,
        full.1,
        if s.scaling.is_none() {
            if wide {
                " -- log10: the field is positive over two decades or more"
            } else if positive {
                " -- linear: the field spans less than two decades"
            } else {
                " -- linear: the field has values <= 0"
            }
        } else {
            ""
        }
    );
    if s.bounds.is_some() && in_bounds <= 0.0 {
        summary += &format!(
            "warning: no cell value lies in --bounds {blo},{bhi}; the data spans [{:.6}, {:.6}] ({})\n",
            full.0,
            full.1,
            if scaling == Scaling::Log10 { "log10" } else { "linear" }
        );
    }
    tel.time("write", || -> Result<()> {
        if me == 0 {
            if let Some(p) = &s.output {
                let tf = match &s.tf {
                    Some(spec) => transfer::parse_spec(spec, (blo, bhi), s.grey_opacity)?,
                    None => default_tf((blo, bhi), s.grey_opacity)?,
                };
                let title = format!(
                    "{field} ({})",
                    p.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default()
                );
                crate::tfhelper::plot(outputs.tmp("-o"), &hist, &tf, &title)?;
            }
            if s.csv.is_some() {
                let w = (bhi - blo) / s.bins as f64;
                let mut text = String::from("lo,hi,weight\n");
                for (i, b) in hist.bins.iter().enumerate() {
                    text += &format!("{:.17e},{:.17e},{:.17e}\n", blo + w * i as f64, blo + w * (i + 1) as f64, b);
                }
                let tmp = outputs.tmp("--csv");
                std::fs::write(tmp, text).map_err(|e| Error::Io { path: tmp.to_path_buf(), message: e.to_string() })?;
            }
        }
        outputs.commit(comm)
    })?;
    tel.bricks = vol.tree.bricks.len();
    tel.cells = vol.tree.num_cells();
    tel.builds = 1;
    tel.bytes_read = ds.source.bytes_read();
    tel.os_bytes_read = crate::telemetry::os_bytes_read();
    tel.phases.push(("total", t_all.elapsed().as_secs_f64()));
    Ok(TfOutcome { histogram: hist, extrema: (lo, hi, min_pos), summary, telemetry: tel })
}

/// Bins of the histogram over the data's own range that `tf`'s quantiles
/// come from (their resolution: 1/4096 of the range).
const QUANTILE_BINS: usize = 4096;

/// Load a dataset and apply `--max-level`.
pub fn load(d: &DataSettings) -> Result<Dataset> {
    let mut ds = match d.format {
        Some(f) => crate::data::open_as(&d.dataset, f)?,
        None => crate::data::open(&d.dataset)?,
    };
    if let Some(l) = d.max_level {
        ds.hierarchy.truncate_levels(l);
    }
    Ok(ds)
}

#[allow(clippy::too_many_arguments)]
fn build_volume(
    comm: &dyn Comm,
    ds: &Dataset,
    d: &DataSettings,
    dec: &Decomposition,
    field: &str,
    scaling: Scaling,
    contents: Contents,
    tree: KdTree,
) -> Result<Volume> {
    let cache = field_cache(comm, ds, d, dec, field, &tree)?;
    let opts = VolumeOptions { field: field.to_string(), scaling, ghost_zones: d.ghost_zones, contents };
    Volume::build_with_cache(&cache, tree, opts)
}

/// The cell cache of `field` for this rank's `tree`. Under `--io
/// collective` its prefetched boxes are read first, collectively: every
/// rank plans every rank's reads from the decomposition (no messages), and
/// [`crate::data::collective::read`] reads them file by file with the ranks
/// that share each file.
fn field_cache<'a>(
    comm: &dyn Comm,
    ds: &'a Dataset,
    d: &DataSettings,
    dec: &Decomposition,
    field: &str,
    tree: &KdTree,
) -> Result<crate::volume::CellCache<'a>> {
    use crate::volume::CellCache;
    let cache = CellCache::for_tree(ds, field, tree);
    if d.io != IoMode::Collective {
        return Ok(cache);
    }
    let world = comm.mpi().ok_or_else(|| {
        Error::invalid("--io collective needs the MPI world: start under mpirun or srun (one rank is fine), without --frame-groups")
    })?;
    let me = comm.rank();
    let h = &ds.hierarchy;
    let mut plans = Vec::with_capacity(comm.size());
    for r in 0..comm.size() {
        let reads = if r == me {
            cache.planned_reads()
        } else {
            CellCache::for_tree(ds, field, &KdTree::build(h, dec.boxes[r], d.brick_size)).planned_reads()
        };
        let mut reqs: Vec<crate::amr::Request> = Vec::with_capacity(reads.len());
        for (g, b) in reads {
            let q = ds.source.request(&h.grids[g], field, &b).ok_or_else(|| {
                Error::invalid(format!(
                    "--io collective: dataset '{}' is not read through HDF5 hyperslabs; use --io independent",
                    d.dataset
                ))
            })?;
            // One request per hyperslab (a Chombo box component serves every piece).
            if !reqs
                .iter()
                .any(|o| o.file == q.file && o.dataset == q.dataset && o.start == q.start && o.count == q.count)
            {
                reqs.push(q);
            }
        }
        plans.push(reqs);
    }
    let (values, st) = crate::data::collective::read(world, &plans)?;
    for (q, v) in plans[me].iter().zip(values) {
        ds.source.deliver(&h.grids[q.grid], field, q, v);
    }
    tracing::debug!("rank {me}: collective read of '{field}': {st:?}");
    if me == 0 {
        tracing::info!(
            "collective read of '{field}': {} file(s), opened {} time(s) over {} rank(s); rank 0 joined {} collective read(s)",
            st.files,
            st.rank_opens,
            comm.size(),
            st.rounds
        );
    }
    Ok(cache)
}

/// The decomposition over the ranks of `comm` (logged on rank 0).
fn decompose(ds: &Dataset, comm: &dyn Comm) -> Decomposition {
    let dec = Decomposition::new(&ds.hierarchy, comm.size());
    if comm.rank() == 0 && comm.size() > 1 {
        tracing::info!(
            "decomposition: {} ranks, estimated cost imbalance (max/mean) {:.3}",
            comm.size(),
            dec.imbalance()
        );
    }
    dec
}

/// Check this rank's memory (`bytes_per_cell` of its cells, `image(p)` at p
/// ranks), then decompose: an even share first (the decomposition itself
/// costs memory in proportion to the data), then the rank's actual region.
fn decompose_within_budget(
    ds: &Dataset,
    comm: &dyn Comm,
    what: &str,
    bytes_per_cell: u64,
    image: &dyn Fn(usize) -> u64,
) -> Result<Decomposition> {
    let h = &ds.hierarchy;
    let check = |cells: u64| crate::budget::check(what, cells.saturating_mul(bytes_per_cell), image, comm.size());
    check(h.total_cells() / comm.size() as u64)?;
    let dec = decompose(ds, comm);
    check(crate::budget::cells_in_region(h, &dec.boxes[comm.rank()]))?;
    Ok(dec)
}

/// This rank's kd-tree: the bricks of its region of the decomposition.
fn tree_for(ds: &Dataset, d: &DataSettings, dec: &Decomposition, comm: &dyn Comm) -> KdTree {
    KdTree::build(&ds.hierarchy, dec.boxes[comm.rank()], d.brick_size)
}

/// Every file a run reads: the dataset's files and the transfer-function tables.
fn input_files(ds: &Dataset, d: &DataSettings, tf: Option<&str>) -> Vec<PathBuf> {
    let mut v = ds.source.files();
    let (file, _) = crate::data::split_spec(&d.dataset);
    if d.dataset != "demo" {
        v.push(PathBuf::from(file));
    }
    if let Some(spec) = tf {
        v.extend(transfer::spec_files(spec));
    }
    v.extend(d.scene_file.iter().cloned());
    v
}

/// The outputs of a run, validated (see [`crate::output::plan`]); the
/// temporary files are removed on drop unless committed.
struct Outputs {
    plan: OutputPlan,
    committed: bool,
}

impl Outputs {
    fn of(comm: &dyn Comm, list: &[(&'static str, PathBuf, Kind)], inputs: &[PathBuf]) -> Result<Outputs> {
        let list: Vec<(&'static str, &Path, Kind)> = list.iter().map(|(f, p, k)| (*f, p.as_path(), *k)).collect();
        Ok(Outputs { plan: OutputPlan::agreed(comm, &list, inputs)?, committed: false })
    }
    fn tmp(&self, flag: &str) -> &Path {
        self.plan.tmp(flag).expect("validated output")
    }
    /// Every rank enters the write phase's end; once all have, rank 0 moves
    /// every finished file into place.
    fn commit(&mut self, comm: &dyn Comm) -> Result<()> {
        fault::enter("write", comm.rank())?;
        comm.barrier()?;
        if comm.rank() == 0 {
            self.plan.commit()?;
        }
        self.committed = true;
        Ok(())
    }
}

impl Drop for Outputs {
    fn drop(&mut self) {
        if !self.committed {
            self.plan.discard();
        }
    }
}

/// Default transfer function: 8 Gaussian layers through `inferno`, widths
/// scaled to the range, yt's logspace alphas.
pub fn default_tf(bounds: (f64, f64), grey: bool) -> Result<ColorTransferFunction> {
    let mut tf = ColorTransferFunction::new(bounds, 256, grey)?;
    let range = bounds.1 - bounds.0;
    let n = 8;
    let w = (range / n as f64 * 0.2).powi(2);
    tf.add_layers(n, Some(w), None, None, None, &Colormap::by_name("inferno")?, None)?;
    Ok(tf)
}

/// Warnings for settings that have no effect (rank 0 logs them once).
pub fn ineffective_settings(s: &RenderSettings) -> Vec<String> {
    let mut w = Vec::new();
    let c = &s.camera;
    if c.lens == LensKind::Spherical && c.fov.is_some() {
        w.push("--fov has no effect on the spherical lens (it always covers the full sphere)".to_string());
    }
    if c.lens != LensKind::Perspective && c.lens != LensKind::PlaneParallel && c.width.is_some() && !c.yt_lens {
        w.push("--width has no effect on the fisheye and spherical lenses".to_string());
    }
    let a = &s.annotations;
    if !a.any() && (a.width != 1.5 || a.alpha != 1.0) {
        w.push(
            "--line-width and --line-alpha have no effect without --draw-domain, --draw-grids or --draw-axes".into(),
        );
    }
    if a.colorbar && s.output.is_none() {
        w.push("--colorbar is drawn on the PNG only: give -o OUT.png (--raw keeps the rendered values)".into());
    }
    w
}

/// The files a render writes, with the flag that names each: `-o` and
/// `--raw`, or for a stereo pair each with `_left` and `_right` added to
/// the file stem.
pub fn render_outputs(s: &RenderSettings) -> Vec<(&'static str, PathBuf, Kind)> {
    let mut list: Vec<(&'static str, PathBuf, Kind)> = Vec::new();
    let eye_path = |p: &Path, eye: &str| -> PathBuf {
        let stem = p.file_stem().map(|x| x.to_string_lossy().into_owned()).unwrap_or_default();
        let ext = p.extension().map(|x| format!(".{}", x.to_string_lossy())).unwrap_or_default();
        p.with_file_name(format!("{stem}_{eye}{ext}"))
    };
    let pair = matches!(s.stereo, Some(Stereo { mode: StereoMode::Pair, .. }));
    for (flag, path, kind) in [("-o", &s.output, Kind::Png), ("--raw", &s.raw, Kind::Npy), ("--exr", &s.exr, Kind::Exr)]
    {
        if let Some(p) = path {
            if pair {
                let (l, r) = match flag {
                    "-o" => ("-o (left eye)", "-o (right eye)"),
                    "--raw" => ("--raw (left eye)", "--raw (right eye)"),
                    _ => ("--exr (left eye)", "--exr (right eye)"),
                };
                list.push((l, eye_path(p, "left"), kind));
                list.push((r, eye_path(p, "right"), kind));
            } else {
                list.push((flag, p.clone(), kind));
            }
        }
    }
    if let Some(p) = &s.tf_plot {
        list.push(("--tf-plot", p.clone(), Kind::Png));
    }
    if let Some(p) = &s.metadata.sidecar {
        list.push(("--metadata", p.clone(), Kind::Json));
    }
    list
}

/// Record the run in its PNGs' text chunks and the `--metadata` sidecar
/// (rank 0; the timings so far).
fn write_metadata(
    comm: &dyn Comm,
    outputs: &Outputs,
    s: &RenderSettings,
    field: &str,
    tel: &Telemetry,
    pngs: &[&'static str],
) -> Result<()> {
    if comm.rank() != 0 {
        return Ok(());
    }
    let dests: Vec<PathBuf> = render_outputs(s).into_iter().map(|o| o.1).collect();
    let rec = crate::output::metadata::record(
        &s.metadata,
        &s.data.dataset,
        field,
        comm.size(),
        rayon::current_num_threads(),
        &tel.phases,
        &dests,
    );
    let pngs: Vec<&Path> = pngs.iter().filter_map(|f| outputs.plan.tmp(f)).collect();
    crate::output::metadata::emit(&rec, &pngs, outputs.plan.tmp("--metadata"))
}

/// Read the rank's bricks and make the transfer function: the extrema of
/// the rank's cells first (reading the data once, through the cache),
/// reduced over ranks, which decide the default scaling and bounds; then
/// the vertex values from the cached cells. Done once per render or movie.
fn build_scene_volume(
    comm: &dyn Comm,
    ds: &Dataset,
    field: &str,
    dec: &Decomposition,
    s: &RenderSettings,
    tel: &mut Telemetry,
) -> Result<(Volume, ColorTransferFunction, Option<crate::tfhelper::Histogram>)> {
    let me = comm.rank();
    let field = field.to_string();
    let tree = tree_for(ds, &s.data, &dec, comm);
    // First the extrema of the rank's cells (reads the data once, through
    // the cache), reduced over ranks; they decide the default scaling and
    // bounds. Then the vertex values, from the cached cells.
    fault::enter("read", me)?;
    let cache = tel.time("read+build", || field_cache(comm, ds, &s.data, dec, &field, &tree))?;
    let probe = tel.time("read+build", || {
        let opts = VolumeOptions {
            field: field.clone(),
            scaling: Scaling::Linear,
            ghost_zones: s.data.ghost_zones,
            contents: Contents { vertices: false, cells: s.tf_plot.is_some(), stats: true },
        };
        Volume::build_with_cache(&cache, tree, opts)
    })?;
    let (plo, phi, ppos) = probe.extrema();
    let mut ext = [plo, -phi, ppos, probe.nonfinite() as f64];
    comm.allreduce(&mut ext[..3], ReduceOp::Min)?;
    comm.allreduce(&mut ext[3..], ReduceOp::Sum)?;
    let (lo, hi, min_pos) = (ext[0], -ext[1], ext[2]);
    if me == 0 && ext[3] > 0.0 {
        tracing::warn!(
            "field '{field}' holds {} non-finite cell values (NaN or infinite): they are rendered as empty",
            ext[3]
        );
    }
    // Default scaling: log10 when the field is positive and spans two decades or more.
    let scaling = s.scaling.unwrap_or(if lo > 0.0 && hi / lo >= 100.0 { Scaling::Log10 } else { Scaling::Linear });
    if me == 0 && s.scaling == Some(Scaling::Log10) && lo <= 0.0 {
        tracing::warn!(
            "--log on field '{field}' whose minimum is {lo:e}: its cells <= 0 have no logarithm and render as empty"
        );
    }
    fault::enter("build", me)?;
    // --tf-plot: the histogram of the cells, over the transfer function's
    // bounds, summed over ranks (the cells are then dropped).
    let tf_bounds = match s.bounds {
        Some(b) => b,
        None => match scaling {
            Scaling::Log10 => (min_pos.log10(), hi.log10()),
            Scaling::Linear => (lo, hi),
        },
    };
    let mut hist = None;
    if s.tf_plot.is_some() && tf_bounds.1 > tf_bounds.0 && tf_bounds.0.is_finite() && tf_bounds.1.is_finite() {
        let mut h =
            crate::tfhelper::histogram(&probe, scaling, tf_bounds.0, tf_bounds.1, 128, crate::tfhelper::Weight::Volume);
        let mut v = h.to_vec();
        comm.allreduce(&mut v, ReduceOp::Sum)?;
        h.set_from_vec(&v);
        hist = Some(h);
    }
    let probe_tree = probe.tree;
    let vol = tel.time("read+build", || {
        let opts = VolumeOptions {
            field: field.clone(),
            scaling,
            ghost_zones: s.data.ghost_zones,
            contents: Contents { vertices: true, cells: false, stats: false },
        };
        Volume::build_releasing(&cache, probe_tree, opts)
    })?;
    debug_assert_eq!(vol.options.scaling, scaling);
    let bounds = tf_bounds;
    if !(bounds.1 > bounds.0) || !bounds.0.is_finite() || !bounds.1.is_finite() {
        return Err(Error::invalid(format!(
            "field '{field}' has no usable range {bounds:?} for the transfer function: give --bounds LO,HI"
        )));
    }
    if !(bounds.1 - bounds.0).is_finite() {
        return Err(Error::invalid(format!(
            "field '{field}': the range {bounds:?} overflows (HI - LO is not a finite number): give narrower --bounds LO,HI"
        )));
    }
    let tf = match &s.tf {
        Some(spec) => transfer::parse_spec(spec, bounds, s.grey_opacity)?,
        None => default_tf(bounds, s.grey_opacity)?,
    };
    tel.builds += 1;
    Ok((vol, tf, hist))
}

/// A scene's transfer function.
enum SceneTf {
    Color { tf: ColorTransferFunction, lookup: crate::transfer::TfLookup },
    Multi(crate::transfer::multi::MultiVariate),
}

/// A scene's bricks (one volume per transfer-function field, all on one
/// kd-tree) and its transfer function: built once, rendered per frame.
struct SceneVolume {
    vols: Vec<Volume>,
    tf: SceneTf,
    /// `--tf-plot`: the histogram and the transfer function to plot.
    plot: Option<(crate::tfhelper::Histogram, ColorTransferFunction)>,
}

/// Write the `--tf-plot` of a scene (rank 0).
fn write_tf_plot(
    comm: &dyn Comm,
    scene: &SceneVolume,
    outputs: &Outputs,
    field: &str,
    s: &RenderSettings,
) -> Result<()> {
    if let (Some((h, tf)), Some(_), true) = (&scene.plot, &s.tf_plot, comm.rank() == 0) {
        crate::tfhelper::plot(outputs.tmp("--tf-plot"), h, tf, field)?;
    }
    Ok(())
}

impl SceneVolume {
    fn vol(&self) -> &Volume {
        &self.vols[0]
    }
    /// How `cam`'s rays are shaded (the light moves with the camera).
    fn shading(&self, cam: &Camera, s: &RenderSettings) -> raycast::Shading<'_> {
        let light = s.light.map(|l| l.for_camera(cam));
        match &self.tf {
            SceneTf::Color { lookup, .. } => raycast::Shading::Color { volume: &self.vols[0], tf: lookup },
            SceneTf::Multi(mv) => raycast::Shading::Multi { fields: self.vols.iter().collect(), tf: mv, light },
        }
    }
    fn color_tf(&self) -> Option<&ColorTransferFunction> {
        match &self.tf {
            SceneTf::Color { tf, .. } => Some(tf),
            SceneTf::Multi(_) => None,
        }
    }
}

/// A transfer function of several fields, as given (a `--tf-file`, or a
/// `--tf planck ...` whose default bounds come from the data).
enum MultiSpec {
    File(crate::transfer::multi::MultiVariate),
    Planck(crate::transfer::multi::PlanckSpec),
    Projection(crate::transfer::multi::ProjectionSpec),
}

impl MultiSpec {
    fn fields(&self) -> Vec<crate::transfer::multi::FieldRef> {
        match self {
            MultiSpec::File(mv) => mv.fields.clone(),
            MultiSpec::Planck(p) => p.fields(),
            MultiSpec::Projection(p) => p.fields(),
        }
    }
}

/// The multivariate transfer function of the settings, if any (read and
/// checked before any field data).
fn multi_spec(s: &RenderSettings) -> Result<Option<MultiSpec>> {
    // `--tf "multivariate file=F.toml"` is `--tf-file F.toml`.
    let from_tf = s.tf.as_deref().and_then(|t| t.trim().strip_prefix("multivariate")).map(|r| {
        r.trim().strip_prefix("file=").map(PathBuf::from).ok_or_else(|| {
            Error::invalid(format!("--tf '{}': expected 'multivariate file=FILE.toml'", s.tf.as_deref().unwrap_or("")))
        })
    });
    let tf_file = match from_tf {
        Some(f) => Some(f?),
        None => s.tf_file.clone(),
    };
    let spec = if let Some(f) = &tf_file {
        let mut mv = crate::transfer::multi::MultiVariate::from_toml_file(f)?;
        // --grey-opacity on the command line turns it on for a file too.
        mv.grey_opacity |= s.grey_opacity;
        Some(MultiSpec::File(mv))
    } else if let Some(p) = s.tf.as_deref().and_then(crate::transfer::multi::PlanckSpec::parse) {
        let mut p = p?;
        // `--field T,RHO` names the Planck fields unless the spec does.
        let list = field_list(&s.data);
        if list.len() == 2 && !p.fields_named {
            (p.temperature, p.density) = (list[0].clone(), list[1].clone());
        } else if list.len() > 1 {
            return Err(Error::invalid(format!(
                "--field {}: --tf planck takes two fields, temperature then density (or T= and rho= in the spec)",
                s.data.field.as_deref().unwrap_or("")
            )));
        }
        Some(MultiSpec::Planck(p))
    } else if let Some(p) = s.tf.as_deref().and_then(crate::transfer::multi::ProjectionSpec::parse) {
        let mut p = p?;
        // `--field A[,B[,C]]` fills R, G, B when the spec names no channel.
        let list = field_list(&s.data);
        if p.channels.iter().all(|c| c.is_none()) {
            if list.len() > 3 {
                return Err(Error::invalid("--tf projection: at most three fields (R, G, B) in --field"));
            }
            for (c, f) in list.iter().enumerate() {
                p.channels[c] = Some(f.clone());
            }
        }
        Some(MultiSpec::Projection(p))
    } else {
        one_field(&s.data, "this transfer function")?;
        None
    };
    if spec.is_some() && s.tf_plot.is_some() {
        return Err(Error::invalid(
            "--tf-plot plots a single-field transfer function: not with --tf-file, --tf planck or --tf projection",
        ));
    }
    if spec.is_some() && s.annotations.colorbar {
        return Err(Error::invalid(
            "--colorbar shows a single-field transfer function: not with --tf-file, --tf planck or --tf projection",
        ));
    }
    Ok(spec)
}

/// Build the scene's bricks: one field through a colour transfer function,
/// or every field of a multivariate one.
fn build_scene(
    comm: &dyn Comm,
    ds: &Dataset,
    field: &str,
    dec: &Decomposition,
    s: &RenderSettings,
    spec: Option<MultiSpec>,
    tel: &mut Telemetry,
) -> Result<SceneVolume> {
    let Some(spec) = spec else {
        let (vol, tf, hist) = build_scene_volume(comm, ds, field, dec, s, tel)?;
        if s.light.is_some() {
            // Lighting runs in the multivariate sampler: a colour transfer
            // function is its four tables on one field (yt's own reading).
            let log = vol.options.scaling == Scaling::Log10;
            let mv = crate::transfer::multi::MultiVariate::from_color(&tf, field, log);
            return Ok(SceneVolume { vols: vec![vol], tf: SceneTf::Multi(mv), plot: hist.map(|h| (h, tf)) });
        }
        let lookup = tf.lookup();
        let plot = hist.map(|h| (h, tf.clone()));
        return Ok(SceneVolume { vols: vec![vol], tf: SceneTf::Color { tf, lookup }, plot });
    };
    let me = comm.rank();
    let fields = spec.fields();
    let names: Vec<String> = fields.iter().map(|f| ds.hierarchy.resolve_field(&f.name)).collect::<Result<_>>()?;
    let tree = tree_for(ds, &s.data, dec, comm);
    fault::enter("read", me)?;
    let mut vols: Vec<Option<Volume>> = (0..fields.len()).map(|_| None).collect();
    let mut distinct: Vec<&String> = Vec::new();
    for n in &names {
        if !distinct.contains(&n) {
            distinct.push(n);
        }
    }
    // Each field is read once: the log and linear volumes of one field
    // share its cell cache.
    for name in distinct {
        let cache = tel.time("read+build", || field_cache(comm, ds, &s.data, dec, name, &tree))?;
        for (i, f) in fields.iter().enumerate().filter(|(i, _)| &names[*i] == name) {
            let opts = VolumeOptions {
                field: name.clone(),
                scaling: if f.log { Scaling::Log10 } else { Scaling::Linear },
                ghost_zones: s.data.ghost_zones,
                contents: Contents { vertices: true, cells: false, stats: true },
            };
            vols[i] = Some(tel.time("read+build", || Volume::build_with_cache(&cache, tree.clone(), opts))?);
        }
    }
    fault::enter("build", me)?;
    let vols: Vec<Volume> = vols.into_iter().map(|v| v.expect("every field built")).collect();
    let mv = match spec {
        MultiSpec::File(mv) => mv,
        MultiSpec::Planck(p) => {
            // Default bounds: the data's range (temperature in log10 K),
            // widened by a hair because the lookup is strict inside.
            let mut ext = [0.0; 4];
            for (k, v) in vols.iter().take(2).enumerate() {
                let (lo, hi, min_pos) = v.extrema();
                let (a, b) = if k == 0 { (min_pos.log10(), hi.log10()) } else { (lo, hi) };
                ext[2 * k] = -a;
                ext[2 * k + 1] = b;
            }
            comm.allreduce(&mut ext, ReduceOp::Max)?;
            let widen = |a: f64, b: f64| {
                let e = 1e-9 * (b - a).abs().max(1e-300);
                (a - e, b + e)
            };
            if p.t_bounds.is_none() && !(-ext[0]).is_finite() {
                return Err(Error::invalid(format!(
                    "--tf planck: the temperature field '{}' has no positive finite value, so it has no log10 T range; give T_bounds=LO,HI (log10 K)",
                    names[0]
                )));
            }
            if p.rho_bounds.is_none() && !((-ext[2]).is_finite() && ext[3].is_finite()) {
                return Err(Error::invalid(format!(
                    "--tf planck: the density field '{}' has no finite value; give rho_bounds=LO,HI",
                    names[1]
                )));
            }
            let tb = p.t_bounds.unwrap_or_else(|| {
                let (a, b) = widen(-ext[0], ext[1]);
                (a.max(1.5), b)
            });
            let rb = p.rho_bounds.unwrap_or_else(|| widen(-ext[2], ext[3]));
            p.build(tb, rb)?
        }
        MultiSpec::Projection(p) => {
            // Each field's range over every rank: the identity tables' bounds.
            let mut ext: Vec<f64> = vols
                .iter()
                .flat_map(|v| {
                    let (lo, hi, _) = v.extrema();
                    [-lo, hi]
                })
                .collect();
            comm.allreduce(&mut ext, ReduceOp::Max)?;
            let ranges: Vec<(f64, f64)> = ext.chunks(2).map(|c| (-c[0], c[1])).collect();
            if let Some((i, r)) = ranges.iter().enumerate().find(|(_, r)| !(r.0.is_finite() && r.1.is_finite())) {
                return Err(Error::invalid(format!(
                    "--tf projection: field '{}' has no finite values ({r:?})",
                    names[i]
                )));
            }
            p.build(&ranges)?
        }
    };
    if me == 0 {
        tracing::info!(
            "multivariate transfer function: {} field(s) [{}], {} table(s), {}",
            mv.fields.len(),
            mv.fields
                .iter()
                .map(|f| if f.log { format!("log10 {}", f.name) } else { f.name.clone() })
                .collect::<Vec<_>>()
                .join(", "),
            mv.tables.len(),
            if mv.emission_only {
                "emission only"
            } else if mv.grey_opacity {
                "grey opacity"
            } else if mv.extinction {
                "per-channel, with extinction"
            } else {
                "per-channel"
            }
        );
    }
    tel.builds += 1;
    Ok(SceneVolume { vols, tf: SceneTf::Multi(mv), plot: None })
}

/// Render one frame per camera (the eyes of a stereo pair, or one) of an
/// image of at most `--tile-size`^2 pixels: render the rank's bricks,
/// composite in each camera's rank order, gather to rank 0. Rank 0 gets
/// the images, the others an empty list.
#[allow(clippy::too_many_arguments)]
fn render_frames(
    comm: &dyn Comm,
    sh: &raycast::Shading,
    cams: &[Camera],
    orders: &[Vec<usize>],
    segments: &[crate::annotate::Segment],
    region: Option<(DVec3, DVec3, [bool; 3])>,
    s: &RenderSettings,
    tel: &mut Telemetry,
    stats: &mut composite::Stats,
) -> Result<Vec<RgbaImage>> {
    let me = comm.rank();
    let (nx, ny) = cams[0].resolution();
    let full = PixelRect::full(nx, ny);
    let (lo_b, hi_b) = region_bounds(&sh.volume().tree);
    let opts = RenderOptions {
        skip_empty: s.skip_empty,
        early_termination: s.early_termination,
        simd: s.simd,
        ..RenderOptions::new(s.samples_per_cell, s.path_unit)
    };
    let pixel_bytes = std::mem::size_of::<crate::image::Pixel>() as u64;
    let mut frames: Vec<RgbaImage> = Vec::new();
    for (cam, order) in cams.iter().zip(orders) {
        let mut rect = cam.footprint(lo_b, hi_b);
        if !segments.is_empty() {
            // A line on the region's edge covers pixels up to half its width
            // (+ the filter's half pixel) beyond the region's footprint.
            let g = (s.annotations.width / 2.0).ceil() as usize + 2;
            rect = PixelRect {
                x0: rect.x0.saturating_sub(g),
                y0: rect.y0.saturating_sub(g),
                w: rect.w + 2 * g,
                h: rect.h + 2 * g,
            }
            .intersect(&full);
        }
        let lines = (!segments.is_empty()).then(|| {
            crate::annotate::LineSet::new(
                segments.to_vec(),
                cam,
                rect,
                s.annotations.width,
                s.annotations.alpha,
                region,
            )
        });
        fault::enter("render", me)?;
        let show = me == 0 && cams.len() == 1 && tel.frames == 0;
        let (part, counts) = tel.time("render", || {
            crate::progress::rows(show, rect.h, |rows| {
                raycast::render_shaded(sh, cam, &opts, rect, lines.as_ref(), Some(rows))
            })
        })?;
        tel.kernel += counts;
        tel.peak_image_bytes = tel.peak_image_bytes.max(part.pixels.len() as u64 * pixel_bytes);
        let full_img = tel.time("composite", || -> Result<_> {
            let wire = composite::Wire { grey: sh.grey(), ..Default::default() };
            let (_rows, piece) = composite::composite_with(comm, part, full, order, s.composite, wire, stats)?;
            fault::enter("gather", me)?;
            composite::gather_to_root(comm, &piece, full, wire, stats)
        })?;
        if let Some(p) = full_img {
            // The gathered image, its RGBA copy and the writers' buffers.
            tel.peak_image_bytes = tel.peak_image_bytes.max(nx as u64 * ny as u64 * (pixel_bytes + 16 + 16 + 3));
            frames.push(RgbaImage::from_partial(&p, nx, ny, sh.grey()));
        }
    }
    Ok(frames)
}

/// Volume render.
///
/// Phases (as [`fault::enter`] names them): open, metadata, read, build,
/// render, composite.R, gather, write. Outputs and resources are checked
/// after `metadata`, before any field data is read.
pub fn render(comm: &dyn Comm, s: &RenderSettings) -> Result<RenderOutcome> {
    let mut tel = Telemetry::default();
    let t_all = std::time::Instant::now();
    let me = comm.rank();
    let (ds, field) = open_dataset(comm, &s.data, &mut tel)?;
    let cam = s.camera.resolve(&ds.hierarchy)?;
    if me == 0 {
        for w in ineffective_settings(s) {
            tracing::warn!("{w}");
        }
    }
    // The frames of this render: one camera, or a stereo pair's two eyes.
    let eyes: Vec<Camera> = match s.stereo {
        None => vec![cam.clone()],
        Some(st) => {
            let sep = match st.separation {
                Some(d) => d,
                None => s.camera.resolve_plane(&ds.hierarchy)?.width.0 / 200.0,
            };
            if !(sep > 0.0 && sep.is_finite()) {
                return Err(Error::invalid(format!("--eye-separation {sep}: must be a finite positive length")));
            }
            [-0.5 * sep, 0.5 * sep]
                .iter()
                .map(|&o| CameraSettings { eye_offset: o, ..s.camera.clone() }.resolve(&ds.hierarchy))
                .collect::<Result<_>>()?
        }
    };
    let (nx, ny) = cam.resolution();
    let tile = s.tile_size.max(1);
    if (s.annotations.any() || s.annotations.colorbar) && nx * ny > tile * tile {
        return Err(Error::invalid(format!(
            "--draw-domain/--draw-grids/--draw-axes/--colorbar render images of up to --tile-size^2 pixels ({nx}x{ny} is larger): raise --tile-size"
        )));
    }
    if s.exr.is_some() && nx * ny > tile * tile {
        return Err(Error::invalid(format!(
            "--exr writes images of up to --tile-size^2 pixels ({nx}x{ny} is larger): raise --tile-size or use --raw"
        )));
    }
    if s.stereo.is_some() && nx * ny > tile * tile {
        return Err(Error::invalid(format!(
            "--stereo renders images of up to --tile-size^2 pixels ({nx}x{ny} is larger): raise --tile-size"
        )));
    }
    let list = render_outputs(s);
    let mut inputs = input_files(&ds, &s.data, s.tf.as_deref());
    inputs.extend(s.tf_file.iter().cloned());
    let mut outputs = Outputs::of(comm, &list, &inputs)?;
    let metrics = metrics_outputs(comm, &s.data, &inputs, &list.iter().map(|o| o.1.clone()).collect::<Vec<_>>())?;
    let image = |p: usize| crate::budget::image_bytes(nx, ny, tile, p, me == 0);
    let spec = multi_spec(s)?;
    let per_cell = crate::budget::VOLUME_BYTES_PER_CELL * spec.as_ref().map_or(1, |m| m.fields().len() as u64);
    let dec = decompose_within_budget(&ds, comm, "this render", per_cell, &image)?;
    let orders: Vec<Vec<usize>> = eyes.iter().map(|c| rank_order(&dec, c, s.path_unit)).collect::<Result<_>>()?;
    let order_of_ranks = orders[0].clone();
    let scene = build_scene(comm, &ds, &field, &dec, s, spec, &mut tel)?;
    let sh = scene.shading(&cam, s);
    let vol = scene.vol();
    let (lo_b, hi_b) = region_bounds(&vol.tree);
    let rect = cam.footprint(lo_b, hi_b);
    tel.bricks = vol.tree.bricks.len();
    tel.cells = vol.tree.num_cells();
    let opts = RenderOptions {
        skip_empty: s.skip_empty,
        early_termination: s.early_termination,
        simd: s.simd,
        ..RenderOptions::new(s.samples_per_cell, s.path_unit)
    };
    if me == 0 {
        tracing::debug!("sampling kernel: {}", raycast::kernel_name(&opts));
    }
    let pixel_bytes = std::mem::size_of::<crate::image::Pixel>() as u64;
    let mut stats = composite::Stats::default();
    let image = if nx * ny <= tile * tile {
        let (segments, line_scale) =
            annotation_lines(comm, &ds.hierarchy, &sh, &eyes[0], &orders[0], s, &mut tel, &mut stats)?;
        let region = Some(line_region(&ds.hierarchy, vol));
        let mut frames = render_frames(comm, &sh, &eyes, &orders, &segments, region, s, &mut tel, &mut stats)?;
        tel.frames += eyes.len() as u64;
        // What is written: the image, each eye's, or the eyes side by side
        // or one above the other.
        let written: Vec<(&'static str, &'static str, RgbaImage)> = match s.stereo.map(|st| st.mode) {
            _ if frames.is_empty() => Vec::new(),
            None => vec![("-o", "--raw", frames.remove(0))],
            Some(StereoMode::Pair) => {
                let right = frames.pop().unwrap();
                let left = frames.pop().unwrap();
                vec![("-o (left eye)", "--raw (left eye)", left), ("-o (right eye)", "--raw (right eye)", right)]
            }
            Some(mode) => {
                vec![("-o", "--raw", RgbaImage::joined(&frames[0], &frames[1], mode == StereoMode::SideBySide))]
            }
        };
        let tel_so_far = tel.clone();
        tel.time("write", || -> Result<()> {
            let mut pngs = Vec::new();
            for (png_flag, raw_flag, img) in &written {
                if let Some(p) = &s.output {
                    write_png_of(
                        outputs.tmp(png_flag),
                        p,
                        img,
                        s,
                        line_scale,
                        scene.color_tf(),
                        &field,
                        vol.options.scaling,
                    )?;
                    pngs.push(*png_flag);
                }
                if let Some(p) = &s.raw {
                    output::write_rgba_npy_file(outputs.tmp(raw_flag), p, img)?;
                }
                if let Some(p) = &s.exr {
                    let flag = raw_flag.replacen("--raw", "--exr", 1);
                    let flag = render_outputs(s).into_iter().find(|o| o.0 == flag).map(|o| o.0).unwrap_or("--exr");
                    crate::output::metadata::write_exr_file(outputs.tmp(flag), p, img)?;
                }
            }
            write_tf_plot(comm, &scene, &outputs, &field, s)?;
            write_metadata(comm, &outputs, s, &field, &tel_so_far, &pngs)?;
            outputs.commit(comm)
        })?;
        written.into_iter().next().map(|w| w.2)
    } else {
        // Tiles: render and composite one tile at a time; keep this rank's
        // bands of each; write in parallel (no rank holds the image).
        let mut pieces = Vec::new();
        let mut owned = 0u64;
        let tiles = tile_rects(nx, ny, tile);
        let mut progress = crate::progress::Progress::new(tiles.len() as u64, "tile", String::new(), me == 0);
        // No lock-step: a helper thread renders the tiles in order on the
        // rayon pool, up to AHEAD tiles ahead of the main thread, which
        // composites them as they come (MPI stays on it; its waits sleep,
        // see `comm::poll`). A rank that waits for a slower peer on one tile
        // spends the wait rendering the next ones, so per-tile imbalance
        // cancels over the tiles instead of adding up. "render" is the main
        // thread's wait for a tile, "composite" its time compositing (wall).
        const AHEAD: usize = 2;
        let render_ns = std::sync::atomic::AtomicU64::new(0);
        let tile_counts = std::sync::Mutex::new(raycast::KernelCounts::default());
        let render_tile = |i: usize| {
            let t = std::time::Instant::now();
            let r = raycast::render_shaded(&sh, &cam, &opts, rect.intersect(&tiles[i]), None, None);
            render_ns.fetch_add(t.elapsed().as_nanos() as u64, std::sync::atomic::Ordering::Relaxed);
            r.map(|(img, counts)| {
                *tile_counts.lock().unwrap() += counts;
                img
            })
        };
        let (wait0, comp0) = (crate::comm::wait_seconds(), tel.get("composite"));
        let stop = std::sync::atomic::AtomicBool::new(false);
        std::thread::scope(|sc| -> Result<()> {
            let (tx, rx) = std::sync::mpsc::sync_channel::<Result<crate::image::PartialImage>>(AHEAD);
            let stop = &stop;
            let render_tile = &render_tile;
            let n_tiles = tiles.len();
            sc.spawn(move || {
                for i in 0..n_tiles {
                    if stop.load(std::sync::atomic::Ordering::Relaxed) || tx.send(render_tile(i)).is_err() {
                        break;
                    }
                }
            });
            let mut run = || -> Result<()> {
                for (i, trect) in tiles.iter().enumerate() {
                    fault::enter("render", me)?;
                    let t_wait = std::time::Instant::now();
                    let part =
                        rx.recv().map_err(|_| Error::invalid("the tile renderer stopped (a render panicked)"))??;
                    tel.wait_s += t_wait.elapsed().as_secs_f64();
                    let mut tstats = composite::Stats::default();
                    let composited = tel.time("composite", || {
                        let wire = composite::Wire { grey: sh.grey(), ..Default::default() };
                        composite::composite_with(comm, part, *trect, &order_of_ranks, s.composite, wire, &mut tstats)
                    });
                    let (rows, piece) = composited?;
                    // This rank owns every pixel of its rows of the tile, drawn or
                    // not, so the written image has no holes (tiled == untiled).
                    let band = PixelRect { x0: trect.x0, y0: rows.start, w: trect.w, h: rows.len() };
                    let piece = if band.is_empty() { piece } else { piece.crop(band) };
                    stats.bytes_sent += tstats.bytes_sent;
                    owned += piece.pixels.len() as u64 * pixel_bytes;
                    // Tiles in flight: up to AHEAD rendered and waiting, one being
                    // rendered, besides the one compositing (in tstats).
                    let ahead = (AHEAD as u64 + 1) * (tile * tile) as u64 * pixel_bytes;
                    tel.peak_image_bytes =
                        tel.peak_image_bytes.max(tstats.peak_pixels as u64 * pixel_bytes + owned + ahead);
                    pieces.push(piece);
                    progress.done(i as u64 + 1);
                }
                Ok(())
            };
            let r = run();
            // On an error the renderer stops after its current tile.
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
            drop(rx);
            r
        })?;
        tel.kernel += tile_counts.into_inner().unwrap();
        // Tiled phases: "render" is the tiles' render time (in the helper
        // thread, overlapped), "composite" the compositing work, "wait" the
        // main thread's waits for its renderer and for peers.
        let peer_wait = crate::comm::wait_seconds() - wait0;
        tel.wait_s += peer_wait;
        let render_s = render_ns.load(std::sync::atomic::Ordering::Relaxed) as f64 * 1e-9;
        for ph in tel.phases.iter_mut() {
            match ph.0 {
                "render" => ph.1 += render_s,
                "composite" => ph.1 = comp0 + (ph.1 - comp0 - peer_wait).max(0.0),
                _ => {}
            }
        }
        if !tel.phases.iter().any(|p| p.0 == "render") {
            tel.phases.push(("render", render_s));
        }
        let share = output::distributed::Share { pieces: &pieces, width: nx, height: ny, grey: sh.grey() };
        if me == 0 && s.output.is_some() {
            // Rank 0's PNG strip and the strip it receives.
            tel.peak_image_bytes += (nx * tile * if s.png16 { 6 } else { 3 } * 2) as u64;
        }
        fault::enter("gather", me)?;
        let tel_so_far = tel.clone();
        tel.time("write", || -> Result<()> {
            if let Some(p) = &s.output {
                let scale = share.display_scale(comm, s.sigma_clip)?;
                output::distributed::write_png(comm, outputs.tmp("-o"), p, &share, scale, s.png16, tile)?;
            }
            if let Some(p) = &s.raw {
                output::distributed::write_rgba_npy(comm, outputs.tmp("--raw"), p, &share)?;
            }
            write_tf_plot(comm, &scene, &outputs, &field, s)?;
            write_metadata(comm, &outputs, s, &field, &tel_so_far, &["-o"])?;
            outputs.commit(comm)
        })?;
        None
    };
    tel.bytes_sent = stats.bytes_sent;
    tel.peak_image_bytes = tel.peak_image_bytes.max(stats.peak_pixels as u64 * pixel_bytes);
    tel.bytes_read = ds.source.bytes_read();
    tel.os_bytes_read = crate::telemetry::os_bytes_read();
    tel.phases.push(("total", t_all.elapsed().as_secs_f64()));
    tel.samples = tel.kernel.sampled * s.samples_per_cell as u64;
    tracing::info!(
        "rank {}: kernel sampled {} cell crossings ({} samples); skipped as empty {} cell crossings and {} brick visits; {} rays stopped early",
        comm.rank(),
        tel.kernel.sampled,
        tel.samples,
        tel.kernel.skipped_cells,
        tel.kernel.skipped_bricks,
        tel.kernel.stopped
    );
    write_metrics(comm, metrics, "render", &s.data, (nx, ny), tile, &tel)?;
    if let Some(img) = &image {
        warn_if_empty("the image", &img.data, 4);
    }
    Ok(RenderOutcome { image, telemetry: tel, tf: scene.color_tf().cloned() })
}

/// The front-to-back order of the ranks for `cam`'s rays: along the common
/// direction of a plane-parallel camera, or as seen from a central lens's
/// eye. An omni-directional stereo eye starts its rays on a circle of
/// radius |offset| around the eye, so no split plane between ranks may
/// cross that circle (else no one order holds for every ray).
fn rank_order(dec: &Decomposition, cam: &Camera, unit: PathUnit) -> Result<Vec<usize>> {
    if let Camera::Central(c) = cam {
        if unit == PathUnit::Depth && c.compat == crate::camera::Compat::Sound {
            return Err(Error::invalid(
                "--path-unit depth measures paths in units of a ray's length: a central lens has one only with --yt-lens (use --path-unit code)",
            ));
        }
        let d = dec.distance_to_splits(c.eye);
        if c.ods != 0.0 && d <= c.ods.abs() {
            return Err(Error::invalid(format!(
                "the stereo eyes (separation {}) straddle a boundary between ranks {d:e} from --position: no one compositing order holds; use fewer ranks or move the eye",
                2.0 * c.ods.abs()
            )));
        }
    }
    Ok(match (cam.common_direction(), cam.eye()) {
        (Some(d), _) => dec.visibility_order(d),
        (None, Some(e)) => dec.visibility_order_from(e),
        (None, None) => return Err(Error::invalid("a lens with neither a common direction nor an eye")),
    })
}

/// The annotation lines of this rank and the display scale they are drawn
/// at. The lines must show at full brightness over gas of any brightness,
/// so the frame is first rendered without them; its display scale
/// (`--sigma-clip` or the maximum, as the PNG uses) becomes the lines'
/// radiance, and the PNG keeps that scale. `None` without annotations.
#[allow(clippy::too_many_arguments)]
fn annotation_lines(
    comm: &dyn Comm,
    h: &Hierarchy,
    sh: &raycast::Shading,
    cam: &Camera,
    order: &[usize],
    s: &RenderSettings,
    tel: &mut Telemetry,
    stats: &mut composite::Stats,
) -> Result<(Vec<crate::annotate::Segment>, Option<f64>)> {
    if !s.annotations.any() {
        return Ok((Vec::new(), None));
    }
    let gas = render_frames(comm, sh, std::slice::from_ref(cam), &[order.to_vec()], &[], None, s, tel, stats)?;
    let mut k = [gas.first().map(|g| output::display_scale(g, s.sigma_clip)).unwrap_or(0.0)];
    comm.allreduce(&mut k, ReduceOp::Max)?;
    let k = if k[0] > 0.0 && k[0].is_finite() { k[0] } else { 1.0 };
    let mut segs = crate::annotate::segments(h, &s.annotations);
    for sg in &mut segs {
        sg.rgb = sg.rgb.map(|c| c * k);
    }
    Ok((segs, Some(k)))
}

/// Write the PNG of `img`: at the lines' display scale when lines are
/// drawn (else `--sigma-clip`/max), with the colorbar overlay when asked.
#[allow(clippy::too_many_arguments)]
fn write_png_of(
    tmp: &Path,
    dest: &Path,
    img: &RgbaImage,
    s: &RenderSettings,
    line_scale: Option<f64>,
    tf: Option<&ColorTransferFunction>,
    field: &str,
    scaling: Scaling,
) -> Result<()> {
    let k = line_scale.unwrap_or_else(|| output::display_scale(img, s.sigma_clip));
    let Some(tf) = tf.filter(|_| s.annotations.colorbar) else {
        return match line_scale {
            Some(k) => output::write_png_file_scaled(tmp, dest, img, k, s.png16),
            None => output::write_png_file(tmp, dest, img, s.sigma_clip, s.png16),
        };
    };
    let k = if k > 0.0 && k.is_finite() { k } else { 1.0 };
    let mut shown = img.clone();
    let title = match scaling {
        Scaling::Log10 => format!("log10 {field} (code units)"),
        Scaling::Linear => format!("{field} (code units)"),
    };
    crate::overlay::colorbar(&mut shown, tf, &title, k);
    output::write_png_file_scaled(tmp, dest, &shown, k, s.png16)
}

/// The box whose line events this rank composites: its region, half-open,
/// closed on the domain's upper faces (and open towards infinity on the
/// domain's faces, so that lines just outside the domain are drawn once).
fn line_region(h: &Hierarchy, vol: &Volume) -> (DVec3, DVec3, [bool; 3]) {
    let (lo, hi) = region_bounds(&vol.tree);
    let ext = h.domain_right - h.domain_left;
    let at = |x: f64, y: f64, ax: usize| (x - y).abs() <= 1e-12 * ext[ax].abs().max(1e-300);
    let lo =
        DVec3::from_array(
            [0, 1, 2].map(|ax| if at(lo[ax], h.domain_left[ax], ax) { f64::NEG_INFINITY } else { lo[ax] }),
        );
    let hi =
        DVec3::from_array([0, 1, 2].map(|ax| if at(hi[ax], h.domain_right[ax], ax) { f64::INFINITY } else { hi[ax] }));
    (lo, hi, [0, 1, 2].map(|ax| hi[ax] == f64::INFINITY))
}

fn region_bounds(tree: &KdTree) -> (DVec3, DVec3) {
    let l = &tree.lattice;
    let r = &tree.region;
    (
        DVec3::new(l.plane(0, r.lo[0]), l.plane(1, r.lo[1]), l.plane(2, r.lo[2])),
        DVec3::new(l.plane(0, r.hi[0]), l.plane(1, r.hi[1]), l.plane(2, r.hi[2])),
    )
}

/// Off-axis projection: `sum f dl` or `sum f w dl / sum w dl` per pixel.
pub fn project(comm: &dyn Comm, s: &ProjectSettings) -> Result<ProjectOutcome> {
    let mut tel = Telemetry::default();
    let t_all = std::time::Instant::now();
    let me = comm.rank();
    one_field(&s.data, "a projection")?;
    let (ds, field) = open_dataset(comm, &s.data, &mut tel)?;
    let weight = s.weight.as_deref().map(|w| ds.hierarchy.resolve_field(w)).transpose()?;
    let cam = s.camera.resolve(&ds.hierarchy)?;
    let list: Vec<(&'static str, PathBuf, Kind)> = [
        ("-o", &s.output, Kind::Png),
        ("--raw", &s.raw, Kind::Npy),
        ("--fits", &s.fits, Kind::Fits),
        ("--metadata", &s.metadata.sidecar, Kind::Json),
    ]
    .into_iter()
    .filter_map(|(f, p, k)| p.clone().map(|p| (f, p, k)))
    .collect();
    let mut outputs = Outputs::of(comm, &list, &input_files(&ds, &s.data, None))?;
    let metrics = metrics_outputs(
        comm,
        &s.data,
        &input_files(&ds, &s.data, None),
        &list.iter().map(|o| o.1.clone()).collect::<Vec<_>>(),
    )?;
    let (nx, ny) = cam.resolution();
    let tiled = nx * ny > s.tile_size.max(1) * s.tile_size.max(1);
    if tiled && s.output.is_none() && s.raw.is_none() && s.fits.is_none() {
        return Err(Error::invalid(format!(
            "a projection of more than --tile-size^2 pixels ({nx}x{ny}) is written as it is made: give -o OUT.png, --raw OUT.npy and/or --fits OUT.fits"
        )));
    }
    if tiled && s.colorbar {
        return Err(Error::invalid(format!(
            "--colorbar draws on images of up to --tile-size^2 pixels ({nx}x{ny} is larger): raise --tile-size"
        )));
    }
    // Tiled: rank 0 holds one tile's sums and one strip of the PNG at a time.
    let (bx, by) = if tiled { (s.tile_size.min(nx), s.tile_size.min(ny)) } else { (nx, ny) };
    let image = |_: usize| crate::budget::projection_image_bytes(bx, by, me == 0);
    let fields = if weight.is_some() { 2 } else { 1 };
    let per_cell = fields * crate::budget::VOLUME_BYTES_PER_CELL;
    let dec = decompose_within_budget(&ds, comm, "this projection", per_cell, &image)?;
    let tree = tree_for(&ds, &s.data, &dec, comm);
    let po = s.options;
    if po.method != raycast::ProjectMethod::Integrate && weight.is_some() {
        return Err(Error::invalid("--weight weights the line integral: not with --method max or min"));
    }
    let contents = Contents { vertices: po.interpolate.is_some(), cells: po.interpolate.is_none(), stats: true };
    fault::enter("read", me)?;
    let (fv, wv) = tel.time("read+build", || -> Result<(Volume, Option<Volume>)> {
        let wv = match &weight {
            Some(w) => Some(build_volume(comm, &ds, &s.data, &dec, w, Scaling::Linear, contents, tree.clone())?),
            None => None,
        };
        Ok((build_volume(comm, &ds, &s.data, &dec, &field, Scaling::Linear, contents, tree)?, wv))
    })?;
    let mut bad = [fv.nonfinite() as f64 + wv.as_ref().map(|w| w.nonfinite() as f64).unwrap_or(0.0)];
    comm.allreduce(&mut bad, ReduceOp::Sum)?;
    if me == 0 && bad[0] > 0.0 {
        tracing::warn!(
            "{} non-finite cell values (NaN, infinite or beyond float32) in '{field}'{}: those cells are left out of the line integrals",
            bad[0],
            weight.as_ref().map(|w| format!(" or '{w}'")).unwrap_or_default()
        );
    }
    fault::enter("build", me)?;
    let (lo_b, hi_b) = region_bounds(&fv.tree);
    let rect = cam.footprint(lo_b, hi_b);
    tel.bricks = fv.tree.bricks.len();
    tel.cells = fv.tree.num_cells();
    let tile = s.tile_size.max(1);
    if nx * ny > tile * tile {
        let out = project_tiled(
            comm,
            s,
            &ds,
            &field,
            weight.as_deref(),
            &cam,
            (&fv, wv.as_ref()),
            rect,
            outputs,
            tel,
            t_all,
        )?;
        write_metrics(comm, metrics, "project", &s.data, (nx, ny), tile, &out.telemetry)?;
        return Ok(out);
    }
    fault::enter("render", me)?;
    let sums = tel.time("render", || raycast::project_with(&fv, wv.as_ref(), &cam, rect, po));
    fault::enter("gather", me)?;
    // Sums add over ranks (order does not matter for a line integral): each
    // rank sends only its footprint's sums; rank 0 adds them into the image.
    let full = tel.time("composite", || -> Result<Option<Vec<f64>>> {
        // Rank 0 starts from its own sums (no copy when they cover the
        // image); the others' footprints are added in place from the
        // received bytes, row by row.
        let add = |full: &mut [f64], x0: usize, y0: usize, w: usize, h: usize, v: &[f64]| {
            for r in 0..h {
                let dst = &mut full[2 * ((y0 + r) * nx + x0)..2 * ((y0 + r) * nx + x0 + w)];
                let src = &v[2 * r * w..2 * (r + 1) * w];
                if po.method == raycast::ProjectMethod::Integrate {
                    for (d, s) in dst.iter_mut().zip(src) {
                        *d += s;
                    }
                } else {
                    for (d, s) in dst.chunks_exact_mut(2).zip(src.chunks_exact(2)) {
                        combine_projection(d, s[0], s[1], po.method);
                    }
                }
            }
        };
        let own = sums.as_flattened();
        if comm.rank() == 0 {
            let mut full = if rect == PixelRect::full(nx, ny) {
                sums
            } else {
                let mut f = vec![0.0f64; 2 * nx * ny];
                add(&mut f, rect.x0, rect.y0, rect.w, rect.h, own);
                f.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
            };
            for r in 1..comm.size() {
                let b = comm.recv(r, TAG_PROJECT)?;
                let v: std::borrow::Cow<[f64]> = match bytemuck::try_cast_slice(&b) {
                    Ok(v) => std::borrow::Cow::Borrowed(v),
                    Err(_) => std::borrow::Cow::Owned(bytemuck::pod_collect_to_vec(&b)),
                };
                let (x0, y0, w, h) = (v[0] as usize, v[1] as usize, v[2] as usize, v[3] as usize);
                add(full.as_flattened_mut(), x0, y0, w, h, &v[4..]);
            }
            Ok(Some(full.into_flattened()))
        } else {
            let mut msg: Vec<f64> = Vec::with_capacity(4 + own.len());
            msg.extend([rect.x0 as f64, rect.y0 as f64, rect.w as f64, rect.h as f64]);
            msg.extend_from_slice(own);
            comm.send(0, TAG_PROJECT, bytemuck::cast_slice(&msg))?;
            Ok(None)
        }
    })?;
    if comm.rank() != 0 {
        tel.bytes_sent = (8 * (4 + 2 * rect.area())) as u64;
    }
    tel.bytes_read = ds.source.bytes_read();
    tel.os_bytes_read = crate::telemetry::os_bytes_read();
    let image = if let Some(full) = full {
        let data = (0..nx * ny)
            .map(|i| {
                if weight.is_some() {
                    if full[2 * i + 1] > 0.0 {
                        full[2 * i] / full[2 * i + 1]
                    } else {
                        0.0
                    }
                } else {
                    full[2 * i]
                }
            })
            .collect();
        Some(ScalarImage { width: nx, height: ny, data })
    } else {
        None
    };
    let tel_so_far = tel.clone();
    tel.time("write", || -> Result<()> {
        if let Some(img) = &image {
            if let Some(p) = &s.output {
                let title = s.colorbar.then(|| projection_title(&field, weight.as_deref(), s.options));
                output::write_scalar_png_file_bar(
                    outputs.tmp("-o"),
                    p,
                    img,
                    &Colormap::by_name(&s.cmap)?,
                    title.as_deref(),
                )?;
            }
            if let Some(p) = &s.raw {
                output::write_scalar_npy_file(outputs.tmp("--raw"), p, img)?;
            }
            if let Some(p) = &s.fits {
                let h = fits_header(s, &ds, &field, weight.as_deref())?;
                crate::output::metadata::write_fits_file(outputs.tmp("--fits"), p, img, &h)?;
            }
        }
        write_project_metadata(comm, &outputs, s, &field, &tel_so_far)?;
        outputs.commit(comm)
    })?;
    tel.phases.push(("total", t_all.elapsed().as_secs_f64()));
    write_metrics(comm, metrics, "project", &s.data, (nx, ny), s.tile_size, &tel)?;
    if let Some(img) = &image {
        warn_if_empty("the projection", &img.data, 1);
    }
    Ok(ProjectOutcome { image, telemetry: tel })
}

/// The tiles of an `nx x ny` image, row by row (the last ones cut short).
fn tile_rects(nx: usize, ny: usize, tile: usize) -> Vec<PixelRect> {
    (0..ny)
        .step_by(tile)
        .flat_map(|ty| {
            (0..nx).step_by(tile).map(move |tx| PixelRect {
                x0: tx,
                y0: ty,
                w: tile.min(nx - tx),
                h: tile.min(ny - ty),
            })
        })
        .collect()
}

/// The tag of projection sums sent to rank 0.
const TAG_PROJECT: u32 = 0x510;

/// Fold one rank's `(a, n)` of a pixel into `acc`: sums add; extremes
/// take the extreme over the ranks that saw data (`n > 0`).
fn combine_projection(acc: &mut [f64], a: f64, n: f64, method: raycast::ProjectMethod) {
    match method {
        raycast::ProjectMethod::Integrate => {
            acc[0] += a;
            acc[1] += n;
        }
        m if n > 0.0 => {
            acc[0] = match (acc[1] > 0.0, m) {
                (false, _) => a,
                (true, raycast::ProjectMethod::Max) => acc[0].max(a),
                (true, _) => acc[0].min(a),
            };
            acc[1] = 1.0;
        }
        _ => {}
    }
}

/// The value of a projected pixel from its combined `(a, n)`.
fn projection_value(a: f64, n: f64, weighted: bool) -> f64 {
    if weighted {
        if n > 0.0 {
            a / n
        } else {
            0.0
        }
    } else {
        a
    }
}

/// A projection larger than `--tile-size`^2: tile by tile, every rank
/// projects its footprint on the tile and rank 0 combines one tile at a
/// time and writes its rows into the raw float32 `.npy` (`--raw`, or a
/// temporary store beside the outputs), so no rank holds the image. The
/// PNG and the FITS file are then streamed from that store strip by strip.
#[allow(clippy::too_many_arguments)]
fn project_tiled(
    comm: &dyn Comm,
    s: &ProjectSettings,
    ds: &Dataset,
    field: &str,
    weight: Option<&str>,
    cam: &Camera,
    vols: (&Volume, Option<&Volume>),
    rect: PixelRect,
    mut outputs: Outputs,
    mut tel: Telemetry,
    t_all: std::time::Instant,
) -> Result<ProjectOutcome> {
    use std::os::unix::fs::FileExt;
    let me = comm.rank();
    let (nx, ny) = cam.resolution();
    let tile = s.tile_size.max(1);
    let po = s.options;
    let io = |p: &Path, e: std::io::Error| Error::Io { path: p.to_path_buf(), message: e.to_string() };
    // Rank 0's stores: the values as float64 rows in a temporary file
    // beside the outputs (what the PNG and the FITS file are streamed
    // from), and the --raw .npy (float32) when asked.
    let open_rw = |p: &Path| -> Result<std::fs::File> {
        std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(true).open(p).map_err(|e| io(p, e))
    };
    let (store, store_path, npy) = if me == 0 {
        let beside = s.output.as_ref().or(s.fits.as_ref()).or(s.raw.as_ref()).expect("an output");
        let dir = beside.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let p = dir.join(format!(".brickcast-projection-{}.f64.partial", std::process::id()));
        crate::output::plan::temps::register(&p);
        let f = open_rw(&p)?;
        let npy = match &s.raw {
            Some(_) => {
                let t = outputs.tmp("--raw").to_path_buf();
                let g = open_rw(&t)?;
                g.write_all_at(&npy_f32_header(ny, nx), 0).map_err(|e| io(&t, e))?;
                Some((g, t))
            }
            None => None,
        };
        (Some(f), Some(p), npy)
    } else {
        (None, None, None)
    };
    let header_len = npy_f32_header(ny, nx).len() as u64;
    let (mut lo_pos, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let tiles = tile_rects(nx, ny, tile);
    let mut progress = crate::progress::Progress::new(tiles.len() as u64, "tile", String::new(), me == 0);
    let mut sent = 0u64;
    for (k, trect) in tiles.iter().enumerate() {
        let r = rect.intersect(trect);
        fault::enter("render", me)?;
        let sums = tel.time("render", || raycast::project_with(vols.0, vols.1, cam, r, po));
        fault::enter("gather", me)?;
        let mut msg: Vec<f64> = vec![r.x0 as f64, r.y0 as f64, r.w as f64, r.h as f64];
        msg.extend(sums.iter().flatten());
        if me != 0 {
            sent += 8 * msg.len() as u64;
        }
        let parts = tel.time("composite", || -> Result<Option<Vec<Vec<u8>>>> {
            if comm.size() == 1 {
                Ok(Some(vec![bytemuck::cast_slice(&msg).to_vec()]))
            } else {
                comm.gather(bytemuck::cast_slice(&msg))
            }
        })?;
        if let (Some(parts), Some(f)) = (parts, &store) {
            let (tw, th) = (trect.w, trect.h);
            let mut acc = vec![0.0f64; 2 * tw * th];
            for p in parts {
                let v: Vec<f64> = bytemuck::pod_collect_to_vec(&p);
                let (x0, y0, w, h) = (v[0] as usize, v[1] as usize, v[2] as usize, v[3] as usize);
                for rr in 0..h {
                    for c in 0..w {
                        let i = (y0 + rr - trect.y0) * tw + (x0 + c - trect.x0);
                        let j = 4 + 2 * (rr * w + c);
                        combine_projection(&mut acc[2 * i..2 * i + 2], v[j], v[j + 1], po.method);
                    }
                }
            }
            tel.peak_image_bytes = tel.peak_image_bytes.max(8 * acc.len() as u64);
            let path = store_path.as_ref().unwrap();
            tel.time("write", || -> Result<()> {
                for rr in 0..th {
                    let row: Vec<f64> = (0..tw)
                        .map(|c| {
                            let i = rr * tw + c;
                            let v = projection_value(acc[2 * i], acc[2 * i + 1], weight.is_some());
                            if v > 0.0 && v.is_finite() {
                                lo_pos = lo_pos.min(v);
                                hi = hi.max(v);
                            }
                            v
                        })
                        .collect();
                    let px = ((trect.y0 + rr) * nx + trect.x0) as u64;
                    f.write_all_at(bytemuck::cast_slice(&row), 8 * px).map_err(|e| io(path, e))?;
                    if let Some((g, t)) = &npy {
                        let r32: Vec<f32> = row.iter().map(|&v| v as f32).collect();
                        g.write_all_at(bytemuck::cast_slice(&r32), header_len + 4 * px).map_err(|e| io(t, e))?;
                    }
                }
                Ok(())
            })?;
        }
        progress.done(k as u64 + 1);
    }
    let tel_so_far = tel.clone();
    fault::enter("write", me)?;
    tel.time("write", || -> Result<()> {
        if let (Some(f), Some(path)) = (&store, &store_path) {
            if let Some((g, t)) = &npy {
                g.sync_data().map_err(|e| io(t, e))?;
            }
            let read_rows = |r0: usize, n: usize| -> Result<Vec<f64>> {
                let mut b = vec![0u8; 8 * nx * n];
                f.read_exact_at(&mut b, 8 * (r0 * nx) as u64).map_err(|e| io(path, e))?;
                Ok(bytemuck::pod_collect_to_vec(&b))
            };
            if let Some(p) = &s.output {
                let cmap = Colormap::by_name(&s.cmap)?;
                output::write_scalar_png_streamed(outputs.tmp("-o"), p, nx, ny, tile, &read_rows, lo_pos, hi, &cmap)?;
            }
            if let Some(p) = &s.fits {
                let h = fits_header(s, ds, field, weight)?;
                crate::output::metadata::write_fits_streamed(outputs.tmp("--fits"), p, nx, ny, tile, &read_rows, &h)?;
            }
            let _ = std::fs::remove_file(path);
            crate::output::plan::temps::unregister(path);
        }
        write_project_metadata(comm, &outputs, s, field, &tel_so_far)?;
        outputs.commit(comm)
    })?;
    tel.bytes_sent = sent;
    tel.bytes_read = ds.source.bytes_read();
    tel.os_bytes_read = crate::telemetry::os_bytes_read();
    tel.phases.push(("total", t_all.elapsed().as_secs_f64()));
    Ok(ProjectOutcome { image: None, telemetry: tel })
}

/// A projection's metadata: the PNG's text chunks and the `--metadata`
/// sidecar (rank 0).
fn write_project_metadata(
    comm: &dyn Comm,
    outputs: &Outputs,
    s: &ProjectSettings,
    field: &str,
    tel: &Telemetry,
) -> Result<()> {
    if comm.rank() != 0 {
        return Ok(());
    }
    let dests: Vec<PathBuf> =
        [&s.output, &s.raw, &s.fits, &s.metadata.sidecar].into_iter().flatten().cloned().collect();
    let rec = crate::output::metadata::record(
        &s.metadata,
        &s.data.dataset,
        field,
        comm.size(),
        rayon::current_num_threads(),
        &tel.phases,
        &dests,
    );
    let pngs: Vec<&Path> = outputs.plan.tmp("-o").into_iter().collect();
    crate::output::metadata::emit(&rec, &pngs, outputs.plan.tmp("--metadata"))
}

/// `--metrics`: validated with the other outputs, before any data is read.
fn metrics_outputs(
    comm: &dyn Comm,
    d: &DataSettings,
    inputs: &[PathBuf],
    others: &[PathBuf],
) -> Result<Option<Outputs>> {
    match &d.metrics {
        None => Ok(None),
        Some(p) => {
            if others.iter().any(|o| o == p) {
                return Err(Error::invalid(format!("--metrics {}: the same file as another output", p.display())));
            }
            Ok(Some(Outputs::of(comm, &[("--metrics", p.clone(), Kind::Jsonl)], inputs)?))
        }
    }
}

/// This process's peak resident memory (`getrusage`, bytes).
pub fn peak_rss_bytes() -> u64 {
    // SAFETY: getrusage fills the struct it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return 0;
    }
    u.ru_maxrss.max(0) as u64 * 1024
}

/// Write one JSON record per rank (gathered to rank 0) into `--metrics`.
/// The cores the job may use on this node: the CPUs of this process's
/// cgroup cpuset (what Slurm's task/cgroup grants), else the online CPUs.
/// Not `available_parallelism`: that follows this rank's CPU affinity,
/// which mpirun narrows to one core per rank.
fn node_cores() -> usize {
    let cpuset = || -> Option<usize> {
        let text = std::fs::read_to_string("/proc/self/cgroup").ok()?;
        let rel = text.lines().find_map(|l| l.strip_prefix("0::"))?;
        let v = std::fs::read_to_string(format!("/sys/fs/cgroup{}/cpuset.cpus.effective", rel.trim())).ok()?;
        let mut n = 0usize;
        for part in v.trim().split(',').filter(|p| !p.is_empty()) {
            n += match part.split_once('-') {
                Some((a, b)) => b.trim().parse::<usize>().ok()?.checked_sub(a.trim().parse::<usize>().ok()?)? + 1,
                None => part.trim().parse::<usize>().map(|_| 1).ok()?,
            };
        }
        (n > 0).then_some(n)
    };
    // SAFETY: sysconf has no preconditions.
    let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    cpuset().or((online > 0).then_some(online as usize)).unwrap_or(0)
}

/// This process's node: its cores ([`node_cores`]), the ranks sharing it (the
/// launcher's local size; else the ranks over Slurm's node count; 1 for a
/// single process) and the job's nodes (Slurm's), 0 where unknown.
fn node_shape(ranks: usize) -> (usize, usize, usize) {
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.trim().parse::<usize>().ok()).filter(|&n| n > 0);
    let cores = node_cores();
    let nodes = env("SLURM_NNODES").or_else(|| env("SLURM_JOB_NUM_NODES")).unwrap_or(0);
    let per_node = ["OMPI_COMM_WORLD_LOCAL_SIZE", "MPI_LOCALNRANKS", "SLURM_NTASKS_PER_NODE"]
        .iter()
        .find_map(|k| env(k))
        .or_else(|| (nodes > 0).then(|| ranks.div_ceil(nodes)))
        .or_else(|| (ranks == 1).then_some(1))
        .unwrap_or(0);
    (cores, per_node, nodes)
}

/// A gathered count, or null when 0 (unknown).
fn known(x: f64) -> serde_json::Value {
    if x >= 1.0 {
        serde_json::json!(x as u64)
    } else {
        serde_json::Value::Null
    }
}

fn write_metrics(
    comm: &dyn Comm,
    out: Option<Outputs>,
    command: &str,
    d: &DataSettings,
    image: (usize, usize),
    tile: usize,
    tel: &Telemetry,
) -> Result<()> {
    let Some(mut out) = out else { return Ok(()) };
    let mut v = tel.to_vec();
    v.extend([peak_rss_bytes() as f64, rayon::current_num_threads() as f64]);
    v.extend([
        tel.samples as f64,
        tel.kernel.sampled as f64,
        tel.kernel.skipped_cells as f64,
        tel.kernel.skipped_bricks as f64,
        tel.kernel.stopped as f64,
    ]);
    v.push(tel.wait_s);
    // This rank's node: its cores, the ranks sharing it and the job's nodes
    // (0: unknown), so that `scaling report` can tell oversubscribed runs.
    let (cores, per_node, nodes) = node_shape(comm.size());
    v.extend([cores as f64, per_node as f64, nodes as f64]);
    let rows = comm.gather(bytemuck::cast_slice(&v))?;
    if let Some(rows) = rows {
        let mpi = comm.describe();
        let mut text = String::new();
        for (r, row) in rows.iter().enumerate() {
            let x: Vec<f64> = bytemuck::pod_collect_to_vec(row);
            let phases: serde_json::Map<String, serde_json::Value> =
                Telemetry::PHASES.iter().enumerate().map(|(i, p)| (p.to_string(), serde_json::json!(x[i]))).collect();
            let (ours, os) = (x[6], x[11]);
            let rec = serde_json::json!({
                "command": command,
                "rank": r,
                "ranks": comm.size(),
                "threads": x[15] as u64,
                "dataset": d.dataset,
                "git_revision": env!("BRICKCAST_GIT_REV"),
                "mpi": mpi,
                "image": [image.0, image.1],
                "tile_size": tile,
                "frames": x[13] as u64,
                "phases_s": phases,
                "bytes_read": ours as u64,
                "os_bytes_read": os as u64,
                "amplification": if ours > 0.0 { os / ours } else { 0.0 },
                "bytes_sent": x[9] as u64,
                "peak_rss_bytes": x[14] as u64,
                "bricks": x[7] as u64,
                "cells": x[8] as u64,
                "samples": x[16] as u64,
                "crossings_sampled": x[17] as u64,
                "cells_skipped": x[18] as u64,
                "bricks_skipped": x[19] as u64,
                "rays_stopped": x[20] as u64,
                "wait_s": x[21],
                "node_cores": known(x[22]),
                "ranks_per_node": known(x[23]),
                "nodes": known(x[24]),
            });
            text += &rec.to_string();
            text.push('\n');
        }
        let t = out.tmp("--metrics");
        std::fs::write(t, text).map_err(|e| Error::Io { path: t.to_path_buf(), message: e.to_string() })?;
    }
    out.commit(comm)
}

/// The header of a float32 C-order `.npy` of shape (rows, cols), version
/// 1.0, padded so the data start on a 64-byte boundary.
fn npy_f32_header(rows: usize, cols: usize) -> Vec<u8> {
    let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    let unpadded = 10 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let mut h = b"\x93NUMPY\x01\x00".to_vec();
    let hl = (dict.len() + pad + 1) as u16;
    h.extend_from_slice(&hl.to_le_bytes());
    h.extend_from_slice(dict.as_bytes());
    h.extend(std::iter::repeat_n(b' ', pad));
    h.push(b'\n');
    h
}

/// The FITS header of a projection.
fn fits_header<'a>(
    s: &'a ProjectSettings,
    ds: &Dataset,
    field: &'a str,
    weight: Option<&'a str>,
) -> Result<crate::output::metadata::FitsHeaderOwned> {
    let plane = s.camera.resolve_plane(&ds.hierarchy)?;
    let po = s.options;
    let method = match po.method {
        raycast::ProjectMethod::Integrate if po.interpolate.is_some() => "integrate (trilinear)",
        raycast::ProjectMethod::Integrate => "integrate",
        raycast::ProjectMethod::Max => "max",
        raycast::ProjectMethod::Min => "min",
    };
    let units = match (weight, po.method) {
        (None, raycast::ProjectMethod::Integrate) => "code units x code_length",
        _ => "code units",
    };
    Ok(crate::output::metadata::FitsHeaderOwned {
        field: field.to_string(),
        weight: weight.map(str::to_string),
        method: method.to_string(),
        units: units.to_string(),
        center: plane.center.to_array(),
        normal: plane.normal.to_array(),
        north: plane.up.to_array(),
        width: plane.width,
        depth: plane.depth,
        dataset: s.data.dataset.clone(),
    })
}

/// What a projection's pixels hold, with units (code units: the frontends
/// record no unit system brickcast converts).
fn projection_title(field: &str, weight: Option<&str>, po: raycast::ProjectOptions) -> String {
    match (po.method, weight) {
        (raycast::ProjectMethod::Integrate, None) => format!("int {field} dl (code units x length)"),
        (raycast::ProjectMethod::Integrate, Some(w)) => format!("{field}, {w}-weighted (code units)"),
        (raycast::ProjectMethod::Max, _) => format!("max {field} (code units)"),
        (raycast::ProjectMethod::Min, _) => format!("min {field} (code units)"),
    }
}

/// The `info` report.
pub fn info(spec: &str, format: Option<crate::data::Format>, extrema: bool) -> Result<String> {
    fault::enter("open", 0)?;
    let ds = match format {
        Some(f) => crate::data::open_as(spec, f)?,
        None => crate::data::open(spec)?,
    };
    let h = &ds.hierarchy;
    let mut s = String::new();
    s.push_str(&format!("dataset: {}\n", h.name));
    s.push_str(&format!("domain: {:?} .. {:?}\n", h.domain_left.to_array(), h.domain_right.to_array()));
    s.push_str(&format!("root cells: {:?}\n", h.root_dims));
    s.push_str(&format!("levels: {}\n", h.num_levels()));
    let per = h.grids_per_level();
    for (l, n) in per.iter().enumerate() {
        let cells: u64 = h.grids.iter().filter(|g| g.level as usize == l).map(|g| g.num_cells()).sum();
        let ratio = if l + 1 < per.len() { format!(", refine by {}", h.ratio(l as u32)) } else { String::new() };
        s.push_str(&format!(
            "  level {l}: {n} grids, {cells} cells, cell width {:?}{ratio}\n",
            h.cell_width(l as u32).to_array()
        ));
    }
    s.push_str(&format!("total cells: {}\n", h.grids.iter().map(|g| g.num_cells()).sum::<u64>()));
    s.push_str(&format!("fields: {}\n", h.fields.join(", ")));
    for (k, v) in &h.notes {
        s.push_str(&format!("{k}: {v}\n"));
    }
    if extrema {
        // The extrema read one grid at a time: the largest must fit.
        let largest = h.grids.iter().map(|g| g.num_cells()).max().unwrap_or(0);
        let volume = largest.saturating_mul(crate::budget::VOLUME_BYTES_PER_CELL);
        crate::budget::check("the extrema (use --no-extrema to skip them)", volume, &|_| 0, 1)?;
        for f in &h.fields {
            let (lo, hi, _) = ds.field_extrema(f)?;
            s.push_str(&format!("extrema of {f} (finest data): min {lo:.6e}, max {hi:.6e}\n"));
        }
    }
    Ok(s)
}

/// A movie: frames of one scene from one build (see [`movie`]).
#[derive(Clone, Debug, Default)]
pub struct MovieSettings {
    /// Number of frames (>= 1).
    pub frames: usize,
    /// Orbit about the up axis through the focus: frame `i` of `N` is
    /// turned by `orbit * i / N` degrees (`360` loops without a repeated
    /// frame).
    pub orbit: Option<f64>,
    /// Zoom: frame `i` is zoomed by `zoom^(i/(N-1))` (first 1, last `zoom`).
    pub zoom: Option<f64>,
    /// A keyframed path, sampled at `N` equal steps from the first
    /// keyframe's time to the last.
    pub keyframes: Vec<crate::motion::Keyframe>,
    /// Render only this frame (the same image the whole movie gives it).
    pub only_frame: Option<usize>,
    /// Frames per second of the MP4.
    pub fps: f64,
    /// Where to write the MP4 (default: the frame pattern without its
    /// number, `.mp4`); `None` with `no_mp4` writes none.
    pub mp4: Option<PathBuf>,
    pub no_mp4: bool,
    /// Split the ranks into this many groups (sub-communicators); each
    /// holds the whole decomposition over its ranks and renders every
    /// G-th frame (1: all ranks render every frame together).
    pub frame_groups: usize,
    /// Longest ffmpeg may take for the MP4 (`None`: 60 s + 1 s a frame).
    pub mp4_timeout: Option<std::time::Duration>,
}

/// Warn (rank 0 holds the image) when `what` came out empty: no pixel with
/// a finite non-zero value in its first three channels (`channels` per
/// pixel), so a user does not take a black file for a result.
pub fn warn_if_empty<T: Copy + Into<f64>>(what: &str, data: &[T], channels: usize) -> bool {
    let shown = channels.min(3);
    let mut nan = 0usize;
    let mut drawn = 0usize;
    for px in data.chunks(channels) {
        if px[..shown].iter().any(|&v| v.into().is_nan()) {
            nan += 1;
        } else if px[..shown].iter().any(|&v| v.into() != 0.0 && v.into().is_finite()) {
            drawn += 1;
        }
    }
    if drawn > 0 {
        return false;
    }
    let pixels = data.len() / channels.max(1);
    let why = if nan > 0 {
        format!("{nan} of {pixels} pixels are not a number (the data may hold NaN)")
    } else {
        "every pixel is zero: check --bounds against `brickcast tf`, the transfer function, and the view (--width, --fov, --center)".to_string()
    };
    tracing::warn!("{what} is empty: {why}");
    true
}

/// The largest `--orbit`, degrees (a million: 2,778 turns).
const MAX_ORBIT: f64 = 1e6;

/// Widest frame number a movie pattern may ask for (`%012d`).
const MAX_FRAME_WIDTH: usize = 12;

/// Longest ffmpeg may take to encode a movie's MP4: 60 s plus 1 s a frame.
fn ffmpeg_limit(frames: usize) -> std::time::Duration {
    std::time::Duration::from_secs(60 + frames as u64)
}

impl MovieSettings {
    /// The checks of the movie's own values (frames, zoom, orbit, fps),
    /// which need no dataset: the CLI makes them before anything is opened.
    pub fn check(&self) -> Result<()> {
        if self.frames == 0 || self.frames > 1_000_000 {
            return Err(Error::invalid(format!("--frames {}: must be from 1 to 1000000", self.frames)));
        }
        if let Some(z) = self.zoom {
            if !(z > 0.0 && z.is_finite()) {
                return Err(Error::invalid(format!("--zoom {z}: must be a finite positive factor")));
            }
        }
        if let Some(o) = self.orbit {
            if !(o.is_finite() && o.abs() <= MAX_ORBIT) {
                return Err(Error::invalid(format!(
                    "--orbit {o:e}: must be a finite angle of at most {MAX_ORBIT:e} degrees either way"
                )));
            }
        }
        if !(self.fps > 0.0 && self.fps <= 1000.0) {
            return Err(Error::invalid(format!("--fps {}: must be in (0, 1000]", self.fps)));
        }
        Ok(())
    }
}

/// `PATTERN` with its `%d` / `%0Nd` replaced by `i`.
pub fn frame_path(pattern: &Path, i: usize) -> Result<PathBuf> {
    if pattern.parent().is_some_and(|d| d.to_string_lossy().contains('%')) {
        return Err(Error::invalid(format!(
            "{}: the frame number pattern belongs in the file name, not the directory",
            pattern.display()
        )));
    }
    let s = pattern.to_string_lossy();
    let at = s.find('%').ok_or_else(|| {
        Error::invalid(format!("{}: a movie's output needs a frame number pattern such as frame_%04d.png", s))
    })?;
    let rest = &s[at + 1..];
    let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    if !rest[digits.len()..].starts_with('d') || s[at + 1 + digits.len() + 1..].contains('%') {
        return Err(Error::invalid(format!("{s}: the frame number pattern must be one %d or %0Nd")));
    }
    let width_digits = digits.trim_start_matches('0');
    let width: usize = match width_digits.parse::<usize>() {
        Ok(w) if w <= MAX_FRAME_WIDTH => w,
        Err(_) if width_digits.is_empty() => 0,
        _ => {
            return Err(Error::invalid(format!(
                "{}: the frame number's width {width_digits} is too large (at most {MAX_FRAME_WIDTH} digits)",
                crate::scene::echo(&s)
            )))
        }
    };
    let num = if digits.starts_with('0') { format!("{i:0width$}") } else { format!("{i:width$}") };
    Ok(PathBuf::from(format!("{}{}{}", &s[..at], num, &s[at + 1 + digits.len() + 1..])))
}

/// The view a camera starts from, for motion.
fn initial_view(cam: &Camera, c: &CameraSettings, h: &Hierarchy) -> crate::motion::View {
    use crate::motion::View;
    match cam {
        Camera::PlaneParallel(p) => View {
            position: p.center - p.depth * p.normal,
            forward: p.normal,
            up: p.up,
            focus: p.center,
            fov: 0.0,
            width: p.width.0,
        },
        Camera::Central(k) => {
            let centre = c.center.unwrap_or(0.5 * (h.domain_left + h.domain_right));
            let focus = match (c.position, c.lens) {
                (Some(_), _) => centre,
                (None, LensKind::Perspective) => k.eye + (centre - k.eye).dot(k.forward) * k.forward,
                (None, _) => k.eye,
            };
            View { position: k.eye, forward: k.forward, up: k.up, focus, fov: k.fov.to_degrees(), width: 0.0 }
        }
    }
}

/// The camera settings of `view` for a camera like `c`.
fn view_settings(view: &crate::motion::View, c: &CameraSettings, base: &Camera) -> CameraSettings {
    match base {
        Camera::PlaneParallel(p) => {
            let aspect = p.width.0 / p.width.1;
            CameraSettings {
                center: Some(view.focus),
                normal: view.forward,
                north: view.up,
                width: Some((view.width, view.width / aspect)),
                depth: Some(p.depth),
                ..c.clone()
            }
        }
        Camera::Central(_) => CameraSettings {
            position: Some(view.position),
            center: Some(view.position + view.forward),
            north: view.up,
            fov: Some(view.fov),
            ..c.clone()
        },
    }
}

/// The camera of every frame of movie `m` of scene `s`.
pub fn movie_cameras(s: &RenderSettings, m: &MovieSettings, h: &Hierarchy) -> Result<Vec<Camera>> {
    m.check()?;
    let base = s.camera.resolve(h)?;
    let v0 = initial_view(&base, &s.camera, h);
    let n = m.frames;
    if !m.keyframes.is_empty() {
        crate::motion::check_path(&m.keyframes)?;
        if let Camera::Central(c) = &base {
            for k in &m.keyframes {
                if crate::camera::check_fov(c.kind, k.fov).is_err() {
                    let range = if c.kind == crate::camera::CentralKind::Fisheye { "(0, 360]" } else { "(0, 180)" };
                    return Err(Error::invalid(format!(
                        "keyframe at t = {}: fov {} must lie in {range} degrees",
                        k.t, k.fov
                    )));
                }
            }
        }
    }
    (0..n)
        .map(|i| {
            let u = if n > 1 { i as f64 / (n - 1) as f64 } else { 0.0 };
            let mut v = if m.keyframes.is_empty() {
                v0
            } else {
                let (t0, t1) = (m.keyframes[0].t, m.keyframes[m.keyframes.len() - 1].t);
                let mut w = crate::motion::path(&m.keyframes, t0 + (t1 - t0) * u)?;
                w.width = v0.width;
                w
            };
            if let Some(z) = m.zoom {
                v = v.zoom(z.powf(u));
            }
            if let Some(o) = m.orbit {
                v = v.orbit(o / n as f64 * i as f64, None);
            }
            view_settings(&v, &s.camera, &base).resolve(h)
        })
        .collect()
}

/// Render a movie: load, decompose and build the bricks once, then render,
/// composite and write every frame (`-o`/`--raw` are frame patterns such as
/// `DIR/frame_%04d.png`), and make an MP4 with `ffmpeg` when it is on the
/// PATH (else print the command that would).
pub fn movie(world: &dyn Comm, s: &RenderSettings, m: &MovieSettings) -> Result<RenderOutcome> {
    let comm = world;
    let mut tel = Telemetry::default();
    let t_all = std::time::Instant::now();
    let me = comm.rank();
    if s.stereo.is_some() {
        return Err(Error::invalid("--stereo is not available for movies yet: render the eyes as two movies"));
    }
    if s.tf_plot.is_some() {
        return Err(Error::invalid(
            "--tf-plot is for single renders: plot a movie's transfer function with brickcast tf",
        ));
    }
    if s.data.metrics.is_some() {
        return Err(Error::invalid("--metrics is for render and project (a movie's table is printed per run)"));
    }
    if s.exr.is_some() || s.metadata.sidecar.is_some() {
        return Err(Error::invalid(
            "--exr and --metadata are for single renders (a movie's frames carry their metadata in PNG text chunks)",
        ));
    }
    if m.frame_groups > 1 && s.data.io == IoMode::Collective {
        return Err(Error::invalid(
            "--io collective needs the MPI world, and --frame-groups splits it: use one of them",
        ));
    }
    let (ds, field) = open_dataset(comm, &s.data, &mut tel)?;
    let cams = movie_cameras(s, m, &ds.hierarchy)?;
    if me == 0 {
        for w in ineffective_settings(s) {
            tracing::warn!("{w}");
        }
        if !m.keyframes.is_empty() && (s.camera.position.is_some() || s.camera.fov.is_some()) {
            tracing::warn!(
                "--position and --fov have no effect beside [[movie.keyframe]] paths (the keyframes set them)"
            );
        }
    }
    let frames: Vec<usize> = match m.only_frame {
        Some(i) if i >= cams.len() => {
            return Err(Error::invalid(format!("--frame {i}: the movie has frames 0 to {}", cams.len() - 1)))
        }
        Some(i) => vec![i],
        None => (0..cams.len()).collect(),
    };
    let (nx, ny) = cams[0].resolution();
    let tile = s.tile_size.max(1);
    if nx * ny > tile * tile {
        return Err(Error::invalid(format!(
            "movies render frames of up to --tile-size^2 pixels ({nx}x{ny} is larger): raise --tile-size"
        )));
    }
    // Frame groups: the ranks split into G groups of consecutive ranks;
    // each holds the whole decomposition over its ranks and renders every
    // G-th frame.
    let g_count = m.frame_groups.max(1);
    if g_count > world.size() {
        return Err(Error::invalid(format!(
            "--frame-groups {g_count}: more groups than the {} rank(s) of this job",
            world.size()
        )));
    }
    let my_group = world.rank() * g_count / world.size();
    let members: Vec<usize> = (0..world.size()).filter(|r| r * g_count / world.size() == my_group).collect();
    let sub;
    let comm: &dyn Comm = if g_count == 1 {
        world
    } else {
        sub = crate::comm::SubComm::new(world, members)?;
        &sub
    };
    let frames: Vec<usize> =
        frames.into_iter().enumerate().filter(|(k, _)| k % g_count == my_group).map(|x| x.1).collect();
    // Every frame's outputs and the MP4 are validated before any data is
    // read: the patterns first, then (the frames' directory made if
    // missing, and removed again if validation fails) the first frame's
    // files in full and every frame's name against the inputs.
    let mut inputs = input_files(&ds, &s.data, s.tf.as_deref());
    inputs.extend(s.tf_file.iter().cloned());
    let frame_list = |i: usize| -> Result<Vec<(&'static str, PathBuf, Kind)>> {
        let mut l = Vec::new();
        if let Some(p) = &s.output {
            l.push(("-o", frame_path(p, i)?, Kind::Png));
        }
        if let Some(p) = &s.raw {
            l.push(("--raw", frame_path(p, i)?, Kind::Npy));
        }
        Ok(l)
    };
    frame_list(0)?;
    let mp4 = match (&s.output, m.no_mp4 || m.only_frame.is_some()) {
        (Some(p), false) => Some(match &m.mp4 {
            Some(x) => x.clone(),
            None => {
                let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                let stem = name.split('%').next().unwrap_or("movie").trim_end_matches(['_', '-', '.']).to_string();
                p.with_file_name(format!("{}.mp4", if stem.is_empty() { "movie" } else { &stem }))
            }
        }),
        _ => None,
    };
    {
        let first = frame_list(frames.first().copied().unwrap_or(0))?;
        let mut list: Vec<(&'static str, &Path, Kind)> = first.iter().map(|(f, p, k)| (*f, p.as_path(), *k)).collect();
        if let Some(x) = &mp4 {
            list.push(("--mp4", x.as_path(), Kind::Mp4));
        }
        crate::output::plan::OutputPlan::new(&list, &inputs, std::process::id() as u64)?.discard();
        // Every frame against the inputs: one canonical directory per
        // pattern, names compared by path (linear in the frames); a frame
        // file that exists already (a symlink, a hard link, a read-only
        // file) is checked in full, as the first frame's were.
        let canon_inputs: std::collections::HashSet<PathBuf> =
            inputs.iter().filter_map(|p| std::fs::canonicalize(p).ok()).collect();
        for (flag, kind, p) in [("-o", Kind::Png, &s.output), ("--raw", Kind::Npy, &s.raw)] {
            let Some(p) = p else { continue };
            let dir = p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
            let Ok(cdir) = std::fs::canonicalize(dir) else { continue };
            for &i in &frames {
                let f = frame_path(p, i)?;
                if canon_inputs.contains(&cdir.join(f.file_name().unwrap_or_default())) {
                    return Err(Error::invalid(format!(
                        "{}: frame {i} would replace an input of this run",
                        f.display()
                    )));
                }
                if std::fs::symlink_metadata(&f).is_ok() {
                    crate::output::plan::OutputPlan::new(
                        &[(flag, f.as_path(), kind)],
                        &inputs,
                        std::process::id() as u64,
                    )
                    .map_err(|e| Error::invalid(format!("frame {i}: {e}")))?
                    .discard();
                }
            }
        }
    }
    let image = |p: usize| crate::budget::image_bytes(nx, ny, tile, p, comm.rank() == 0);
    let spec = multi_spec(s)?;
    let per_cell = crate::budget::VOLUME_BYTES_PER_CELL * spec.as_ref().map_or(1, |m| m.fields().len() as u64);
    let dec = decompose_within_budget(&ds, comm, "this movie", per_cell, &image)?;
    let orders: Vec<Vec<usize>> =
        frames.iter().map(|&i| rank_order(&dec, &cams[i], s.path_unit)).collect::<Result<_>>()?;
    let scene = build_scene(comm, &ds, &field, &dec, s, spec, &mut tel)?;
    let vol = scene.vol();
    tel.bricks = vol.tree.bricks.len();
    tel.cells = vol.tree.num_cells();
    let mut stats = composite::Stats::default();
    let (segments, line_scale) = match frames.first() {
        Some(&i) => {
            let sh = scene.shading(&cams[i], s);
            annotation_lines(comm, &ds.hierarchy, &sh, &cams[i], &orders[0], s, &mut tel, &mut stats)?
        }
        None => (Vec::new(), None),
    };
    let mut first = None;
    let group = if g_count > 1 { format!(" (frame group {my_group})") } else { String::new() };
    let mut progress = crate::progress::Progress::new(frames.len() as u64, "frame", group, comm.rank() == 0);
    let total = frames.len();
    let incomplete = |done: usize| {
        crate::output::plan::temps::set_incomplete(Some(format!(
            "the movie is incomplete: {done} of {total} frame(s) written{}",
            if mp4.is_some() { ", no MP4" } else { "" }
        )))
    };
    incomplete(0);
    for (k, &i) in frames.iter().enumerate() {
        let mut outputs = Outputs::of(comm, &frame_list(i)?, &inputs)?;
        let region = Some(line_region(&ds.hierarchy, vol));
        let sh = scene.shading(&cams[i], s);
        let imgs = render_frames(comm, &sh, &cams[i..=i], &orders[k..=k], &segments, region, s, &mut tel, &mut stats)?;
        tel.frames += 1;
        tel.time("write", || -> Result<()> {
            if let Some(img) = imgs.first() {
                if let Some(p) = &s.output {
                    let dest = frame_path(p, i)?;
                    write_png_of(
                        outputs.tmp("-o"),
                        &dest,
                        img,
                        s,
                        line_scale,
                        scene.color_tf(),
                        &field,
                        vol.options.scaling,
                    )?;
                    let mut rec = crate::output::metadata::record(
                        &s.metadata,
                        &s.data.dataset,
                        &field,
                        comm.size(),
                        rayon::current_num_threads(),
                        &[],
                        std::slice::from_ref(&dest),
                    );
                    rec["frame"] = serde_json::json!(i);
                    crate::output::metadata::emit(&rec, &[outputs.tmp("-o")], None)?;
                }
                if let Some(p) = &s.raw {
                    output::write_rgba_npy_file(outputs.tmp("--raw"), &frame_path(p, i)?, img)?;
                }
            }
            outputs.commit(comm)
        })?;
        progress.done(k as u64 + 1);
        incomplete(k + 1);
        if let Some(img) = imgs.first() {
            warn_if_empty(&format!("frame {i}"), &img.data, 4);
        }
        if first.is_none() {
            first = imgs.into_iter().next();
        }
    }
    world.barrier()?;
    if let (Some(mp4), Some(pattern), 0) = (&mp4, &s.output, me) {
        make_mp4(pattern, mp4, m.fps, &inputs, m.mp4_timeout.unwrap_or_else(|| ffmpeg_limit(total)))?;
    }
    crate::output::plan::temps::set_incomplete(None);
    tel.bytes_sent = stats.bytes_sent;
    tel.bytes_read = ds.source.bytes_read();
    tel.os_bytes_read = crate::telemetry::os_bytes_read();
    tel.phases.push(("total", t_all.elapsed().as_secs_f64()));
    Ok(RenderOutcome { image: first, telemetry: tel, tf: scene.color_tf().cloned() })
}

/// Encode the PNG frames matching `pattern` into `mp4` with ffmpeg (H.264,
/// yuv420p, even sides), through a temporary file renamed into place; or,
/// without ffmpeg on the PATH, print the command.
fn make_mp4(pattern: &Path, mp4: &Path, fps: f64, inputs: &[PathBuf], limit: std::time::Duration) -> Result<()> {
    let plan = crate::output::plan::OutputPlan::new(&[("--mp4", mp4, Kind::Mp4)], inputs, std::process::id() as u64)?;
    let tmp = plan.tmp("--mp4").expect("planned").to_path_buf();
    let args: Vec<String> = vec![
        "-y".into(),
        "-loglevel".into(),
        "error".into(),
        "-framerate".into(),
        format!("{fps}"),
        "-i".into(),
        pattern.display().to_string(),
        "-vf".into(),
        "pad=ceil(iw/2)*2:ceil(ih/2)*2".into(),
        "-c:v".into(),
        "libx264".into(),
        "-pix_fmt".into(),
        "yuv420p".into(),
        "-f".into(),
        "mp4".into(),
    ];
    let found = std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).any(|d| d.join("ffmpeg").is_file()))
        .unwrap_or(false);
    if !found {
        plan.discard();
        eprintln!(
            "ffmpeg is not on the PATH; to make the MP4: ffmpeg {} {}",
            args.iter()
                .map(|a| if a.contains(['(', '*', ' ']) { format!("'{a}'") } else { a.clone() })
                .collect::<Vec<_>>()
                .join(" "),
            mp4.display()
        );
        return Ok(());
    }
    crate::output::plan::temps::register(&tmp);
    // ffmpeg gets a time limit: a stuck encoder must not hold the job.
    let st =
        std::process::Command::new("ffmpeg").args(&args).arg(&tmp).stdin(std::process::Stdio::null()).spawn().and_then(
            |mut child| {
                let t = std::time::Instant::now();
                loop {
                    if let Some(st) = child.try_wait()? {
                        return Ok(st);
                    }
                    if t.elapsed() > limit {
                        let _ = child.kill();
                        let _ = child.wait();
                        return Err(std::io::Error::other(format!(
                            "ffmpeg was still encoding after {} s and was stopped",
                            limit.as_secs()
                        )));
                    }
                    std::thread::sleep(std::time::Duration::from_millis(50));
                }
            },
        );
    match st {
        Ok(s) if s.success() => {
            plan.commit()?;
            if !crate::progress::quiet() {
                eprintln!("wrote {}", mp4.display());
            }
            Ok(())
        }
        Ok(s) => {
            plan.discard();
            Err(Error::invalid(format!("ffmpeg failed ({s}) making {}", mp4.display())))
        }
        Err(e) => {
            plan.discard();
            Err(Error::invalid(format!("cannot run ffmpeg: {e}")))
        }
    }
}
