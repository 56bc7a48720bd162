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

use crate::amr::{Dataset, Hierarchy, IBox};
use crate::error::{Error, Result};
use crate::kdtree::{BrickInfo, KdTree};
use rayon::prelude::*;
use rustc_hash::FxHashMap as HashMap;
use std::cell::RefCell;
use std::sync::{Arc, Mutex, OnceLock, RwLock};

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

const CHUNK: i64 = 8;

type ChunkKey = (usize, [i64; 3]);
type Chunk = Arc<OnceLock<std::result::Result<Arc<Vec<f64>>, String>>>;

/// One box of one grid read in a single pass (see [`CellCache::for_tree`]),
/// held as z-slabs ("pieces") that overlap by the two-cell brick shell, so
/// that each brick's shell lies inside one piece and a piece can be dropped
/// once its bricks are built.
struct Prefetch {
    bx: IBox,
    pieces: Vec<Piece>,
}

/// One z-slab of a prefetched box: read once (`loaded`), held in `data`
/// until released.
struct Piece {
    bx: IBox,
    loaded: OnceLock<std::result::Result<(), String>>,
    data: RwLock<Option<Arc<crate::amr::Cells>>>,
}

/// A grid's prefetched box is split into pieces of about this many cells
/// (16 MiB of float32) once it holds twice as many.
pub const PIECE_MIN_CELLS: i64 = 1 << 22;
/// The thinnest piece, in cell planes (the 4 planes of shell overlap are
/// copied in memory, never read twice).
pub const PIECE_MIN_PLANES: i64 = 64;

/// Z-planes of the box `hull` where pieces may start: planes that no brick
/// (z-range) crosses, at least [`PIECE_MIN_PLANES`] apart, aiming at about
/// [`PIECE_MIN_CELLS`] cells per piece. Empty: one piece.
fn piece_cuts(hull: &IBox, zranges: &[(i64, i64)], min_cells: i64, min_planes: i64) -> Vec<i64> {
    if hull.volume() < 2 * min_cells {
        return Vec::new();
    }
    let plane = hull.extent(0) * hull.extent(1);
    let step = (min_cells / plane.max(1)).max(min_planes).max(4);
    let mut candidates: Vec<i64> = zranges.iter().map(|r| r.0).filter(|&z| z > hull.lo[2]).collect();
    candidates.sort_unstable();
    candidates.dedup();
    let mut cuts = Vec::new();
    let mut last = hull.lo[2];
    for z in candidates {
        if z - last >= step && hull.hi[2] - z >= step && !zranges.iter().any(|&(a, b)| a < z && z < b) {
            cuts.push(z);
            last = z;
        }
    }
    cuts
}

/// The planes piece `i` reads itself: all of its box but the planes it
/// shares with piece `i - 1` (taken from that piece's memory).
fn fresh_box(p: &Prefetch, i: usize) -> IBox {
    let mut b = p.pieces[i].bx;
    if i > 0 {
        b.lo[2] = p.pieces[i - 1].bx.hi[2].max(b.lo[2]);
    }
    b
}

/// Chunked, thread-safe cache of one field's cell values.
///
/// Reads are as large as the tree allows: for every grid that holds bricks,
/// the bounding box of those bricks and their two-cell shell is read in one
/// request the first time any of it is needed (a contiguous dataset is then
/// read once, not refilled per small row). Cells outside those boxes (the
/// neighbours that ghost zones consult in other grids) are read in chunks
/// of 8^3 cells.
pub struct CellCache<'a> {
    ds: &'a Dataset,
    field: String,
    prefetch: Vec<Option<Prefetch>>,
    chunks: Mutex<HashMap<ChunkKey, Chunk>>,
    /// Distinguishes caches in the per-thread last-chunk memo.
    id: u64,
}

static NEXT_CACHE: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

thread_local! {
    /// The chunk this thread read last: (cache id, key, data, box). Lookups
    /// are local, so most skip the shared map and its lock.
    static LAST_CHUNK: RefCell<Option<(u64, ChunkKey, Arc<Vec<f64>>, IBox)>> = const { RefCell::new(None) };
}

impl<'a> CellCache<'a> {
    /// A cache that reads in 8^3-cell chunks only.
    pub fn new(ds: &'a Dataset, field: &str) -> Self {
        CellCache {
            ds,
            field: field.to_string(),
            prefetch: Vec::new(),
            chunks: Mutex::new(HashMap::default()),
            id: NEXT_CACHE.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
        }
    }

    /// A cache that reads, per grid holding bricks of `tree`, the bounding
    /// box of those bricks with a two-cell shell in one request.
    pub fn for_tree(ds: &'a Dataset, field: &str, tree: &crate::kdtree::KdTree) -> Self {
        Self::for_tree_in_pieces(ds, field, tree, PIECE_MIN_CELLS, PIECE_MIN_PLANES)
    }

    /// [`CellCache::for_tree`] with the given piece size: at least
    /// `min_cells` cells and `min_planes` (>= 4) z-planes per piece.
    pub fn for_tree_in_pieces(
        ds: &'a Dataset,
        field: &str,
        tree: &crate::kdtree::KdTree,
        min_cells: i64,
        min_planes: i64,
    ) -> Self {
        let mut c = Self::new(ds, field);
        let h = &ds.hierarchy;
        let mut boxes: Vec<Option<IBox>> = vec![None; h.grids.len()];
        for b in &tree.bricks {
            let shell = b.cells.grown(2).intersect(&h.grids[b.grid].cells);
            let slot = &mut boxes[b.grid];
            *slot = Some(slot.map_or(shell, |u| u.hull(&shell)));
        }
        let mut zr: Vec<Vec<(i64, i64)>> = vec![Vec::new(); h.grids.len()];
        for b in &tree.bricks {
            zr[b.grid].push((b.cells.lo[2], b.cells.hi[2]));
        }
        c.prefetch = boxes
            .into_iter()
            .zip(&zr)
            .map(|(b, zr)| {
                b.map(|bx| {
                    let cuts = piece_cuts(&bx, zr, min_cells, min_planes);
                    let mut pieces = Vec::with_capacity(cuts.len() + 1);
                    let mut lo = bx.lo[2];
                    for &z in cuts.iter().chain(std::iter::once(&bx.hi[2])) {
                        let mut p = bx;
                        p.lo[2] = (lo - 2).max(bx.lo[2]);
                        p.hi[2] = (z + 2).min(bx.hi[2]);
                        pieces.push(Piece { bx: p, loaded: OnceLock::new(), data: RwLock::new(None) });
                        lo = z;
                    }
                    Prefetch { bx, pieces }
                })
            })
            .collect();
        c
    }

    fn h(&self) -> &Hierarchy {
        &self.ds.hierarchy
    }

    /// How many pieces the prefetched boxes are held in, over all grids.
    pub fn pieces(&self) -> usize {
        self.prefetch.iter().flatten().map(|p| p.pieces.len()).sum()
    }

    /// Read piece `i` of grid `g`'s prefetched box (once; the first caller
    /// reads, others wait). It takes the planes it shares with piece `i-1`
    /// from memory (loading that piece first) and reads only the rest, so
    /// every cell is read once; if piece `i-1` was already released, the
    /// shared planes are read again.
    fn load_piece(&self, g: usize, i: usize) -> Result<()> {
        let p = self.prefetch[g].as_ref().expect("a prefetched grid");
        let piece = &p.pieces[i];
        let r = piece.loaded.get_or_init(|| {
            use crate::amr::Cells;
            let gm = &self.h().grids[g];
            let pb = piece.bx;
            let plane = (pb.extent(0) * pb.extent(1)) as usize;
            // This piece's own planes first (threads loading other pieces
            // read theirs at the same time), then the planes it shares with
            // the previous piece, from that piece's memory.
            let from = fresh_box(p, i).lo[2];
            let read = |lo: i64, hi: i64| -> std::result::Result<Option<Cells>, String> {
                let mut b = pb;
                (b.lo[2], b.hi[2]) = (lo, hi);
                if b.volume() == 0 {
                    return Ok(None);
                }
                self.ds.source.read_box_cells(gm, &self.field, &b).map(Some).map_err(|e| e.to_string())
            };
            let fresh = read(from, pb.hi[2])?;
            let shared = (from - pb.lo[2]) as usize;
            let head: Option<(Arc<Cells>, usize)> = if shared == 0 {
                None
            } else {
                self.load_piece(g, i - 1).map_err(|e| e.to_string())?;
                match p.pieces[i - 1].data.read().unwrap().clone() {
                    Some(prev) => {
                        let skip = prev.len() - shared * plane;
                        Some((prev, skip))
                    }
                    // Released already: read the shared planes again.
                    None => read(pb.lo[2], from)?.map(|c| (Arc::new(c), 0)),
                }
            };
            let cells = match head {
                None => fresh.ok_or_else(|| "empty prefetch box".to_string())?,
                Some((prev, skip)) => match (&*prev, fresh) {
                    (Cells::F32(a), Some(Cells::F32(b))) => Cells::F32([&a[skip..], &b[..]].concat()),
                    (Cells::F32(a), None) => Cells::F32(a[skip..].to_vec()),
                    (Cells::F64(a), None) => Cells::F64(a[skip..].to_vec()),
                    (a, Some(b)) => {
                        let mut v = Vec::with_capacity(shared * plane + b.len());
                        a.extend_into(&mut v, skip, shared * plane);
                        b.extend_into(&mut v, 0, b.len());
                        Cells::F64(v)
                    }
                },
            };
            if cells.len() as i64 != pb.volume() {
                return Err(format!("grid {g}: prefetched piece holds {} values, not {}", cells.len(), pb.volume()));
            }
            *piece.data.write().unwrap() = Some(Arc::new(cells));
            Ok(())
        });
        r.clone().map_err(Error::Message)
    }

    /// The reads that loading every prefetched piece makes, (grid, box) in
    /// grid order (what `--io collective` reads for this cache beforehand).
    pub fn planned_reads(&self) -> Vec<(usize, IBox)> {
        let mut v = Vec::new();
        for (g, p) in self.prefetch.iter().enumerate() {
            let Some(p) = p else { continue };
            for i in 0..p.pieces.len() {
                let b = fresh_box(p, i);
                if b.volume() > 0 {
                    v.push((g, b));
                }
            }
        }
        v
    }

    /// The source and field this cache reads.
    pub fn dataset(&self) -> &Dataset {
        self.ds
    }
    pub fn field(&self) -> &str {
        &self.field
    }

    /// The prefetched piece of grid `g` that contains `bx`, with its box,
    /// while it is held (not yet released by [`Volume::build_releasing`]).
    pub(crate) fn prefetched(&self, g: usize, bx: &IBox) -> Result<Option<(IBox, Arc<crate::amr::Cells>)>> {
        let Some(Some(p)) = self.prefetch.get(g) else { return Ok(None) };
        if !p.bx.contains_box(bx) {
            return Ok(None);
        }
        for (i, piece) in p.pieces.iter().enumerate() {
            if piece.bx.contains_box(bx) {
                if piece.loaded.get().is_none() {
                    self.load_piece(g, i)?;
                }
                if let Some(c) = piece.data.read().unwrap().as_ref() {
                    return Ok(Some((piece.bx, c.clone())));
                }
            }
        }
        Ok(None)
    }

    /// The piece index (z-slab) of the prefetched box of grid `g` whose
    /// core holds a brick starting at plane `z`, and the number of pieces.
    fn piece_of(&self, g: usize, z: i64) -> (usize, usize) {
        match self.prefetch.get(g) {
            Some(Some(p)) if p.pieces.len() > 1 => {
                let i = p.pieces.iter().rposition(|pc| pc.bx.lo[2] + 2 <= z || pc.bx.lo[2] == p.bx.lo[2]).unwrap_or(0);
                (i, p.pieces.len())
            }
            _ => (0, 1),
        }
    }

    /// Drop piece `i` of every grid whose prefetched data is split in
    /// pieces (later lookups of its cells read chunks). Grids held in one
    /// piece stay whole until the cache is dropped: their neighbours may
    /// still look them up.
    fn release(&self, i: usize) {
        for p in self.prefetch.iter().flatten() {
            if i < p.pieces.len() && p.pieces.len() > 1 {
                *p.pieces[i].data.write().unwrap() = None;
            }
        }
    }

    /// The chunk (grid-local chunk coordinates) holding grid-local cell `c`.
    fn chunk(&self, g: usize, key: [i64; 3]) -> Result<(Arc<Vec<f64>>, IBox)> {
        let gm = &self.h().grids[g];
        let lo = [0, 1, 2].map(|a| gm.cells.lo[a] + key[a] * CHUNK);
        let hi = [0, 1, 2].map(|a| (lo[a] + CHUNK).min(gm.cells.hi[a]));
        let bx = IBox::new(lo, hi);
        let cell = {
            let mut m = self.chunks.lock().unwrap();
            m.entry((g, key)).or_default().clone()
        };
        let r =
            cell.get_or_init(|| self.ds.source.read_box(gm, &self.field, &bx).map(Arc::new).map_err(|e| e.to_string()));
        match r {
            Ok(v) => Ok((v.clone(), bx)),
            Err(e) => Err(Error::Message(e.clone())),
        }
    }

    /// Stored value of cell `idx` (level lattice) of grid `g`.
    pub fn stored(&self, g: usize, idx: [i64; 3]) -> Result<f64> {
        if let Some((bx, v)) = self.prefetched(g, &IBox { lo: idx, hi: idx.map(|x| x + 1) })? {
            let bx = &bx;
            let (nx, ny) = (bx.extent(0), bx.extent(1));
            let (i, j, k) = (idx[0] - bx.lo[0], idx[1] - bx.lo[1], idx[2] - bx.lo[2]);
            return Ok(v.get((i + nx * (j + ny * k)) as usize));
        }
        let gm = &self.h().grids[g];
        let key = [0, 1, 2].map(|a| (idx[a] - gm.cells.lo[a]).div_euclid(CHUNK));
        let hit = LAST_CHUNK.with(|l| {
            l.borrow()
                .as_ref()
                .and_then(|(id, k, v, b)| if *id == self.id && *k == (g, key) { Some((v.clone(), *b)) } else { None })
        });
        let (v, bx) = match hit {
            Some(x) => x,
            None => {
                let (v, b) = self.chunk(g, key)?;
                LAST_CHUNK.with(|l| *l.borrow_mut() = Some((self.id, (g, key), v.clone(), b)));
                (v, b)
            }
        };
        let nx = bx.extent(0);
        let ny = bx.extent(1);
        let (i, j, k) = (idx[0] - bx.lo[0], idx[1] - bx.lo[1], idx[2] - bx.lo[2]);
        Ok(v[(i + nx * (j + ny * k)) as usize])
    }

    /// Stored values of a box of grid `g` (level lattice, inside the grid), x fastest.
    pub fn stored_box(&self, g: usize, bx: &IBox) -> Result<Vec<f64>> {
        let (nx, ny) = (bx.extent(0), bx.extent(1));
        if let Some((pb, v)) = self.prefetched(g, bx)? {
            let (px, py) = (pb.extent(0), pb.extent(1));
            let n = nx as usize;
            let mut out = Vec::with_capacity(bx.volume() as usize);
            for k in bx.lo[2]..bx.hi[2] {
                for j in bx.lo[1]..bx.hi[1] {
                    let src = ((bx.lo[0] - pb.lo[0]) + px * ((j - pb.lo[1]) + py * (k - pb.lo[2]))) as usize;
                    v.extend_into(&mut out, src, n);
                }
            }
            return Ok(out);
        }
        let gm = &self.h().grids[g];
        let mut out = vec![0.0; bx.volume() as usize];
        let ck = IBox {
            lo: [0, 1, 2].map(|a| (bx.lo[a] - gm.cells.lo[a]).div_euclid(CHUNK)),
            hi: [0, 1, 2].map(|a| (bx.hi[a] - 1 - gm.cells.lo[a]).div_euclid(CHUNK) + 1),
        };
        for kz in ck.lo[2]..ck.hi[2] {
            for ky in ck.lo[1]..ck.hi[1] {
                for kx in ck.lo[0]..ck.hi[0] {
                    let (v, cb) = self.chunk(g, [kx, ky, kz])?;
                    let part = cb.intersect(bx);
                    let (cnx, cny) = (cb.extent(0), cb.extent(1));
                    for k in part.lo[2]..part.hi[2] {
                        for j in part.lo[1]..part.hi[1] {
                            let src =
                                ((part.lo[0] - cb.lo[0]) + cnx * ((j - cb.lo[1]) + cny * (k - cb.lo[2]))) as usize;
                            let dst = ((part.lo[0] - bx.lo[0]) + nx * ((j - bx.lo[1]) + ny * (k - bx.lo[2]))) as usize;
                            let n = part.extent(0) as usize;
                            out[dst..dst + n].copy_from_slice(&v[src..src + n]);
                        }
                    }
                }
            }
        }
        Ok(out)
    }

    /// Is cell `idx` of `level` covered by a finer grid?
    pub fn covered(&self, level: u32, idx: [i64; 3]) -> bool {
        let h = self.h();
        level < h.max_level() && h.grid_at(level + 1, idx.map(|v| v * h.ratio(level))).is_some()
    }

    /// The value of cell `idx` of `level` as the finest data sees it: the
    /// stored value if no finer grid covers it, else the mean of its children
    /// (whether or not a grid of this level stores the cell). `None` if there
    /// is no data at this level or finer.
    pub fn composite(&self, level: u32, idx: [i64; 3]) -> Result<Option<f64>> {
        let h = self.h();
        let g = h.grid_at(level, idx);
        let covered = self.covered(level, idx);
        if g.is_none() && !covered {
            return Ok(None);
        }
        if covered {
            // The mean of the children (leaf-only codes such as Athena++
            // store no coarse cell there at all).
            let r = h.ratio(level);
            let mut sum = 0.0;
            let mut n = 0.0;
            for k in 0..r {
                for j in 0..r {
                    for i in 0..r {
                        let c = [idx[0] * r + i, idx[1] * r + j, idx[2] * r + k];
                        let v = match (self.composite(level + 1, c)?, g) {
                            (Some(v), _) => v,
                            (None, Some(g)) => self.stored(g, idx)?,
                            (None, None) => continue,
                        };
                        sum += v;
                        n += 1.0;
                    }
                }
            }
            return Ok(if n > 0.0 { Some(sum / n) } else { None });
        }
        Ok(Some(self.stored(g.unwrap(), idx)?))
    }

    /// The finest level `<= level` with a grid holding the point of cell
    /// `idx` of `level`.
    pub fn data_level(&self, level: u32, idx: [i64; 3]) -> Option<u32> {
        let h = self.h();
        let mut l = level as i64;
        let mut c = idx;
        while l >= 0 {
            // Data at this level: a grid holds the cell, or (for the asked
            // level) finer grids cover it and restrict to it.
            if h.grid_at(l as u32, c).is_some() || (l == level as i64 && self.covered(level, c)) {
                return Some(l as u32);
            }
            if l == 0 {
                break;
            }
            let r = h.ratio(l as u32 - 1);
            c = c.map(|v| v.div_euclid(r));
            l -= 1;
        }
        None
    }

    /// Ghost-zone vertex value (scaled) at vertex `v` of `level` (see the module doc).
    pub fn vertex(
        &self,
        level: u32,
        v: [i64; 3],
        scaling: Scaling,
        memo: &mut HashMap<(u32, [i64; 3]), f64>,
    ) -> Result<f64> {
        if let Some(&x) = memo.get(&(level, v)) {
            return Ok(x);
        }
        let h = self.h();
        let dom = h.domain_cells(level);
        let mut min_level = level;
        let mut any = false;
        let mut cells = [[0i64; 3]; 8];
        let mut nc = 0;
        for dz in 0..2 {
            for dy in 0..2 {
                for dx in 0..2 {
                    let c = [v[0] - 1 + dx, v[1] - 1 + dy, v[2] - 1 + dz];
                    if !dom.contains(c) {
                        continue;
                    }
                    match self.data_level(level, c) {
                        Some(l) => {
                            any = true;
                            min_level = min_level.min(l);
                            cells[nc] = c;
                            nc += 1;
                        }
                        None => {}
                    }
                }
            }
        }
        let out = if !any {
            f64::NAN
        } else if min_level == level {
            let mut s = 0.0;
            for c in &cells[..nc] {
                s += self.composite(level, *c)?.unwrap_or(f64::NAN);
            }
            scaling.apply(s / nc as f64)
        } else {
            // Hanging vertex: interpolate the coarser level's vertex lattice.
            let s = h.refinement(level) / h.refinement(min_level);
            let q = v.map(|x| x.div_euclid(s));
            let rem = [0, 1, 2].map(|a| v[a] - q[a] * s);
            let mut acc = 0.0;
            for dz in 0..2i64 {
                for dy in 0..2i64 {
                    for dx in 0..2i64 {
                        let d = [dx, dy, dz];
                        let mut w = 1.0;
                        for a in 0..3 {
                            let f = rem[a] as f64 / s as f64;
                            w *= if d[a] == 0 { 1.0 - f } else { f };
                        }
                        if w == 0.0 {
                            continue;
                        }
                        let cv = [q[0] + dx, q[1] + dy, q[2] + dz];
                        acc += w * self.vertex(min_level, cv, scaling, memo)?;
                    }
                }
            }
            acc
        };
        memo.insert((level, v), out);
        Ok(out)
    }
}

/// Hint the cache lines of `src[at..at + n]` (clipped to `src`) into cache.
#[inline(always)]
fn prefetch_run<T>(src: &[T], at: usize, n: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        let end = (at + n).min(src.len());
        let bytes = end.saturating_sub(at) * std::mem::size_of::<T>();
        let base = src.as_ptr().wrapping_add(at) as *const i8;
        let mut o = 0;
        while o < bytes {
            // SAFETY: a prefetch is a hint; the address lies inside `src`.
            unsafe { std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(base.add(o)) };
            o += 64;
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (src, at, n);
}

/// Vertex weights of yt's no-ghost centring along one axis: vertex `m` of a
/// grid of `n` cells -> (first cell, weight of first, weight of second).
#[inline]
fn noghost_weights(m: i64, n: i64) -> (i64, f64, f64) {
    if n == 1 {
        return (0, 1.0, 0.0);
    }
    let i0 = (m - 1).clamp(0, n - 2);
    let f = (m as f64 - 0.5) - i0 as f64;
    (i0, 1.0 - f, f)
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

fn fill_brick(cache: &CellCache, b: &BrickInfo, opt: &VolumeOptions) -> Result<BrickData> {
    let g = &cache.h().grids[b.grid];
    // The brick's cells and a one-cell shell, clipped to its grid: read in
    // place from the grid's prefetched box when there is one (no copy).
    let shell = b.cells.grown(1).intersect(&g.cells);
    match cache.prefetched(b.grid, &shell)? {
        Some((bx, cells)) => match &*cells {
            crate::amr::Cells::F32(v) => fill_brick_with(cache, b, opt, v, bx),
            crate::amr::Cells::F64(v) => fill_brick_with(cache, b, opt, v, bx),
        },
        None => {
            let own = cache.stored_box(b.grid, &shell)?;
            fill_brick_with(cache, b, opt, &own, shell)
        }
    }
}

/// [`fill_brick`] over the cells `src` of the box `own` (x fastest), which
/// contains the brick's cells and their shell within the grid.
fn fill_brick_with<T: Copy + Into<f64>>(
    cache: &CellCache,
    b: &BrickInfo,
    opt: &VolumeOptions,
    src: &[T],
    own: IBox,
) -> Result<BrickData> {
    let h = cache.h();
    let g = &h.grids[b.grid];
    let n = [0, 1, 2].map(|a| b.cells.extent(a));
    let (sx, sy) = (own.extent(0), own.extent(1));
    assert_eq!(src.len() as i64, own.volume(), "cell box and its values disagree");
    let get = |i: usize| -> f64 { src[i].into() };
    let lin = |idx: [i64; 3]| ((idx[0] - own.lo[0]) + sx * ((idx[1] - own.lo[1]) + sy * (idx[2] - own.lo[2]))) as usize;
    let at = |idx: [i64; 3]| -> f64 { get(lin(idx)) };
    let mut out = BrickData::default();
    let mut ext = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY);
    let want_cells = opt.contents.cells;
    let want_stats = opt.contents.stats || want_cells;
    if want_cells {
        out.cells.reserve((n[0] * n[1] * n[2]) as usize);
    }
    for k in b.cells.lo[2]..b.cells.hi[2] {
        if !want_stats {
            break;
        }
        for j in b.cells.lo[1]..b.cells.hi[1] {
            let r0 = lin([b.cells.lo[0], j, k]);
            let row = &src[r0..r0 + n[0] as usize];
            prefetch_run(src, r0 + 4 * sx as usize, n[0] as usize);
            // Branch-free over the row (vectorisable); min and max are exact
            // in any order, so this equals a scalar scan.
            let (mut lo, mut hi, mut pos, mut bad) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, 0u64);
            for &x in row {
                let v: f64 = x.into();
                let fin = v.is_finite();
                bad += u64::from(!fin);
                let a = if fin { v } else { f64::INFINITY };
                let z = if fin { v } else { f64::NEG_INFINITY };
                let p = if fin && v > 0.0 { v } else { f64::INFINITY };
                lo = if a < lo { a } else { lo };
                hi = if z > hi { z } else { hi };
                pos = if p < pos { p } else { pos };
            }
            ext = (ext.0.min(lo), ext.1.max(hi), ext.2.min(pos));
            out.nonfinite += bad;
            if want_cells {
                for &x in row {
                    let v: f64 = x.into();
                    let c = v as f32;
                    if v.is_finite() && !c.is_finite() {
                        out.nonfinite += 1; // beyond float32: left out of projections
                    }
                    out.cells.push(c);
                }
            }
        }
    }
    out.extrema = ext;
    if !opt.contents.vertices {
        return Ok(out);
    }
    let nv = n.map(|x| (x + 1) as usize);
    out.verts = Vec::with_capacity(nv[0] * nv[1] * nv[2]);
    if !opt.ghost_zones {
        let gd = [0, 1, 2].map(|a| g.cells.extent(a));
        for vz in b.cells.lo[2]..=b.cells.hi[2] {
            let (kz, wz0, wz1) = noghost_weights(vz - g.cells.lo[2], gd[2]);
            for vy in b.cells.lo[1]..=b.cells.hi[1] {
                let (ky, wy0, wy1) = noghost_weights(vy - g.cells.lo[1], gd[1]);
                for vx in b.cells.lo[0]..=b.cells.hi[0] {
                    let (kx, wx0, wx1) = noghost_weights(vx - g.cells.lo[0], gd[0]);
                    let base = [g.cells.lo[0] + kx, g.cells.lo[1] + ky, g.cells.lo[2] + kz];
                    let c = |dx: i64, dy: i64, dz: i64| {
                        let idx = [
                            (base[0] + dx).min(g.cells.hi[0] - 1),
                            (base[1] + dy).min(g.cells.hi[1] - 1),
                            (base[2] + dz).min(g.cells.hi[2] - 1),
                        ];
                        at(idx)
                    };
                    // Separable, x then y then z, as yt computes it.
                    let x00 = c(0, 0, 0) * wx0 + c(1, 0, 0) * wx1;
                    let x10 = c(0, 1, 0) * wx0 + c(1, 1, 0) * wx1;
                    let x01 = c(0, 0, 1) * wx0 + c(1, 0, 1) * wx1;
                    let x11 = c(0, 1, 1) * wx0 + c(1, 1, 1) * wx1;
                    let y0 = x00 * wy0 + x10 * wy1;
                    let y1 = x01 * wy0 + x11 * wy1;
                    let v = y0 * wz0 + y1 * wz1;
                    out.verts.push(opt.scaling.apply(v) as f32);
                }
            }
        }
        return Ok(out);
    }
    // Ghost zones: the level-L value of every cell of the brick and its
    // one-cell shell (own grid's stored value, or another grid's, or the
    // mean of finer children), computed once; a vertex whose 8 cells all
    // have level-L data is their mean, any other is a hanging vertex.
    let level = b.level;
    let dom = h.domain_cells(level);
    let ext = b.cells.grown(1).intersect(&dom);
    let finer_near = level < h.max_level() && !h.grids_in(level + 1, &ext.scaled(h.ratio(level))).is_empty();
    let (ex, ey) = (ext.extent(0), ext.extent(1));
    if !finer_near && g.cells.contains_box(&ext) {
        // Fast path, the common case: every cell of the brick and its shell
        // is this grid's own stored value (`own` covers exactly `ext`), so
        // no vertex hangs. The same sums in the same order as below.
        let (sy, sz) = (sx as usize, (sx * sy) as usize);
        let at_v = |v: [i64; 3]| lin([v[0] - 1, v[1] - 1, v[2] - 1]);
        let mut sums: Vec<f64> = Vec::with_capacity(n[0] as usize + 1);
        for vz in b.cells.lo[2]..=b.cells.hi[2] {
            for vy in b.cells.lo[1]..=b.cells.hi[1] {
                let row_inside = vy - 1 >= dom.lo[1] && vy < dom.hi[1] && vz - 1 >= dom.lo[2] && vz < dom.hi[2];
                // Vertices whose 8 cells are all inside the domain: [a, e].
                let (a, e) = if row_inside {
                    (b.cells.lo[0].max(dom.lo[0] + 1), b.cells.hi[0].min(dom.hi[0] - 1))
                } else {
                    (b.cells.hi[0] + 1, b.cells.hi[0])
                };
                for vx in b.cells.lo[0]..=b.cells.hi[0] {
                    if vx == a && a <= e {
                        // The interior run, row by row over slices (no
                        // bounds checks, vectorisable); the same sums in
                        // the same order as the general case.
                        let m = (e - a + 1) as usize;
                        let i0 = at_v([a, vy, vz]);
                        // Rows are short and far apart, so the hardware
                        // prefetcher misses each row start: ask for the
                        // rows of the vertex row three ahead.
                        prefetch_run(src, i0 + 3 * sy, m + 1);
                        prefetch_run(src, i0 + sz + 3 * sy, m + 1);
                        let row = |o: usize| &src[i0 + o..i0 + o + m + 1];
                        let (r00, r10, r01, r11) = (row(0), row(sy), row(sz), row(sz + sy));
                        sums.clear();
                        sums.extend((0..m).map(|t| {
                            let f = |r: &[T], t: usize| -> f64 { r[t].into() };
                            0.0 + f(r00, t)
                                + f(r00, t + 1)
                                + f(r10, t)
                                + f(r10, t + 1)
                                + f(r01, t)
                                + f(r01, t + 1)
                                + f(r11, t)
                                + f(r11, t + 1)
                        }));
                        out.verts.extend(sums.iter().map(|&s| opt.scaling.apply(s / 8.0) as f32));
                        continue;
                    }
                    if vx > a && vx <= e {
                        continue; // done in the run above
                    }
                    // On the domain boundary: the cells inside the domain.
                    let (mut s, mut n) = (0.0, 0u32);
                    for dz in 0..2 {
                        for dy in 0..2 {
                            for dx in 0..2 {
                                let c = [vx - 1 + dx, vy - 1 + dy, vz - 1 + dz];
                                if dom.contains(c) {
                                    s += at(c);
                                    n += 1;
                                }
                            }
                        }
                    }
                    out.verts.push(opt.scaling.apply(s / n as f64) as f32);
                }
            }
        }
        return Ok(out);
    }
    let neighbours: Vec<usize> = if finer_near { Vec::new() } else { h.grids_in(level, &ext) };
    let mut local: Vec<Option<f64>> = Vec::with_capacity(ext.volume() as usize);
    for k in ext.lo[2]..ext.hi[2] {
        for j in ext.lo[1]..ext.hi[1] {
            for i in ext.lo[0]..ext.hi[0] {
                let c = [i, j, k];
                let v = if g.cells.contains(c) && !(finer_near && cache.covered(level, c)) {
                    Some(at(c))
                } else if !finer_near {
                    // No finer grid near: a cell's value is the stored one of
                    // the grid of this level that holds it (levels do not
                    // overlap themselves), or none (a hanging vertex).
                    match neighbours.iter().find(|&&gi| h.grids[gi].cells.contains(c)) {
                        Some(&gi) => Some(cache.stored(gi, c)?),
                        None => None,
                    }
                } else {
                    cache.composite(level, c)?
                };
                local.push(v);
            }
        }
    }
    let cell = |c: [i64; 3]| -> Option<Option<f64>> {
        if !dom.contains(c) {
            return None; // outside the domain: not part of the mean
        }
        Some(local[((c[0] - ext.lo[0]) + ex * ((c[1] - ext.lo[1]) + ey * (c[2] - ext.lo[2]))) as usize])
    };
    let mut memo = HashMap::default();
    for vz in b.cells.lo[2]..=b.cells.hi[2] {
        for vy in b.cells.lo[1]..=b.cells.hi[1] {
            for vx in b.cells.lo[0]..=b.cells.hi[0] {
                let mut s = 0.0;
                let mut n = 0u32;
                let mut hanging = false;
                for dz in 0..2 {
                    for dy in 0..2 {
                        for dx in 0..2 {
                            match cell([vx - 1 + dx, vy - 1 + dy, vz - 1 + dz]) {
                                None => {}
                                Some(Some(v)) => {
                                    s += v;
                                    n += 1;
                                }
                                Some(None) => hanging = true,
                            }
                        }
                    }
                }
                let v = if hanging || n == 0 {
                    cache.vertex(level, [vx, vy, vz], opt.scaling, &mut memo)?
                } else {
                    opt.scaling.apply(s / n as f64)
                };
                out.verts.push(v as f32);
            }
        }
    }
    Ok(out)
}
