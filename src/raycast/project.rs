//! Projections: per pixel the line integral `(sum f w dl, sum w dl)`, or
//! the largest or smallest value, of the cells (exactly) or of the
//! trilinear interpolant (sampled). The exact projection walks a brick cell
//! by cell or slab by slab ([`super::slabs`]), and takes plane-parallel
//! views brick by brick (`packets`).

use super::simd::{ProjSimd, Simd};
use super::slabs::{brick_slabs, slab_sum};
use super::walk::{crossing, tile_segments, RayWalk, TILE_ROWS};
use super::{packets, ProjectMethod, ProjectOptions};
use crate::camera::{Lens, PixelRect};
use crate::volume::Volume;
use rayon::prelude::*;

/// [`project`] with a method and optional interpolation: per pixel
/// `(sum f w dl, sum w dl)`, or `(max f, 1)` / `(min f, 1)` (`(0, 0)` where
/// the ray meets no data), over the samples or the cells.
///
/// Non-finite values (NaN, infinities, values beyond float32) and their
/// weights are left out.
pub fn project_with(
    field: &Volume,
    weight: Option<&Volume>,
    lens: &dyn Lens,
    rect: PixelRect,
    po: ProjectOptions,
) -> Vec<[f64; 2]> {
    let mut out = vec![[0.0f64; 2]; rect.area()];
    if rect.is_empty() {
        return out;
    }
    if po.method == ProjectMethod::Integrate && po.interpolate.is_none() {
        project_cells(field, weight, lens, rect, &mut out, po.simd.project);
        return out;
    }
    out.par_chunks_mut(rect.w).enumerate().for_each(|(r, row)| {
        if crate::interrupt::requested() {
            return;
        }
        for (c, px) in row.iter_mut().enumerate() {
            let walk = RayWalk::new(&field.tree, lens, rect.y0 + r, rect.x0 + c);
            let (mut num, mut den) = (0.0f64, 0.0f64);
            let mut ext: Option<f64> = None;
            let mut take = |f: f64, w: f64, dl: f64| {
                if !f.is_finite() || !w.is_finite() {
                    return;
                }
                match po.method {
                    ProjectMethod::Integrate => {
                        num += f * w * dl;
                        den += w * dl;
                    }
                    ProjectMethod::Max => ext = Some(ext.map_or(f, |e| e.max(f))),
                    ProjectMethod::Min => ext = Some(ext.map_or(f, |e| e.min(f))),
                }
            };
            for (b, t0, t1) in walk.bricks() {
                let info = &field.tree.bricks[b];
                let fd = &field.data[b];
                let wd = weight.map(|w| &w.data[b]);
                let n = [0, 1, 2].map(|a| info.cells.extent(a) as usize);
                match po.interpolate {
                    None => walk.cells(b, t0, t1, |cell, ta, tb| {
                        let i = cell[0] + n[0] * (cell[1] + n[1] * cell[2]);
                        let w = wd.map_or(1.0, |w| w.cells[i] as f64);
                        take(fd.cells[i] as f64, w, tb - ta);
                        true
                    }),
                    Some(ns) => {
                        let geo = walk.geometry(b);
                        let inv_ns = 1.0 / ns as f64;
                        walk.cells(b, t0, t1, |cell, ta, tb| {
                            let xf = crossing(fd, &geo, cell, ta, tb, inv_ns, 1.0);
                            let xw = wd.map(|w| crossing(w, &geo, cell, ta, tb, inv_ns, 1.0));
                            let (mut v, mut d1, mut d2, d3) = (xf.a[0], xf.a[1], xf.a[2], xf.a[3]);
                            let mut wv = xw.map(|x| x.a);
                            for _ in 0..ns {
                                let w = wv.map_or(1.0, |a| a[0]);
                                take(v, w, xf.ds);
                                v += d1;
                                d1 += d2;
                                d2 += d3;
                                if let Some(a) = wv.as_mut() {
                                    a[0] += a[1];
                                    a[1] += a[2];
                                    a[2] += a[3];
                                }
                            }
                            true
                        })
                    }
                };
            }
            *px = match po.method {
                ProjectMethod::Integrate => [num, den],
                _ => ext.map_or([0.0, 0.0], |e| [e, 1.0]),
            };
        }
    });
    out
}

/// The exact line integral of the cells (the default projection): per
/// crossing `f w dl` and `w dl`; a brick with no non-finite value (counted
/// when it was built) is summed without per-cell tests.
fn project_cells(
    field: &Volume,
    weight: Option<&Volume>,
    lens: &dyn Lens,
    rect: PixelRect,
    out: &mut [[f64; 2]],
    simd: ProjSimd,
) {
    // Plane-parallel views go brick by brick (8 rays per AVX-512
    // instruction; without AVX-512 each ray through a brick by the cell
    // walk, still faster than walking the tree per ray); other lenses ray
    // by ray, by the slab walk with AVX-512 (8 slabs per instruction) and
    // else by the cell walk, the slab walk's scalar form being slower
    // (docs/performance.md).
    project_cells_by(field, weight, lens, rect, out, Walk::Packets, simd)
}

/// How the exact projection walks a brick.
#[doc(hidden)]
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Walk {
    /// Cell by cell ([`RayWalk::cells`]): the reference, and the path for bricks
    /// with non-finite values (and for weighted projections without
    /// AVX-512).
    Cells,
    /// Slab by slab along the dominant axis ([`slab_sum`]), branch-free,
    /// the pieces where the ray enters and leaves included.
    Slabs,
    /// Brick by brick for a plane-parallel view, 8 rays per AVX-512
    /// register through the slabs (the `packets` module); without AVX-512
    /// the rays through a brick one by one with the cell walk. Other lenses
    /// go ray by ray: the slab walk with AVX-512, else the cell walk.
    Packets,
}

/// The exact projection with a chosen walk and instructions (for the
/// benchmark's side-by-side figure and the tests that compare the walks).
#[doc(hidden)]
pub fn project_cells_walk(
    field: &Volume,
    weight: Option<&Volume>,
    lens: &dyn Lens,
    rect: PixelRect,
    walk: Walk,
    simd: Simd,
) -> Vec<[f64; 2]> {
    let mut out = vec![[0.0f64; 2]; rect.area()];
    if !rect.is_empty() {
        project_cells_by(field, weight, lens, rect, &mut out, walk, simd.project);
    }
    out
}

fn project_cells_by(
    field: &Volume,
    weight: Option<&Volume>,
    lens: &dyn Lens,
    rect: PixelRect,
    out: &mut [[f64; 2]],
    walk: Walk,
    simd: ProjSimd,
) {
    let lat = &field.tree.lattice;
    let widths = (field.tree.fine_per_cell.iter())
        .map(|&f| {
            let h = [0, 1, 2].map(|a| f as f64 * lat.fine_width[a]);
            (h, h.map(|x| 1.0 / x))
        })
        .collect();
    if walk == Walk::Packets {
        // Where rays go one by one: the slab walk with AVX-512, else cells.
        #[cfg(target_arch = "x86_64")]
        let single = if simd == ProjSimd::Avx512 { Walk::Slabs } else { Walk::Cells };
        #[cfg(not(target_arch = "x86_64"))]
        let single = Walk::Cells;
        let job = ProjRow { field, weight, lens, rect, walk: single, widths };
        if !packets::project(&job, out, simd) {
            project_cells_by(field, weight, lens, rect, out, single, simd);
        }
        return;
    }
    let job = ProjRow { field, weight, lens, rect, walk, widths };
    out.par_chunks_mut(rect.w * TILE_ROWS).enumerate().for_each(|(t, rows)| {
        if crate::interrupt::requested() {
            return;
        }
        tile_segments(rows, rect.w, t, |r, c0, seg| match simd {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `SimdChoice::resolve` checked that the CPU has these
            // instructions.
            ProjSimd::Avx512 => unsafe { project_row_avx512(&job, r, c0, seg) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            ProjSimd::Avx2 => unsafe { project_row_avx2(&job, r, c0, seg) },
            ProjSimd::Baseline => project_row::<0>(&job, r, c0, seg),
        })
    });
}

pub(super) struct ProjRow<'a> {
    pub(super) field: &'a Volume,
    pub(super) weight: Option<&'a Volume>,
    pub(super) lens: &'a dyn Lens,
    pub(super) rect: PixelRect,
    pub(super) walk: Walk,
    /// Per level: cell widths and their inverses (code length).
    pub(super) widths: Vec<([f64; 3], [f64; 3])>,
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
unsafe fn project_row_avx512(job: &ProjRow, r: usize, col0: usize, row: &mut [[f64; 2]]) {
    project_row::<2>(job, r, col0, row)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn project_row_avx2(job: &ProjRow, r: usize, col0: usize, row: &mut [[f64; 2]]) {
    project_row::<1>(job, r, col0, row)
}

/// One row of the exact projection; `L`: 0 portable, 1 AVX2, 2 AVX-512
/// (the full slabs 8 at a time).
#[inline(always)]
pub(super) fn project_row<const L: u8>(job: &ProjRow, r: usize, col0: usize, row: &mut [[f64; 2]]) {
    let ProjRow { field, lens, rect, .. } = *job;
    let counted = job.counted();
    for (c, px) in row.iter_mut().enumerate() {
        let ray = RayWalk::new(&field.tree, lens, rect.y0 + r, rect.x0 + col0 + c);
        let (mut num, mut den) = (0.0f64, 0.0f64);
        for (b, t0, t1) in ray.bricks() {
            let (bn, bd) = brick_sums::<L>(job, job.walk, counted, b, &ray, t0, t1);
            num += bn;
            den += bd;
        }
        *px = [num, den];
    }
}

impl ProjRow<'_> {
    /// Whether every brick's non-finite values were counted when it was
    /// built (of the field and the weight).
    pub(super) fn counted(&self) -> bool {
        self.field.options.contents.stats && self.weight.is_none_or(|w| w.options.contents.stats)
    }
}

/// One ray's `(sum f w dl, sum w dl)` over `[t0, t1]` in brick `b`, by
/// `walk` (`Cells` or `Slabs`); `counted`: [`ProjRow::counted`]; `ray`
/// walks the field's kd-tree.
#[inline(always)]
pub(super) fn brick_sums<const L: u8>(
    job: &ProjRow,
    walk: Walk,
    counted: bool,
    b: usize,
    ray: &RayWalk,
    t0: f64,
    t1: f64,
) -> (f64, f64) {
    let tree = &job.field.tree;
    let info = &tree.bricks[b];
    let f = &job.field.data[b];
    let (n0, n1) = (info.cells.extent(0) as usize, info.cells.extent(1) as usize);
    let cells = &f.cells[..];
    // Brick-local sums: they stay in registers along the march.
    let (mut bn, mut bd) = (0.0f64, 0.0f64);
    match job.weight.map(|w| &w.data[b]) {
        None if counted && f.nonfinite == 0 => {
            let slabs =
                (walk == Walk::Slabs).then(|| brick_slabs(tree, info, &ray.ray, ray.inv_d, &job.widths, t0, t1));
            match slabs.flatten() {
                Some(sl) => {
                    bn += slab_sum::<L>(&sl, cells);
                    bd += t1 - t0;
                }
                None => {
                    ray.cells(b, t0, t1, |cell, ta, tb| {
                        let dl = tb - ta;
                        bn += cells[cell[0] + n0 * (cell[1] + n1 * cell[2])] as f64 * dl;
                        bd += dl;
                        true
                    });
                }
            }
        }
        None => {
            ray.cells(b, t0, t1, |cell, ta, tb| {
                let v = cells[cell[0] + n0 * (cell[1] + n1 * cell[2])];
                if v.is_finite() {
                    let dl = tb - ta;
                    bn += v as f64 * dl;
                    bd += dl;
                }
                true
            });
        }
        Some(w) => {
            let wc = &w.cells[..];
            // The slab walk where neither brick has a non-finite
            // value (AVX-512 only: its lanes gather both fields).
            #[cfg(target_arch = "x86_64")]
            if L == 2
                && walk == Walk::Slabs
                && counted
                && f.nonfinite == 0
                && w.nonfinite == 0
                && wc.len() == cells.len()
                && cells.len() <= i32::MAX as usize
            {
                if let Some(sl) = brick_slabs(tree, info, &ray.ray, ray.inv_d, &job.widths, t0, t1) {
                    // SAFETY: L = 2 only in the AVX-512 instance
                    // (`SimdChoice::resolve` checked the CPU).
                    return unsafe { super::slabs::avx512::slab_lanes_weighted(&sl, cells, wc) };
                }
            }
            ray.cells(b, t0, t1, |cell, ta, tb| {
                let i = cell[0] + n0 * (cell[1] + n1 * cell[2]);
                let (v, wv) = (cells[i], wc[i]);
                if v.is_finite() && wv.is_finite() {
                    let wdl = wv as f64 * (tb - ta);
                    bn += v as f64 * wdl;
                    bd += wdl;
                }
                true
            });
        }
    }
    (bn, bd)
}
