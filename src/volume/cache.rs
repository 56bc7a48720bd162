//! [`CellCache`]: one field's cell values, read per grid as the box its
//! bricks and their shells need (in z-pieces that the last build drops as
//! it goes) and elsewhere in 8^3-cell chunks; and the values the ghost-zone
//! centring derives from them (covered cells, composite cells, vertices).

use super::Scaling;
use crate::amr::{Dataset, Hierarchy, IBox};
use crate::error::{Error, Result};
use rustc_hash::FxHashMap as HashMap;
use std::cell::RefCell;
use std::sync::{Arc, Mutex, OnceLock, RwLock};

const CHUNK: i64 = 8;

type ChunkKey = (usize, [i64; 3]);
type Chunk = Arc<OnceLock<std::result::Result<Arc<Vec<f64>>, String>>>;

/// One box of one grid read in a single pass (see [`CellCache::for_tree`]),
/// held as z-slabs ("pieces") that overlap by the two-cell brick shell, so
/// that each brick's shell lies inside one piece and a piece can be dropped
/// once its bricks are built.
pub(super) struct Prefetch {
    bx: IBox,
    pub(super) pieces: Vec<Piece>,
}

/// One z-slab of a prefetched box: read once (`loaded`), held in `data`
/// until released.
pub(super) struct Piece {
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
    pub(super) field: String,
    pub(super) prefetch: Vec<Option<Prefetch>>,
    chunks: Mutex<HashMap<ChunkKey, Chunk>>,
    /// Distinguishes caches in the per-thread last-chunk memo.
    id: u64,
}

static NEXT_CACHE: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// A chunk remembered by a thread: (cache id, key, data, box).
type LastChunk = Option<(u64, ChunkKey, Arc<Vec<f64>>, IBox)>;

thread_local! {
    /// The chunk this thread read last. Lookups are local, so most skip the
    /// shared map and its lock.
    static LAST_CHUNK: RefCell<LastChunk> = const { RefCell::new(None) };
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

    pub(super) fn h(&self) -> &Hierarchy {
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
    pub(super) fn load_piece(&self, g: usize, i: usize) -> Result<()> {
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
    pub(super) fn piece_of(&self, g: usize, z: i64) -> (usize, usize) {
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
    pub(super) fn release(&self, i: usize) {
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
                    if let Some(l) = self.data_level(level, c) {
                        any = true;
                        min_level = min_level.min(l);
                        cells[nc] = c;
                        nc += 1;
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
