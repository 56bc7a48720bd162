//! The homogenized volume: the kd-tree's bricks filled with vertex-centred
//! values of one field (for trilinear sampling) and cell values (for exact
//! projections).
//!
//! Two centrings:
//! * **ghost zones** (default): a vertex value is a function of the vertex's
//!   position only. Where the 2^3 cells around a vertex of level L all hold
//!   level-L data (covered cells restricted from their children), it is their
//!   mean; where some of them hold only coarser data (a "hanging" vertex on a
//!   coarse-fine face), it is the trilinear interpolation of the coarser
//!   level's vertex values. Bricks that share a face therefore agree on it
//!   exactly and images have no seams at grid or level boundaries.
//! * **no ghost** (`--no-ghost`, yt's default): each grid's own cells only,
//!   linearly extrapolated at the grid's faces (`1.5 c0 - 0.5 c1`).
//!
//! With log scaling, log10 is taken after vertex-centring (as yt does); values
//! <= 0 give NaN, which the transfer function maps to nothing.
//!
//! Field data is read through [`CellCache`]: per grid, the box its bricks
//! and their shells need, in one pass (held in z-pieces that the last build
//! drops as it goes, so memory stays near one copy of the field); cells of
//! other grids that ghost zones consult are read in 8^3-cell chunks.
//!
//! The parts: `mod.rs` (the types and the build entry points), `cache`
//! ([`CellCache`]: the prefetched pieces and the chunked reads), `fill`
//! (one brick's vertex and cell values, both centrings).

mod cache;
mod fill;

pub use cache::{CellCache, PIECE_MIN_CELLS, PIECE_MIN_PLANES};

use crate::amr::Dataset;
use crate::error::{Error, Result};
use crate::kdtree::KdTree;
use fill::fill_brick;
use rayon::prelude::*;

/// How field values are mapped before interpolation and transfer functions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scaling {
    Linear,
    Log10,
}

impl Scaling {
    #[inline]
    pub fn apply(self, v: f64) -> f64 {
        match self {
            Scaling::Linear => v,
            Scaling::Log10 => {
                if v > 0.0 {
                    v.log10()
                } else {
                    f64::NAN
                }
            }
        }
    }
}

/// What the bricks must carry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Contents {
    pub vertices: bool,
    pub cells: bool,
    /// Scan the brick's cells for [`BrickData::extrema`] and
    /// [`BrickData::nonfinite`] (left at their defaults otherwise).
    pub stats: bool,
}

/// Options of the homogenization.
#[derive(Clone, Debug)]
pub struct VolumeOptions {
    pub field: String,
    pub scaling: Scaling,
    pub ghost_zones: bool,
    pub contents: Contents,
}

/// Data of one brick.
#[derive(Clone, Debug, Default)]
pub struct BrickData {
    /// Vertex values (scaled), `(n+1)` per axis, x fastest.
    pub verts: Vec<f32>,
    /// Cell values (unscaled), x fastest.
    pub cells: Vec<f32>,
    /// Extrema of the brick's own finite cell values: (min, max, min positive).
    pub extrema: (f64, f64, f64),
    /// How many of the brick's own cells hold NaN or an infinity (or, in
    /// `cells`, a value beyond float32).
    pub nonfinite: u64,
}

/// The bricks of a tree with their data.
pub struct Volume {
    pub tree: KdTree,
    pub data: Vec<BrickData>,
    pub options: VolumeOptions,
    /// Per brick the range of its vertex values, and whether one is NaN:
    /// scanned once, on first use (every render and movie frame tests its
    /// transfer function's support against it).
    vertex_ranges: std::sync::OnceLock<Vec<(f32, f32, bool)>>,
}

impl Volume {
    /// Fill the bricks of `tree` from `ds` (parallel over bricks).
    pub fn build(ds: &Dataset, tree: KdTree, options: VolumeOptions) -> Result<Volume> {
        let cache = CellCache::for_tree(ds, &options.field, &tree);
        Self::build_with_cache(&cache, tree, options)
    }

    /// [`Volume::build`] reading through `cache` (so a second build of the
    /// same field, e.g. with another scaling, reads nothing again).
    pub fn build_with_cache(cache: &CellCache, tree: KdTree, options: VolumeOptions) -> Result<Volume> {
        if cache.field != options.field {
            return Err(Error::invalid(format!("cache of '{}' used for '{}'", cache.field, options.field)));
        }
        // Read every prefetched piece first, the pieces of a grid at once
        // (each reads only its own planes; where the source allows it,
        // the reads run in parallel).
        let pieces: Vec<(usize, usize)> = cache
            .prefetch
            .iter()
            .enumerate()
            .filter_map(|(g, p)| p.as_ref().map(|p| (g, p.pieces.len())))
            .flat_map(|(g, n)| (0..n).map(move |i| (g, i)))
            .collect();
        // Every piece is tried; the first error in grid order is reported
        // (whatever the threads' timing).
        let loaded: Vec<Result<()>> = pieces.par_iter().map(|&(g, i)| cache.load_piece(g, i)).collect();
        loaded.into_iter().collect::<Result<()>>()?;
        let data: Result<Vec<BrickData>> = tree.bricks.par_iter().map(|b| fill_brick(cache, b, &options)).collect();
        Ok(Volume { tree, data: data?, options, vertex_ranges: Default::default() })
    }

    /// [`Volume::build_with_cache`] for the last build from `cache`: bricks
    /// are built in z-slab stages, and after each stage the prefetched
    /// piece it used is dropped, so the cells and the vertices are not all
    /// held at once (peak: the cells plus one stage of vertices, not both
    /// in full). Bit-identical to `build_with_cache`.
    pub fn build_releasing(cache: &CellCache, tree: KdTree, options: VolumeOptions) -> Result<Volume> {
        if cache.field != options.field {
            return Err(Error::invalid(format!("cache of '{}' used for '{}'", cache.field, options.field)));
        }
        let stage: Vec<(usize, usize)> = tree.bricks.iter().map(|b| cache.piece_of(b.grid, b.cells.lo[2])).collect();
        let stages = stage.iter().map(|s| s.1).max().unwrap_or(1);
        let mut data: Vec<Option<BrickData>> = vec![None; tree.bricks.len()];
        for st in 0..stages {
            let idx: Vec<usize> = (0..tree.bricks.len()).filter(|&i| stage[i].0 == st).collect();
            let built: Result<Vec<BrickData>> =
                idx.par_iter().map(|&i| fill_brick(cache, &tree.bricks[i], &options)).collect();
            for (i, d) in idx.into_iter().zip(built?) {
                data[i] = Some(d);
            }
            cache.release(st);
        }
        let data = data.into_iter().map(|d| d.expect("every brick is in one stage")).collect();
        Ok(Volume { tree, data, options, vertex_ranges: Default::default() })
    }

    /// Cells holding NaN or an infinity (rendered as empty, left out of projections).
    pub fn nonfinite(&self) -> u64 {
        self.data.iter().map(|d| d.nonfinite).sum()
    }

    /// Per brick `(min, max, any NaN)` of its vertex values (scanned on
    /// the first call, in parallel).
    pub fn vertex_ranges(&self) -> &[(f32, f32, bool)] {
        self.vertex_ranges.get_or_init(|| {
            use rayon::prelude::*;
            self.data
                .par_iter()
                .map(|d| {
                    let (mut lo, mut hi, mut nan) = (f32::INFINITY, f32::NEG_INFINITY, false);
                    for &v in &d.verts {
                        nan |= v.is_nan();
                        lo = lo.min(v);
                        hi = hi.max(v);
                    }
                    (lo, hi, nan)
                })
                .collect()
        })
    }

    /// Extrema over all bricks: (min, max, min positive).
    pub fn extrema(&self) -> (f64, f64, f64) {
        self.data.iter().fold((f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY), |a, d| {
            (a.0.min(d.extrema.0), a.1.max(d.extrema.1), a.2.min(d.extrema.2))
        })
    }
}
