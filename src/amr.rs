//! The AMR hierarchy: levels of rectangular grid patches on a global integer
//! lattice, and the lazy field source behind them.
//!
//! Invariants:
//! * Every grid's edges lie on its level's cell planes. Positions are kept as
//!   integers on each level's lattice (`start`, `dims`), so no kd-tree split or
//!   cell plane is ever computed from accumulated floating-point sums.
//! * Reading the hierarchy never reads field data. Field data comes from a
//!   [`FieldSource`], one box of one grid at a time (an HDF5 hyperslab for the
//!   file frontends), and every byte read is counted.
//!
//! This module knows nothing of rays, images or MPI.

use crate::error::{Error, Result};
use glam::DVec3;
use rustc_hash::FxHashMap as HashMap;
use std::sync::atomic::{AtomicU64, Ordering};

/// Integer box `[lo, hi)` on some lattice, (x, y, z) order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct IBox {
    pub lo: [i64; 3],
    pub hi: [i64; 3],
}

impl IBox {
    pub fn new(lo: [i64; 3], hi: [i64; 3]) -> Self {
        IBox { lo, hi }
    }
    pub fn is_empty(&self) -> bool {
        (0..3).any(|a| self.hi[a] <= self.lo[a])
    }
    pub fn extent(&self, axis: usize) -> i64 {
        self.hi[axis] - self.lo[axis]
    }
    pub fn volume(&self) -> i64 {
        if self.is_empty() {
            0
        } else {
            self.extent(0) * self.extent(1) * self.extent(2)
        }
    }
    pub fn intersect(&self, o: &IBox) -> IBox {
        let mut r = *self;
        for a in 0..3 {
            r.lo[a] = r.lo[a].max(o.lo[a]);
            r.hi[a] = r.hi[a].min(o.hi[a]);
        }
        r
    }
    pub fn intersects(&self, o: &IBox) -> bool {
        !self.intersect(o).is_empty()
    }
    pub fn contains_box(&self, o: &IBox) -> bool {
        (0..3).all(|a| self.lo[a] <= o.lo[a] && o.hi[a] <= self.hi[a])
    }
    pub fn contains(&self, p: [i64; 3]) -> bool {
        (0..3).all(|a| self.lo[a] <= p[a] && p[a] < self.hi[a])
    }
    /// This box grown by `n` cells on every side.
    pub fn grown(&self, n: i64) -> IBox {
        IBox { lo: self.lo.map(|v| v - n), hi: self.hi.map(|v| v + n) }
    }
    /// The smallest box holding this one and `o`.
    pub fn hull(&self, o: &IBox) -> IBox {
        IBox { lo: [0, 1, 2].map(|a| self.lo[a].min(o.lo[a])), hi: [0, 1, 2].map(|a| self.hi[a].max(o.hi[a])) }
    }
    /// This box in coordinates relative to `origin.lo` (e.g. grid-local cells).
    pub fn local_to(&self, origin: &IBox) -> IBox {
        IBox { lo: [0, 1, 2].map(|a| self.lo[a] - origin.lo[a]), hi: [0, 1, 2].map(|a| self.hi[a] - origin.lo[a]) }
    }

    /// Scale every coordinate by `f` (to a finer lattice).
    pub fn scaled(&self, f: i64) -> IBox {
        IBox { lo: self.lo.map(|v| v * f), hi: self.hi.map(|v| v * f) }
    }
    /// Coarsen by `f`: the smallest coarse box that contains this one.
    pub fn coarsened(&self, f: i64) -> IBox {
        IBox { lo: self.lo.map(|v| v.div_euclid(f)), hi: self.hi.map(|v| (v + f - 1).div_euclid(f)) }
    }
}

/// One grid patch (Enzo grid, Athena++ MeshBlock, FLASH block, Chombo box).
#[derive(Clone, Debug)]
pub struct GridMeta {
    /// Index in [`Hierarchy::grids`].
    pub id: usize,
    /// The grid's index in the hierarchy as its frontend opened it, by which
    /// the [`FieldSource`] finds its data in the file. [`Hierarchy::truncate_levels`]
    /// renumbers `id` but never `key`.
    pub key: usize,
    /// The name the file gives it (for error messages).
    pub name: String,
    pub level: u32,
    /// Cell box on the level's lattice.
    pub cells: IBox,
    pub left_edge: DVec3,
    pub right_edge: DVec3,
}

impl GridMeta {
    pub fn dims(&self) -> [usize; 3] {
        [0, 1, 2].map(|a| self.cells.extent(a) as usize)
    }
    pub fn num_cells(&self) -> u64 {
        self.cells.volume() as u64
    }
}

/// The AMR hierarchy: domain, levels and grids; no field data.
#[derive(Clone, Debug)]
pub struct Hierarchy {
    /// Human-readable dataset name (path or `demo`).
    pub name: String,
    pub domain_left: DVec3,
    pub domain_right: DVec3,
    /// Cells of level 0 across the domain.
    pub root_dims: [i64; 3],
    /// `ratios[l]` is the refinement ratio between level l and l+1.
    pub ratios: Vec<i64>,
    pub grids: Vec<GridMeta>,
    pub fields: Vec<String>,
    /// Notes the frontend wants `info` to show (units, code version...).
    pub notes: Vec<(String, String)>,
    /// A region the dataset suggests viewing by default (centre, width),
    /// e.g. the demo's galaxy; otherwise the default view takes in the
    /// whole domain.
    pub focus: Option<(DVec3, f64)>,
    index: Vec<LevelIndex>,
}

/// At most this many (bin, grid) entries per grid in a level's index.
pub const INDEX_ENTRIES_PER_GRID: u64 = 16;

/// Cells of one grid beyond which it is refused as damaged (2^40: 8 TB of
/// doubles, far beyond any code's patch).
pub const MAX_GRID_CELLS: u64 = 1 << 40;

/// Bins of grids per level, for point location in O(grids per bin).
#[derive(Clone, Debug, Default)]
struct LevelIndex {
    bin: i64,
    bins: HashMap<[i64; 3], Vec<usize>>,
}

impl Hierarchy {
    /// Build a hierarchy from grids given by float edges; each grid's cell box
    /// is placed on its level's lattice and checked to lie on cell planes.
    pub fn new(
        name: impl Into<String>,
        domain_left: DVec3,
        domain_right: DVec3,
        root_dims: [i64; 3],
        ratios: Vec<i64>,
        grids: Vec<(String, u32, DVec3, DVec3, [usize; 3])>,
        fields: Vec<String>,
    ) -> Result<Self> {
        let name = name.into();
        // `cmpgt` is false for NaN edges, so they are refused too.
        if root_dims.iter().any(|&n| n < 1) || !domain_right.cmpgt(domain_left).all() {
            return Err(Error::Format { path: name.clone().into(), message: "empty or inverted domain".into() });
        }
        let max_level = grids.iter().map(|g| g.1).max().unwrap_or(0);
        let mut ratios = ratios;
        if ratios.is_empty() {
            ratios.push(2);
        }
        extend_ratios(&mut ratios, max_level);
        if ratios.iter().any(|&r| r < 1) {
            return Err(Error::Format { path: name.clone().into(), message: "refinement ratio < 1".into() });
        }
        if let Some(m) = lattice_overflow(root_dims, &ratios, max_level) {
            let deepest = grids.iter().find(|g| g.1 == max_level).map_or_else(String::new, |g| g.0.clone());
            return Err(Error::Grid { path: name.clone().into(), grid: deepest, message: m });
        }
        let mut h = Hierarchy {
            name: name.clone(),
            domain_left,
            domain_right,
            root_dims,
            ratios,
            grids: Vec::with_capacity(grids.len()),
            fields,
            notes: Vec::new(),
            focus: None,
            index: Vec::new(),
        };
        for (id, (gname, level, le, re, dims)) in grids.into_iter().enumerate() {
            let cells = dims.iter().fold(1u64, |n, &d| n.saturating_mul(d as u64));
            if cells > MAX_GRID_CELLS {
                return Err(Error::Grid {
                    path: name.clone().into(),
                    grid: gname,
                    message: format!(
                        "dimensions {dims:?} make {cells} cells, above the {MAX_GRID_CELLS} a grid can plausibly hold (damaged file?)"
                    ),
                });
            }
            let dx = h.cell_width(level);
            let mut lo = [0i64; 3];
            let mut hi = [0i64; 3];
            for a in 0..3 {
                let fl = (le[a] - domain_left[a]) / dx[a];
                let fr = (re[a] - domain_left[a]) / dx[a];
                lo[a] = fl.round() as i64;
                hi[a] = fr.round() as i64;
                let tol = 1e-6 * fr.abs().max(1.0);
                if (fl - lo[a] as f64).abs() > tol || (fr - hi[a] as f64).abs() > tol {
                    return Err(Error::Grid {
                        path: name.clone().into(),
                        grid: gname,
                        message: format!(
                            "edges {:?}..{:?} do not lie on the cell planes of level {level} (cell width {:?})",
                            le.to_array(),
                            re.to_array(),
                            dx.to_array()
                        ),
                    });
                }
                if hi[a] - lo[a] != dims[a] as i64 {
                    return Err(Error::Grid {
                        path: name.clone().into(),
                        grid: gname,
                        message: format!(
                            "dimensions {dims:?} do not match its edges {:?}..{:?} at level {level}",
                            le.to_array(),
                            re.to_array()
                        ),
                    });
                }
            }
            if !h.domain_cells(level).contains_box(&IBox { lo, hi }) {
                return Err(Error::Grid {
                    path: name.clone().into(),
                    grid: gname,
                    message: format!(
                        "edges {:?}..{:?} lie outside the domain {:?}..{:?}",
                        le.to_array(),
                        re.to_array(),
                        domain_left.to_array(),
                        domain_right.to_array()
                    ),
                });
            }
            h.grids.push(GridMeta {
                id,
                key: id,
                name: gname,
                level,
                cells: IBox { lo, hi },
                left_edge: le,
                right_edge: re,
            });
        }
        h.build_index();
        Ok(h)
    }

    /// Build a hierarchy from grids given as cell boxes on their level's
    /// lattice (exact, for codes that record integer positions).
    pub fn from_cells(
        name: impl Into<String>,
        domain_left: DVec3,
        domain_right: DVec3,
        root_dims: [i64; 3],
        ratios: Vec<i64>,
        grids: Vec<(String, u32, IBox)>,
        fields: Vec<String>,
    ) -> Result<Self> {
        let mut h = Hierarchy::new(name, domain_left, domain_right, root_dims, ratios, Vec::new(), fields)?;
        let max_level = grids.iter().map(|g| g.1).max().unwrap_or(0);
        extend_ratios(&mut h.ratios, max_level);
        if let Some(m) = lattice_overflow(root_dims, &h.ratios, max_level) {
            let deepest = grids.iter().find(|g| g.1 == max_level).map_or_else(String::new, |g| g.0.clone());
            return Err(Error::Grid { path: h.name.clone().into(), grid: deepest, message: m });
        }
        for (id, (gname, level, cells)) in grids.into_iter().enumerate() {
            let dx = h.cell_width(level);
            let f = |v: [i64; 3]| h.domain_left + DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64) * dx;
            if cells.is_empty() || !h.domain_cells(level).contains_box(&cells) {
                return Err(Error::Grid {
                    path: h.name.clone().into(),
                    grid: gname,
                    message: format!(
                        "cells {:?}..{:?} of level {level} are empty or outside the domain {:?}",
                        cells.lo,
                        cells.hi,
                        h.domain_cells(level).hi
                    ),
                });
            }
            if cells.volume() as u64 > MAX_GRID_CELLS {
                return Err(Error::Grid {
                    path: h.name.clone().into(),
                    grid: gname,
                    message: format!(
                        "cells {:?}..{:?} are {} cells, above the {MAX_GRID_CELLS} a grid can plausibly hold (damaged file?)",
                        cells.lo,
                        cells.hi,
                        cells.volume()
                    ),
                });
            }
            let (le, re) = (f(cells.lo), f(cells.hi));
            h.grids.push(GridMeta { id, key: id, name: gname, level, cells, left_edge: le, right_edge: re });
        }
        h.build_index();
        Ok(h)
    }

    /// Bin the grids of each level for point location. The bin edge starts
    /// at the level's mean grid edge and doubles until the bins the grids
    /// cover number at most [`INDEX_ENTRIES_PER_GRID`] per grid: one grid
    /// much larger than the others (a damaged size, or a root grid among
    /// small patches) would otherwise cover billions of small bins.
    fn build_index(&mut self) {
        let levels = self.max_level() as usize + 1;
        self.index = (0..levels).map(|_| LevelIndex::default()).collect();
        for l in 0..levels {
            let gs: Vec<&GridMeta> = self.grids.iter().filter(|g| g.level as usize == l).collect();
            let mean = if gs.is_empty() {
                16.0
            } else {
                gs.iter().map(|g| (g.num_cells() as f64).cbrt()).sum::<f64>() / gs.len() as f64
            };
            let mut bin = (mean.ceil() as i64).max(4);
            let cap = INDEX_ENTRIES_PER_GRID.saturating_mul(gs.len() as u64);
            let entries = |bin: i64| -> u64 {
                gs.iter().fold(0u64, |acc, g| {
                    let b = g.cells.coarsened(bin);
                    let n = (0..3).fold(1u64, |n, a| n.saturating_mul(b.extent(a).max(0) as u64));
                    acc.saturating_add(n)
                })
            };
            while bin < (1i64 << 62) && entries(bin) > cap {
                bin *= 2;
            }
            let mut bins: HashMap<[i64; 3], Vec<usize>> = HashMap::default();
            for g in gs {
                let b = g.cells.coarsened(bin);
                for k in b.lo[2]..b.hi[2] {
                    for j in b.lo[1]..b.hi[1] {
                        for i in b.lo[0]..b.hi[0] {
                            bins.entry([i, j, k]).or_default().push(g.id);
                        }
                    }
                }
            }
            self.index[l] = LevelIndex { bin, bins };
        }
    }

    /// Entries of the point-location index (grid ids over all bins, all
    /// levels): what the index costs in memory.
    pub fn index_entries(&self) -> u64 {
        self.index.iter().map(|li| li.bins.values().map(|v| v.len() as u64).sum::<u64>()).sum()
    }

    /// Cells of all grids, all levels (covered ones included).
    pub fn total_cells(&self) -> u64 {
        self.grids.iter().fold(0u64, |a, g| a.saturating_add(g.num_cells()))
    }

    pub fn max_level(&self) -> u32 {
        self.grids.iter().map(|g| g.level).max().unwrap_or(0)
    }

    pub fn num_levels(&self) -> usize {
        self.max_level() as usize + 1
    }

    /// Product of the ratios from level 0 to `level`.
    pub fn refinement(&self, level: u32) -> i64 {
        self.ratios[..level as usize].iter().product()
    }

    /// Ratio between `level` and `level + 1`.
    pub fn ratio(&self, level: u32) -> i64 {
        self.ratios[level as usize]
    }

    /// Cell width of a level, per axis, in code length.
    pub fn cell_width(&self, level: u32) -> DVec3 {
        let r = self.refinement(level) as f64;
        let n = DVec3::new(self.root_dims[0] as f64, self.root_dims[1] as f64, self.root_dims[2] as f64);
        (self.domain_right - self.domain_left) / (n * r)
    }

    /// The domain as a cell box on `level`'s lattice.
    pub fn domain_cells(&self, level: u32) -> IBox {
        IBox { lo: [0; 3], hi: self.root_dims }.scaled(self.refinement(level))
    }

    /// The grid of `level` that holds cell `idx` of that level's lattice.
    pub fn grid_at(&self, level: u32, idx: [i64; 3]) -> Option<usize> {
        let li = self.index.get(level as usize)?;
        let b = idx.map(|v| v.div_euclid(li.bin));
        li.bins.get(&b)?.iter().copied().find(|&g| self.grids[g].cells.contains(idx))
    }

    /// Grids of exactly `level` whose cells intersect `cells` (on that level's lattice).
    pub fn grids_in(&self, level: u32, cells: &IBox) -> Vec<usize> {
        let Some(li) = self.index.get(level as usize) else { return Vec::new() };
        let b = cells.coarsened(li.bin);
        let mut out = Vec::new();
        for k in b.lo[2]..b.hi[2] {
            for j in b.lo[1]..b.hi[1] {
                for i in b.lo[0]..b.hi[0] {
                    if let Some(v) = li.bins.get(&[i, j, k]) {
                        for &g in v {
                            if self.grids[g].cells.intersects(cells) && !out.contains(&g) {
                                out.push(g);
                            }
                        }
                    }
                }
            }
        }
        out.sort_unstable();
        out
    }

    /// Keep only levels `<= max_level` (fast previews).
    pub fn truncate_levels(&mut self, max_level: u32) {
        self.grids.retain(|g| g.level <= max_level);
        for (i, g) in self.grids.iter_mut().enumerate() {
            g.id = i;
        }
        self.build_index();
    }

    pub fn grids_per_level(&self) -> Vec<usize> {
        let mut v = vec![0; self.num_levels()];
        for g in &self.grids {
            v[g.level as usize] += 1;
        }
        v
    }

    pub fn has_field(&self, field: &str) -> bool {
        self.fields.iter().any(|f| f == field)
    }

    /// Resolve a user field name (exact, then case-insensitive).
    pub fn resolve_field(&self, field: &str) -> Result<String> {
        if self.has_field(field) {
            return Ok(field.to_string());
        }
        if let Some(f) = self.fields.iter().find(|f| f.eq_ignore_ascii_case(field)) {
            return Ok(f.clone());
        }
        Err(Error::UnknownField { dataset: self.name.clone(), field: field.into(), available: self.fields.join(", ") })
    }
}

/// Whether the lattice of `max_level` (the root cells times the ratios up
/// to it) overflows what integer boxes hold (2^62 a side): say so.
fn lattice_overflow(root_dims: [i64; 3], ratios: &[i64], max_level: u32) -> Option<String> {
    let refinement = ratios[..max_level as usize].iter().try_fold(1i64, |a, &r| a.checked_mul(r));
    let side = refinement.and_then(|f| root_dims.iter().try_fold(0i64, |m, &n| n.checked_mul(f).map(|v| m.max(v))));
    match side {
        Some(s) if s <= 1 << 62 => None,
        _ => Some(format!(
            "level {max_level} is too deep: {root_dims:?} root cells refined by the ratios up to it make more than 2^62 cells a side"
        )),
    }
}

/// Repeat the last refinement ratio up to `max_level` (codes record one
/// ratio, or fewer than there are levels).
fn extend_ratios(ratios: &mut Vec<i64>, max_level: u32) {
    while ratios.len() < max_level as usize + 1 {
        let last = *ratios.last().unwrap();
        ratios.push(last);
    }
}

/// Where field data comes from: one box of one grid at a time.
///
/// Implementations must be callable from several threads and must count the
/// bytes they read from storage in [`FieldSource::bytes_read`].
/// Cell values as stored: float32 data stays float32 in memory (half the
/// bytes; widening to f64 on use is exact, so results do not change).
#[derive(Clone, Debug)]
pub enum Cells {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

impl Cells {
    #[inline(always)]
    pub fn get(&self, i: usize) -> f64 {
        match self {
            Cells::F32(v) => v[i] as f64,
            Cells::F64(v) => v[i],
        }
    }
    /// Bytes in memory (4 or 8 per value).
    pub fn bytes(&self) -> u64 {
        match self {
            Cells::F32(v) => 4 * v.len() as u64,
            Cells::F64(v) => 8 * v.len() as u64,
        }
    }
    pub fn len(&self) -> usize {
        match self {
            Cells::F32(v) => v.len(),
            Cells::F64(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Append `n` values from index `at`, widened to f64.
    pub fn extend_into(&self, out: &mut Vec<f64>, at: usize, n: usize) {
        match self {
            Cells::F32(v) => out.extend(v[at..at + n].iter().map(|&x| x as f64)),
            Cells::F64(v) => out.extend_from_slice(&v[at..at + n]),
        }
    }
    pub fn into_f64(self) -> Vec<f64> {
        match self {
            Cells::F32(v) => v.into_iter().map(|x| x as f64).collect(),
            Cells::F64(v) => v,
        }
    }
}

pub trait FieldSource: Send + Sync {
    /// Cell values of `field` over `cells` (a box on the grid's level lattice,
    /// inside the grid), x fastest: index `i + nx*(j + ny*k)`, in the stored
    /// precision.
    fn read_box_cells(&self, grid: &GridMeta, field: &str, cells: &IBox) -> Result<Cells>;
    /// [`FieldSource::read_box_cells`] as f64.
    fn read_box(&self, grid: &GridMeta, field: &str, cells: &IBox) -> Result<Vec<f64>> {
        self.read_box_cells(grid, field, cells).map(Cells::into_f64)
    }
    /// Bytes read from storage so far.
    fn bytes_read(&self) -> u64;
    /// Every file this source reads (outputs must never replace one).
    fn files(&self) -> Vec<std::path::PathBuf> {
        Vec::new()
    }
    /// The HDF5 hyperslab that [`FieldSource::read_box_cells`] of `cells`
    /// reads, for collective reads (`--io collective`), or `None` if this
    /// source cannot say. Computed from the hierarchy alone: it opens no file
    /// (every rank plans every rank's reads).
    fn request(&self, _grid: &GridMeta, _field: &str, _cells: &IBox) -> Option<Request> {
        None
    }
    /// Hand over the values of a [`Request`] read collectively; the next
    /// [`FieldSource::read_box_cells`] of its box takes them instead of
    /// reading. The source counts their bytes as read.
    fn deliver(&self, _grid: &GridMeta, _field: &str, _request: &Request, _values: Cells) {}
}

/// One hyperslab of one dataset of one HDF5 file: `count` elements from
/// `start` per dimension, in the dataset's C order, which is the x-fastest
/// order of [`Cells`] for a box (the leading dimensions select a block or a
/// variable, count 1).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Request {
    pub file: std::path::PathBuf,
    pub dataset: String,
    pub start: Vec<u64>,
    pub count: Vec<u64>,
    /// The grid (index into the hierarchy) and box the values are for:
    /// [`FieldSource::read_box_cells`] of `box_` takes them.
    pub grid: usize,
    pub box_: IBox,
    /// For messages.
    pub grid_name: String,
}

impl Request {
    pub fn elements(&self) -> u64 {
        self.count.iter().product()
    }
}

/// Values delivered by collective reads, waiting for their
/// [`FieldSource::read_box_cells`] (taken once).
#[derive(Default)]
pub struct Delivered(std::sync::Mutex<HashMap<(usize, String, IBox), Cells>>);

impl Delivered {
    /// Store `v` for `r` and count its bytes in `bytes`.
    pub fn deliver(&self, field: &str, r: &Request, v: Cells, bytes: &ByteCounter) {
        bytes.add(v.bytes());
        self.put(r.grid, field, r.box_, v);
    }
    pub fn put(&self, grid: usize, field: &str, cells: IBox, v: Cells) {
        self.0.lock().unwrap().insert((grid, field.to_string(), cells), v);
    }
    pub fn take(&self, grid: usize, field: &str, cells: &IBox) -> Option<Cells> {
        let mut m = self.0.lock().unwrap();
        if m.is_empty() {
            return None;
        }
        m.remove(&(grid, field.to_string(), *cells))
    }
}

/// The request for `local` (grid-local cells, x fastest) of a dataset whose
/// trailing three dimensions are (z, y, x) and whose leading ones are fixed
/// at `lead`.
pub fn zyx_request(file: &std::path::Path, dataset: String, lead: &[u64], grid: &GridMeta, cells: &IBox) -> Request {
    let local = cells.local_to(&grid.cells);
    let mut start: Vec<u64> = lead.to_vec();
    let mut count: Vec<u64> = vec![1; lead.len()];
    for a in [2, 1, 0] {
        start.push(local.lo[a] as u64);
        count.push(local.extent(a) as u64);
    }
    Request {
        file: file.to_path_buf(),
        dataset,
        start,
        count,
        grid: grid.id,
        box_: *cells,
        grid_name: grid.name.clone(),
    }
}

/// A thread-safe byte counter for sources.
#[derive(Default, Debug)]
pub struct ByteCounter(AtomicU64);

impl ByteCounter {
    pub fn add(&self, n: u64) {
        self.0.fetch_add(n, Ordering::Relaxed);
    }
    /// Count `values` elements of `element_size` bytes and pass them on.
    pub fn counted(&self, values: Cells, element_size: usize) -> Cells {
        self.add((values.len() * element_size) as u64);
        values
    }
    pub fn get(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// A hierarchy and its field source.
pub struct Dataset {
    pub hierarchy: Hierarchy,
    pub source: Box<dyn FieldSource>,
}

impl Dataset {
    /// Global min and max of `field` over all cells that no finer grid covers
    /// (reads every grid: used by `info`).
    pub fn field_extrema(&self, field: &str) -> Result<(f64, f64, f64)> {
        let h = &self.hierarchy;
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        let mut min_pos = f64::INFINITY;
        for g in &h.grids {
            let data = self.source.read_box(g, field, &g.cells)?;
            let d = g.dims();
            let r = if g.level < h.max_level() { h.ratio(g.level) } else { 1 };
            for k in 0..d[2] {
                for j in 0..d[1] {
                    for i in 0..d[0] {
                        let idx = [g.cells.lo[0] + i as i64, g.cells.lo[1] + j as i64, g.cells.lo[2] + k as i64];
                        if g.level < h.max_level() && h.grid_at(g.level + 1, idx.map(|v| v * r)).is_some() {
                            continue;
                        }
                        let v = data[i + d[0] * (j + d[1] * k)];
                        lo = lo.min(v);
                        hi = hi.max(v);
                        if v > 0.0 {
                            min_pos = min_pos.min(v);
                        }
                    }
                }
            }
        }
        Ok((lo, hi, min_pos))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(right: DVec3) -> Result<Hierarchy> {
        let grids = vec![("g".to_string(), 0, DVec3::ZERO, DVec3::ONE, [2; 3])];
        Hierarchy::new("t", DVec3::ZERO, right, [2; 3], vec![2], grids, vec!["density".into()])
    }

    #[test]
    fn empty_inverted_and_nan_domains_are_refused() {
        assert!(unit(DVec3::ONE).is_ok());
        for right in [DVec3::new(1.0, 0.0, 1.0), DVec3::new(1.0, 1.0, -1.0), DVec3::new(1.0, f64::NAN, 1.0)] {
            let e = unit(right).err().map(|e| e.to_string()).unwrap_or_default();
            assert!(e.contains("empty or inverted domain"), "{right}: {e}");
        }
    }
}
