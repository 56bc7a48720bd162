//! One brick's data ([`BrickData`]): its cells' values and statistics, and
//! its vertex values in either centring (ghost zones, or yt's no-ghost
//! extrapolation within the grid), from the cells of a [`CellCache`].

use super::{BrickData, CellCache, VolumeOptions};
use crate::amr::IBox;
use crate::error::Result;
use crate::kdtree::BrickInfo;
use rustc_hash::FxHashMap as HashMap;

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

/// The data of brick `b` as `opt` asks.
pub(super) fn fill_brick(cache: &CellCache, b: &BrickInfo, opt: &VolumeOptions) -> Result<BrickData> {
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
                // The cells vy - 1 and vz - 1 are inside the domain (written
                // as the cells are indexed, not as `vy > lo`).
                #[allow(clippy::int_plus_one)]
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
