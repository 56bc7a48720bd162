//! The brick-and-cell walk: a ray visits the kd-tree's bricks front to
//! back and, in each, the cells it crosses ([`RayWalk`]), every cell plane's
//! crossing computed from the global lattice; the geometry of a crossing
//! ([`BrickGeometry`], [`crossing`]); and the order rays are taken in
//! (tiles of neighbouring rays, [`tile_segments`]).

use crate::camera::{Lens, PixelRect, Ray};
use crate::kdtree::{BrickInfo, BricksAlong, KdTree};
use crate::volume::{BrickData, Volume};
use glam::DVec3;
use rayon::prelude::*;

/// How a brick's vertex values meet the transfer function's support.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Coverage {
    /// Every value lies outside: the brick is skipped.
    Empty,
    /// Every value lies inside: no per-cell test.
    Full,
    /// Cells are tested one by one (their 8 corners' range).
    Partial,
}

/// The rows and columns of a ray-casting task's tiles ([`tile_segments`]).
pub(super) const TILE_ROWS: usize = 16;
pub(super) const TILE_COLS: usize = 32;

/// One task's rows of an image `w` pixels wide (task `t` of
/// `par_chunks_mut(w * TILE_ROWS)`), TILE_COLS columns at a time, so
/// neighbouring rays (which read the same cells) run close together and find
/// them in cache: `f(row within the image rectangle, first column, pixels)`.
#[inline(always)]
pub(super) fn tile_segments<P>(rows: &mut [P], w: usize, t: usize, mut f: impl FnMut(usize, usize, &mut [P])) {
    for c0 in (0..w).step_by(TILE_COLS) {
        let c1 = (c0 + TILE_COLS).min(w);
        for rr in 0..rows.len() / w {
            f(t * TILE_ROWS + rr, c0, &mut rows[rr * w + c0..rr * w + c1]);
        }
    }
}

/// A cell's 8 vertex values (order 000, 100, 010, 110, 001, 101, 011, 111).
#[inline(always)]
pub(super) fn corners(data: &BrickData, g: &BrickGeometry, base: usize) -> [f32; 8] {
    let (sx, sy) = (g.sx, g.sy);
    // One check for the cell's far corner, not one per corner.
    let v = &data.verts[base..base + sy + sx + 2];
    // SAFETY: every index is below the slice's length, sy + sx + 2.
    unsafe { [0, 1, sx, sx + 1, sy, sy + 1, sy + sx, sy + sx + 1].map(|i| *v.get_unchecked(i)) }
}

#[inline(always)]
pub(super) fn range8(c: &[f64; 8]) -> (f64, f64) {
    let mut lo = c[0];
    let mut hi = c[0];
    for &x in &c[1..] {
        lo = fmin(lo, x);
        hi = if x > hi { x } else { hi };
    }
    (lo, hi)
}

/// One cell crossing: the interpolated value at sample 0 and its first,
/// second and third forward differences (the interpolant is a cubic along
/// the ray); `ds` is the path length per sample.
#[derive(Clone, Copy)]
pub(super) struct Crossing {
    pub(super) a: [f64; 4],
    pub(super) ds: f64,
    /// Where the crossing starts along the ray (orders line events).
    pub(super) t0: f64,
}

/// One ray's brick-and-cell walk, the one every integrator plugs into (the
/// emission kernel, the multivariate one, the projections, the crossing
/// count): the bricks of `tree` the ray crosses, front to back, with the
/// ray's parameter interval in each ([`RayWalk::bricks`]), and in a brick
/// the cells it crosses ([`RayWalk::cells`]); [`RayWalk::walk`] is both.
#[derive(Clone, Copy)]
pub(super) struct RayWalk<'a> {
    pub(super) tree: &'a KdTree,
    pub(super) ray: Ray,
    /// `1 / ray.dir`.
    pub(super) inv_d: DVec3,
}

impl<'a> RayWalk<'a> {
    /// The walk of the ray through pixel `(row, col)` of `lens`.
    #[inline(always)]
    pub(super) fn new(tree: &'a KdTree, lens: &dyn Lens, row: usize, col: usize) -> Self {
        let ray = lens.ray(row, col);
        RayWalk { tree, ray, inv_d: DVec3::ONE / ray.dir }
    }

    /// The bricks the ray crosses in `[t_min, t_max]`, front to back, with
    /// the parameter interval in each (an iterator, so the caller's
    /// per-brick work is its own code, compiled with its instruction set).
    #[inline(always)]
    pub(super) fn bricks(&self) -> BricksAlong<'a> {
        let r = &self.ray;
        self.tree.bricks_along(r.origin, r.dir, self.inv_d, r.t_min, r.t_max)
    }

    /// What the ray needs of brick `b` to sample its cells' vertex values.
    #[inline(always)]
    pub(super) fn geometry(&self, b: usize) -> BrickGeometry {
        BrickGeometry::new(self.tree, &self.tree.bricks[b], self.ray.origin, self.ray.dir)
    }

    /// The cells of brick `b` the ray crosses in `[t0, t1]`, front to back:
    /// `visit(local cell index, ta, tb)` per crossing until it returns
    /// false (then false: the ray was stopped).
    #[inline(always)]
    pub(super) fn cells(&self, b: usize, t0: f64, t1: f64, visit: impl FnMut([usize; 3], f64, f64) -> bool) -> bool {
        let r = &self.ray;
        march_while(self.tree, &self.tree.bricks[b], r.origin, r.dir, self.inv_d, t0, t1, visit)
    }

    /// The whole walk: per brick `b` crossed in `[t0, t1]`, `enter(b, t0,
    /// t1)` gives what its cells need (`None`: the brick is skipped), then
    /// `visit(that, b, cell, ta, tb)` per cell crossing, until it returns
    /// false (then false: the ray was stopped).
    #[inline(always)]
    pub(super) fn walk<S>(
        &self,
        mut enter: impl FnMut(usize, f64, f64) -> Option<S>,
        mut visit: impl FnMut(&S, usize, [usize; 3], f64, f64) -> bool,
    ) -> bool {
        for (b, t0, t1) in self.bricks() {
            if let Some(s) = enter(b, t0, t1) {
                if !self.cells(b, t0, t1, |cell, ta, tb| visit(&s, b, cell, ta, tb)) {
                    return false;
                }
            }
        }
        true
    }
}

/// Step through the cells of one brick for `t` in `[ta, tb]`, calling
/// `visit(local cell index, t0, t1)` for every crossing, front to back,
/// until it returns false (then false).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn march_while(
    tree: &KdTree,
    b: &BrickInfo,
    o: DVec3,
    d: DVec3,
    inv_d: DVec3,
    ta: f64,
    tb: f64,
    mut visit: impl FnMut([usize; 3], f64, f64) -> bool,
) -> bool {
    let f = tree.fine_per_cell[b.level as usize];
    let lat = &tree.lattice;
    let n = [0, 1, 2].map(|a| b.cells.extent(a));
    let plane = |a: usize, i: i64| lat.plane(a, (b.cells.lo[a] + i) * f);
    let (mut idx, mut t_next, step) = march_init(tree, b, o, d, inv_d, ta);
    let mut t = ta;
    loop {
        let t1 = fmin(fmin(t_next[0], t_next[1]), fmin(t_next[2], tb));
        if t1 > t && !visit([idx[0] as usize, idx[1] as usize, idx[2] as usize], t, t1) {
            return false;
        }
        if t1 >= tb {
            return true;
        }
        for a in 0..3 {
            if t_next[a] == t1 {
                idx[a] += step[a];
                if idx[a] < 0 || idx[a] >= n[a] {
                    return true;
                }
                t_next[a] = if step[a] > 0 {
                    (plane(a, idx[a] + 1) - o[a]) * inv_d[a]
                } else {
                    (plane(a, idx[a]) - o[a]) * inv_d[a]
                };
            }
        }
        t = t1;
    }
}

/// Where a ray entering brick `b` at `ta` starts its cell walk: the cell
/// (clamped into the brick), the parameter of the next cell plane on each
/// axis (infinite on an axis it does not move along) and the step on each.
#[inline(always)]
pub(super) fn march_init(
    tree: &KdTree,
    b: &BrickInfo,
    o: DVec3,
    d: DVec3,
    inv_d: DVec3,
    ta: f64,
) -> ([i64; 3], [f64; 3], [i64; 3]) {
    let f = tree.fine_per_cell[b.level as usize];
    let lat = &tree.lattice;
    let n = [0, 1, 2].map(|a| b.cells.extent(a));
    let plane = |a: usize, i: i64| lat.plane(a, (b.cells.lo[a] + i) * f);
    let mut idx = [0i64; 3];
    let mut t_next = [f64::INFINITY; 3];
    let mut step = [0i64; 3];
    for a in 0..3 {
        let h = f as f64 * lat.fine_width[a];
        let p = o[a] + ta * d[a];
        let mut i = ((p - plane(a, 0)) / h).floor() as i64;
        i = i.clamp(0, n[a] - 1);
        if d[a] > 0.0 {
            step[a] = 1;
            let mut tn = (plane(a, i + 1) - o[a]) * inv_d[a];
            while tn <= ta && i < n[a] - 1 {
                i += 1;
                tn = (plane(a, i + 1) - o[a]) * inv_d[a];
            }
            t_next[a] = tn;
        } else if d[a] < 0.0 {
            step[a] = -1;
            let mut tn = (plane(a, i) - o[a]) * inv_d[a];
            while tn <= ta && i > 0 {
                i -= 1;
                tn = (plane(a, i) - o[a]) * inv_d[a];
            }
            t_next[a] = tn;
        }
        idx[a] = i;
    }
    (idx, t_next, step)
}

/// What one ray needs of one brick: vertex strides and the linear map from
/// the ray parameter to fractional cell coordinates, `frac = a + t * bd`.
pub(super) struct BrickGeometry {
    pub(super) sx: usize,
    pub(super) sy: usize,
    /// Inverse cell widths (code length).
    pub(super) ih: [f64; 3],
    /// Lower corner of the brick's cell (0, 0, 0) mapped: (o - lo) / h.
    pub(super) a0: [f64; 3],
    pub(super) bd: [f64; 3],
}

impl BrickGeometry {
    /// [`BrickGeometry::new`] with the inverse cell widths of the brick's
    /// level given (the same values, computed once per image).
    #[inline(always)]
    pub(super) fn with_widths(tree: &KdTree, b: &BrickInfo, o: DVec3, d: DVec3, ih: [f64; 3]) -> Self {
        let f = tree.fine_per_cell[b.level as usize];
        let lat = &tree.lattice;
        let mut a0 = [0.0; 3];
        let mut bd = [0.0; 3];
        for ax in 0..3 {
            a0[ax] = (o[ax] - lat.plane(ax, b.cells.lo[ax] * f)) * ih[ax];
            bd[ax] = d[ax] * ih[ax];
        }
        let nx = b.cells.extent(0) as usize + 1;
        let ny = b.cells.extent(1) as usize + 1;
        BrickGeometry { sx: nx, sy: nx * ny, ih, a0, bd }
    }

    #[inline(always)]
    pub(super) fn new(tree: &KdTree, b: &BrickInfo, o: DVec3, d: DVec3) -> Self {
        let f = tree.fine_per_cell[b.level as usize] as f64;
        let ih = [0, 1, 2].map(|ax| 1.0 / (f * tree.lattice.fine_width[ax]));
        Self::with_widths(tree, b, o, d, ih)
    }
}

#[inline(always)]
pub(super) fn crossing(
    data: &BrickData,
    g: &BrickGeometry,
    cell: [usize; 3],
    t0: f64,
    t1: f64,
    inv_ns: f64,
    inv_unit: f64,
) -> Crossing {
    let base = cell[0] + g.sx * cell[1] + g.sy * cell[2];
    let v = &data.verts[base..base + g.sy + g.sx + 2];
    let (sx, sy) = (g.sx, g.sy);
    let c000 = v[0] as f64;
    let c100 = v[1] as f64;
    let c010 = v[sx] as f64;
    let c110 = v[sx + 1] as f64;
    let c001 = v[sy] as f64;
    let c101 = v[sy + 1] as f64;
    let c011 = v[sy + sx] as f64;
    let c111 = v[sy + sx + 1] as f64;
    let dt = (t1 - t0) * inv_ns;
    // Fractional coordinates of sample u: p + q u, sample u at t0 + (u + 1/2) dt.
    let tm = t0 + 0.5 * dt;
    let p = [0, 1, 2].map(|a| g.a0[a] - cell[a] as f64 + tm * g.bd[a]);
    let q = [0, 1, 2].map(|a| dt * g.bd[a]);
    let tri = |u: f64| {
        let (fx, fy, fz) = (p[0] + u * q[0], p[1] + u * q[1], p[2] + u * q[2]);
        let c00 = c000 + (c100 - c000) * fx;
        let c10 = c010 + (c110 - c010) * fx;
        let c01 = c001 + (c101 - c001) * fx;
        let c11 = c011 + (c111 - c011) * fx;
        let c0 = c00 + (c10 - c00) * fy;
        let c1 = c01 + (c11 - c01) * fy;
        c0 + (c1 - c0) * fz
    };
    // Along the ray the interpolant is a cubic in u: its value at u = 0 and
    // forward differences from the values at u = 0..3.
    let (v0, v1, v2, v3) = (tri(0.0), tri(1.0), tri(2.0), tri(3.0));
    Crossing { a: [v0, v1 - v0, v2 - 2.0 * v1 + v0, v3 - 3.0 * v2 + 3.0 * v1 - v0], ds: dt * inv_unit, t0 }
}

/// Cell crossings per pixel over `rect` (for sample counts in benchmarks:
/// a render takes `samples_per_cell` samples per crossing).
pub fn count_crossings(volume: &Volume, lens: &dyn Lens, rect: PixelRect) -> u64 {
    (0..rect.h)
        .into_par_iter()
        .map(|r| {
            let mut n = 0u64;
            for c in 0..rect.w {
                RayWalk::new(&volume.tree, lens, rect.y0 + r, rect.x0 + c).walk(
                    |_, _, _| Some(()),
                    |_, _, _, _, _| {
                        n += 1;
                        true
                    },
                );
            }
            n
        })
        .sum()
}

#[inline(always)]
fn fmin(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}
