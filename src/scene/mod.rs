//! The prepared scene: a dataset decomposed over the ranks, with this
//! rank's bricks built once for each field (and scaling) asked for.
//!
//! [`Scene::prepare`] is the only stage that reads field data. Every
//! camera, lens, transfer function, bound, light, annotation and opacity
//! mode then renders from the same scene ([`Scene::render`],
//! [`Scene::project`]) with no read and no rebuild. Only a field the scene
//! does not hold yet, or one of its fields in the other scaling (log10 or
//! linear), builds again, and then only that field's bricks
//! ([`Scene::add_fields`]).
//!
//! ```no_run
//! use brickcast::comm::SingleComm;
//! use brickcast::scene::{FrameOptions, PrepareOptions, Scene};
//! use brickcast::transfer::TransferFunction;
//! use std::sync::Arc;
//! let ds = Arc::new(brickcast::Dataset::open("demo").unwrap());
//! let comm = SingleComm;
//! let scene = Scene::prepare(ds.clone(), &["density"], &comm, PrepareOptions::default()).unwrap();
//! let cam = brickcast::settings::CameraSettings::default().resolve(&ds.hierarchy).unwrap();
//! let frame = scene.render(&cam, &TransferFunction::default(), &FrameOptions::default()).unwrap();
//! assert!(frame.rgba().is_some()); // rank 0 holds the image
//! ```

mod read;
mod shading;

pub use crate::frame::{Frame, FrameOptions, FramePixels, ProjectRequest};
pub(crate) use read::check_io;
pub use shading::Resolved;

use crate::amr::{Dataset, Hierarchy};
use crate::comm::{Comm, ReduceOp};
use crate::decompose::Decomposition;
use crate::error::{Error, Result};
use crate::fault;
use crate::kdtree::KdTree;
use crate::settings::IoMode;
use crate::telemetry::Telemetry;
use crate::tfhelper::Histogram;
use crate::volume::{Contents, Scaling, Volume, VolumeOptions};
use std::sync::Arc;

/// The values a field's bricks hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Values {
    /// Vertex values, scaled: what renders and trilinear projections sample.
    #[default]
    Vertices,
    /// Cell values, unscaled: what exact projections and histograms take.
    Cells,
}

/// A field a scene must hold: its name (or alias), its scaling (`None`:
/// log10 when the field is positive over two decades or more, see
/// [`Extrema::default_scaling`]) and the values its bricks hold.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldRequest {
    pub name: String,
    pub scaling: Option<Scaling>,
    pub values: Values,
    /// Also make the volume-weighted histogram of the cells (`--tf-plot`).
    pub histogram: Option<HistogramRequest>,
}

impl FieldRequest {
    /// `name`'s vertex values in its default scaling.
    pub fn new(name: &str) -> FieldRequest {
        FieldRequest { name: name.to_string(), scaling: None, values: Values::Vertices, histogram: None }
    }
    pub fn scaled(name: &str, scaling: Scaling) -> FieldRequest {
        FieldRequest { scaling: Some(scaling), ..FieldRequest::new(name) }
    }
    pub fn cells(name: &str) -> FieldRequest {
        FieldRequest { scaling: Some(Scaling::Linear), values: Values::Cells, ..FieldRequest::new(name) }
    }
}

impl From<&str> for FieldRequest {
    fn from(name: &str) -> FieldRequest {
        FieldRequest::new(name)
    }
}

impl From<&String> for FieldRequest {
    fn from(name: &String) -> FieldRequest {
        FieldRequest::new(name)
    }
}

/// A histogram of a field's cells over `bounds` (`None`: the field's range
/// in its scaling), summed over the ranks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HistogramRequest {
    pub bounds: Option<(f64, f64)>,
    pub bins: usize,
}

/// A field's extrema over every rank's cells (the finest data, each cell
/// once), and how many cells hold NaN or an infinity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Extrema {
    pub min: f64,
    pub max: f64,
    /// The smallest positive value (`inf` when there is none).
    pub min_positive: f64,
    pub nonfinite: u64,
}

impl Extrema {
    /// log10 when the field is positive and spans two decades or more.
    pub fn default_scaling(&self) -> Scaling {
        if self.min > 0.0 && self.max / self.min >= 100.0 {
            Scaling::Log10
        } else {
            Scaling::Linear
        }
    }

    /// The range of the field's values in `scaling` (log10: from the
    /// smallest positive value).
    pub fn range(&self, scaling: Scaling) -> (f64, f64) {
        match scaling {
            Scaling::Log10 => (self.min_positive.log10(), self.max.log10()),
            Scaling::Linear => (self.min, self.max),
        }
    }
}

/// How a scene is decomposed and built.
#[derive(Clone)]
pub struct PrepareOptions {
    /// Vertex values from ghost zones (seamless bricks); `false` is yt's
    /// `no_ghost=True`.
    pub ghost_zones: bool,
    /// Largest brick side, cells.
    pub brick_size: i64,
    /// Independent or collective (MPI-IO) reads.
    pub io: IoMode,
    /// What the memory check calls this run ("this render").
    pub purpose: String,
    /// The image's bytes on a rank at P ranks, for the memory check
    /// (`None`: no image counted).
    pub image_bytes: Option<Arc<dyn Fn(usize) -> u64 + Send + Sync>>,
}

impl Default for PrepareOptions {
    fn default() -> Self {
        PrepareOptions {
            ghost_zones: true,
            brick_size: crate::budget::BRICK_SIZE,
            io: IoMode::Independent,
            purpose: "this scene".to_string(),
            image_bytes: None,
        }
    }
}

impl std::fmt::Debug for PrepareOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PrepareOptions")
            .field("ghost_zones", &self.ghost_zones)
            .field("brick_size", &self.brick_size)
            .field("io", &self.io)
            .field("purpose", &self.purpose)
            .finish_non_exhaustive()
    }
}

impl From<&crate::settings::DataSettings> for PrepareOptions {
    fn from(d: &crate::settings::DataSettings) -> Self {
        PrepareOptions { ghost_zones: d.ghost_zones, brick_size: d.brick_size, io: d.io, ..Default::default() }
    }
}

/// One field's bricks on this rank.
pub struct Bricks {
    /// The field's name in the hierarchy (aliases resolved).
    pub name: String,
    pub scaling: Scaling,
    pub values: Values,
    pub volume: Volume,
    /// The histogram asked for with [`FieldRequest::histogram`].
    pub histogram: Option<Histogram>,
}

/// A dataset decomposed over the ranks of a communicator, with this rank's
/// bricks of each prepared field: built once, rendered any number of times.
pub struct Scene<'c> {
    comm: &'c dyn Comm,
    ds: Arc<Dataset>,
    options: PrepareOptions,
    dec: Decomposition,
    /// This rank's bricks (their geometry; every field's volume has a copy).
    tree: KdTree,
    bricks: Vec<Bricks>,
    extrema: Vec<(String, Extrema)>,
    /// Each field's histogram of vertex-brick cell means ([`Scene::bulk_range`])
    /// once made, by scaling, log10 or not, and bounds.
    #[allow(clippy::type_complexity)]
    bulk: std::sync::Mutex<Vec<(String, Scaling, bool, (f64, f64), Histogram)>>,
    /// The preparation's phases (read+build), builds and bytes read.
    telemetry: Telemetry,
}

impl<'c> Scene<'c> {
    /// Decompose `ds` over the ranks of `comm` (checking this rank's memory
    /// first), read this rank's subtree and build its bricks of `fields`:
    /// each field is read once, whatever the scalings asked of it.
    /// Collective: every rank of `comm` calls it with the same arguments.
    pub fn prepare<F: Into<FieldRequest> + Clone>(
        ds: Arc<Dataset>,
        fields: &[F],
        comm: &'c dyn Comm,
        options: PrepareOptions,
    ) -> Result<Scene<'c>> {
        Self::prepare_checked(ds, fields, comm, options, &|_| Ok(()))
    }

    /// [`Scene::prepare`], calling `check` with the decomposition before
    /// anything is read (the CLI checks its cameras' compositing orders).
    pub fn prepare_checked<F: Into<FieldRequest> + Clone>(
        ds: Arc<Dataset>,
        fields: &[F],
        comm: &'c dyn Comm,
        options: PrepareOptions,
        check: &dyn Fn(&Decomposition) -> Result<()>,
    ) -> Result<Scene<'c>> {
        let fields: Vec<FieldRequest> = fields.iter().cloned().map(Into::into).collect();
        if fields.is_empty() {
            return Err(Error::invalid("a scene needs at least one field"));
        }
        if !(1..=crate::budget::MAX_BRICK_SIZE).contains(&options.brick_size) {
            return Err(Error::invalid(format!(
                "brick size {}: must be from 1 to {} cells",
                options.brick_size,
                crate::budget::MAX_BRICK_SIZE
            )));
        }
        for f in &fields {
            ds.hierarchy.resolve_field(&f.name)?;
        }
        read::check_io(&ds, comm, options.io, &ds.hierarchy.resolve_field(&fields[0].name)?, &ds.hierarchy.name)?;
        let per_cell = crate::budget::VOLUME_BYTES_PER_CELL * fields.len() as u64;
        let no_image = |_: usize| 0u64;
        let image: &dyn Fn(usize) -> u64 = match &options.image_bytes {
            Some(f) => f.as_ref(),
            None => &no_image,
        };
        let dec = read::decompose_within_budget(&ds, comm, &options.purpose, per_cell, image)?;
        check(&dec)?;
        let tree = KdTree::build(&ds.hierarchy, dec.boxes[comm.rank()], options.brick_size);
        let mut scene = Scene {
            comm,
            ds,
            options,
            dec,
            tree,
            bricks: Vec::new(),
            extrema: Vec::new(),
            bulk: Default::default(),
            telemetry: Telemetry::default(),
        };
        scene.build(&fields)?;
        Ok(scene)
    }

    /// Build the bricks of the `fields` this scene does not hold yet (a new
    /// field, or a field in its other scaling); the others are left as they
    /// are. Collective, like [`Scene::prepare`].
    pub fn add_fields<F: Into<FieldRequest> + Clone>(&mut self, fields: &[F]) -> Result<()> {
        let fields: Vec<FieldRequest> = fields.iter().cloned().map(Into::into).collect();
        let missing: Vec<FieldRequest> = fields.into_iter().filter(|f| self.find_request(f).is_none()).collect();
        if missing.is_empty() {
            return Ok(());
        }
        let h = &self.ds.hierarchy;
        let cells = crate::budget::cells_in_region(h, &self.dec.boxes[self.comm.rank()]);
        let held = self.bricks.len() as u64 + missing.len() as u64;
        crate::budget::check(
            &self.options.purpose,
            cells.saturating_mul(held * crate::budget::VOLUME_BYTES_PER_CELL),
            &|_| 0,
            self.comm.size(),
        )?;
        self.build(&missing)
    }

    /// The fields a transfer function takes, in its scalings, built if
    /// missing ([`Scene::add_fields`]).
    pub fn add_fields_for(&mut self, tf: &crate::transfer::TransferFunction) -> Result<()> {
        let reqs = self.requests_for(tf)?;
        self.add_fields(&reqs)
    }

    /// The requests of a transfer function's fields on this scene.
    pub(crate) fn requests_for(&self, tf: &crate::transfer::TransferFunction) -> Result<Vec<FieldRequest>> {
        let first = self.bricks.first().map(|b| b.name.clone()).unwrap_or_default();
        Ok(tf
            .fields(&first)
            .into_iter()
            .map(|(name, scaling)| {
                let scaling = scaling.or_else(|| self.extrema_of(&name).map(|e| e.default_scaling()));
                FieldRequest { name, scaling, values: Values::Vertices, histogram: None }
            })
            .collect())
    }

    fn find_request(&self, f: &FieldRequest) -> Option<&Bricks> {
        let name = self.ds.hierarchy.resolve_field(&f.name).ok()?;
        let scaling = match f.scaling {
            Some(s) => s,
            None => self.extrema_of(&name)?.default_scaling(),
        };
        if f.histogram.is_some() {
            return None;
        }
        self.bricks.iter().find(|b| b.name == name && b.scaling == scaling && b.values == f.values)
    }

    /// Read and build `reqs`, each distinct field once (its cells are read
    /// into one cache that every scaling of it is built from).
    fn build(&mut self, reqs: &[FieldRequest]) -> Result<()> {
        let me = self.comm.rank();
        let h = &self.ds.hierarchy;
        let names: Vec<String> = reqs.iter().map(|r| h.resolve_field(&r.name)).collect::<Result<_>>()?;
        let mut distinct: Vec<&String> = Vec::new();
        for n in &names {
            if !distinct.contains(&n) {
                distinct.push(n);
            }
        }
        fault::enter("read", me)?;
        let mut tel = std::mem::take(&mut self.telemetry);
        let comm = self.comm;
        let ds = self.ds.clone();
        let opts = self.options.clone();
        for name in distinct {
            let mine: Vec<&FieldRequest> =
                reqs.iter().zip(&names).filter(|(_, n)| *n == name).map(|(r, _)| r).collect();
            let cache = tel.time("read+build", || {
                read::field_cache(comm, &ds, opts.io, opts.brick_size, &self.dec, name, &self.tree)
            })?;
            let known = self.extrema_of(name).is_some();
            // The extrema decide default scalings and histogram bounds: when
            // they are needed first, a probe of the cells' statistics comes
            // before the bricks.
            let need_probe = !known && mine.iter().any(|r| r.scaling.is_none() || r.histogram.is_some());
            let want_cells = mine.iter().any(|r| r.histogram.is_some());
            let mut probe = None;
            if need_probe || want_cells {
                let p = tel.time("read+build", || {
                    let o = VolumeOptions {
                        field: name.clone(),
                        scaling: Scaling::Linear,
                        ghost_zones: opts.ghost_zones,
                        contents: Contents { vertices: false, cells: want_cells, stats: true },
                    };
                    Volume::build_with_cache(&cache, self.tree.clone(), o)
                })?;
                if !known {
                    let e = reduce_extrema(comm, &p)?;
                    self.extrema.push((name.clone(), e));
                }
                probe = Some(p);
            }
            fault::enter("build", me)?;
            let n = mine.len();
            for (k, r) in mine.into_iter().enumerate() {
                let stats = self.extrema_of(name).is_none();
                let scaling = match r.scaling {
                    Some(s) => s,
                    None => self.extrema_of(name).expect("probed").default_scaling(),
                };
                let histogram = match (&r.histogram, &probe) {
                    (Some(hr), Some(p)) => {
                        let e = *self.extrema_of(name).expect("probed");
                        let b = hr.bounds.unwrap_or_else(|| e.range(scaling));
                        if b.1 > b.0 && b.0.is_finite() && b.1.is_finite() {
                            let mut hg = crate::tfhelper::histogram(
                                p,
                                scaling,
                                b.0,
                                b.1,
                                hr.bins,
                                crate::tfhelper::Weight::Volume,
                            );
                            let mut v = hg.to_vec();
                            comm.allreduce(&mut v, ReduceOp::Sum)?;
                            hg.set_from_vec(&v);
                            Some(hg)
                        } else {
                            None
                        }
                    }
                    _ => None,
                };
                let contents = match r.values {
                    Values::Vertices => Contents { vertices: true, cells: false, stats },
                    Values::Cells => Contents { vertices: false, cells: true, stats },
                };
                let o = VolumeOptions { field: name.clone(), scaling, ghost_zones: opts.ghost_zones, contents };
                // The last build from the cache releases it stage by stage.
                let last = k + 1 == n;
                let vol = tel.time("read+build", || {
                    if last {
                        Volume::build_releasing(&cache, self.tree.clone(), o)
                    } else {
                        Volume::build_with_cache(&cache, self.tree.clone(), o)
                    }
                })?;
                if stats {
                    let e = reduce_extrema(comm, &vol)?;
                    self.extrema.push((name.clone(), e));
                }
                self.bricks.retain(|b| !(b.name == *name && b.scaling == scaling && b.values == r.values));
                self.bricks.push(Bricks { name: name.clone(), scaling, values: r.values, volume: vol, histogram });
            }
        }
        tel.builds += 1;
        tel.bricks = self.tree.bricks.len();
        tel.cells = self.tree.num_cells();
        tel.bytes_read = self.ds.source.bytes_read();
        self.telemetry = tel;
        Ok(())
    }

    /// The communicator the scene is decomposed over.
    pub fn comm(&self) -> &'c dyn Comm {
        self.comm
    }

    pub fn dataset(&self) -> &Arc<Dataset> {
        &self.ds
    }

    pub fn hierarchy(&self) -> &Hierarchy {
        &self.ds.hierarchy
    }

    pub fn decomposition(&self) -> &Decomposition {
        &self.dec
    }

    /// This rank's kd-tree of bricks.
    pub fn tree(&self) -> &KdTree {
        &self.tree
    }

    pub fn options(&self) -> &PrepareOptions {
        &self.options
    }

    /// Every field's bricks on this rank.
    pub fn bricks(&self) -> &[Bricks] {
        &self.bricks
    }

    /// The bricks of `field` (name or alias) in `scaling` holding `values`.
    pub fn bricks_of(&self, field: &str, scaling: Scaling, values: Values) -> Result<&Bricks> {
        let name = self.ds.hierarchy.resolve_field(field)?;
        self.bricks.iter().find(|b| b.name == name && b.scaling == scaling && b.values == values).ok_or_else(|| {
            Error::invalid(format!(
                "the scene holds no {} {} bricks of field '{name}': add them with Scene::add_fields",
                match scaling {
                    Scaling::Log10 => "log10",
                    Scaling::Linear => "linear",
                },
                match values {
                    Values::Vertices => "vertex",
                    Values::Cells => "cell",
                }
            ))
        })
    }

    /// The extrema of `field` over every rank (known once it is prepared).
    pub fn extrema(&self, field: &str) -> Result<Extrema> {
        let name = self.ds.hierarchy.resolve_field(field)?;
        self.extrema_of(&name)
            .copied()
            .ok_or_else(|| Error::invalid(format!("field '{name}' is not prepared in this scene")))
    }

    fn extrema_of(&self, resolved: &str) -> Option<&Extrema> {
        self.extrema.iter().find(|(n, _)| n == resolved).map(|(_, e)| e)
    }

    /// The bulk of `field`'s finest data in `scaling`: the range from its
    /// 0.1 % to its 99.9 % volume quantile (the range `brickcast tf`
    /// reports), from a histogram of 4096 bins over `bounds` of the vertex
    /// bricks' cell means, each counted by the finest cells it covers. The
    /// default layers lie in it. Exact whole-number sums over the ranks: the
    /// same for any P. Collective (the first time for a field, scaling and
    /// bounds): every rank calls it alike.
    pub fn bulk_range(&self, field: &str, scaling: Scaling, bounds: (f64, f64)) -> Result<(f64, f64)> {
        Ok(bulk_of(&self.vertex_histogram(field, scaling, false, bounds)?, bounds))
    }

    /// [`Scene::bulk_range`] if it was found already (not collective).
    pub fn known_bulk(&self, field: &str, scaling: Scaling, bounds: (f64, f64)) -> Option<(f64, f64)> {
        let name = self.ds.hierarchy.resolve_field(field).ok()?;
        Some(bulk_of(&self.cached_histogram(&name, scaling, false, bounds)?, bounds))
    }

    /// The volume-weighted median of `field`'s positive finest data (from
    /// a histogram of its log10, as [`Scene::bulk_range`]; `None` when it
    /// has no positive value): the typical value of a field that spans
    /// decades. Collective, as `bulk_range`.
    pub fn typical_positive(&self, field: &str) -> Result<Option<f64>> {
        let ext = self.extrema(field)?;
        let (lo, hi) = ext.range(Scaling::Log10);
        if !(lo.is_finite() && hi.is_finite()) {
            return Ok(None);
        }
        let bounds = if hi > lo { (lo, hi) } else { (lo - 0.5, hi + 0.5) };
        let h = self.vertex_histogram(field, Scaling::Linear, true, bounds)?;
        Ok((h.bins.iter().sum::<f64>() > 0.0).then(|| 10f64.powf(h.quantile(0.5))))
    }

    /// The histogram of [`crate::tfhelper::vertex_histogram`] summed over
    /// the ranks, once per field, scaling, log and bounds.
    fn vertex_histogram(&self, field: &str, scaling: Scaling, log: bool, bounds: (f64, f64)) -> Result<Histogram> {
        let name = self.ds.hierarchy.resolve_field(field)?;
        if let Some(h) = self.cached_histogram(&name, scaling, log, bounds) {
            return Ok(h);
        }
        let vol = &self.bricks_of(&name, scaling, Values::Vertices)?.volume;
        let mut h = crate::tfhelper::vertex_histogram(vol, bounds.0, bounds.1, BULK_BINS, log);
        let mut v = h.to_vec();
        self.comm.allreduce(&mut v, ReduceOp::Sum)?;
        h.set_from_vec(&v);
        self.bulk.lock().unwrap_or_else(|e| e.into_inner()).push((name, scaling, log, bounds, h.clone()));
        Ok(h)
    }

    /// The histogram [`Scene::vertex_histogram`] made already, if any.
    fn cached_histogram(&self, name: &str, scaling: Scaling, log: bool, bounds: (f64, f64)) -> Option<Histogram> {
        let cache = self.bulk.lock().unwrap_or_else(|e| e.into_inner());
        cache.iter().find(|c| c.0 == name && c.1 == scaling && c.2 == log && c.3 == bounds).map(|c| c.4.clone())
    }

    /// What preparing the scene took: its phases, builds and bytes read.
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }
}

/// Bins of the histogram [`Scene::bulk_range`] takes its quantiles from.
const BULK_BINS: usize = 4096;

/// The 0.1 % and 99.9 % quantiles of `h` (`bounds` when it is empty).
fn bulk_of(h: &Histogram, bounds: (f64, f64)) -> (f64, f64) {
    if h.bins.iter().sum::<f64>() > 0.0 {
        (h.quantile(0.001), h.quantile(0.999))
    } else {
        bounds
    }
}

/// The extrema of a volume's cells over every rank of `comm`.
fn reduce_extrema(comm: &dyn Comm, v: &Volume) -> Result<Extrema> {
    let (lo, hi, pos) = v.extrema();
    let mut ext = [lo, -hi, pos, v.nonfinite() as f64];
    comm.allreduce(&mut ext[..3], ReduceOp::Min)?;
    comm.allreduce(&mut ext[3..], ReduceOp::Sum)?;
    Ok(Extrema { min: ext[0], max: -ext[1], min_positive: ext[2], nonfinite: ext[3] as u64 })
}
