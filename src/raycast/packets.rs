//! The exact projection of a plane-parallel view brick by brick
//! ([`Walk::Packets`](super::Walk::Packets)): all rays share one direction, so what a ray needs
//! of a brick (its dominant axis, strides, rates and the slab geometry) is
//! the same for every ray and is worked out once per image, and no ray
//! walks the kd-tree.
//!
//! The image rectangle is cut into sub-tiles of [`TILE_ROWS`] x
//! [`SUB_COLS`] pixels. Each brick is listed on the sub-tiles its
//! footprint covers, in brick order, so a pixel adds its bricks in one
//! fixed order whatever the thread count. In a sub-tile, rows of up to 8
//! rays go through a brick together, one ray per lane of a 512-bit
//! register (AVX-512): each lane clips its ray to the brick's box, and the
//! packet steps through the slabs of the dominant axis that any of its
//! rays crosses. Per lane, slab `k` is the piece of the ray between the
//! slab's faces and the ray's own entry and exit, so the pieces where a ray
//! enters and leaves are slabs like the others; the slab formula is
//! [`slab_sum`](super::slab_sum)'s, in lengths. Bricks the lanes cannot
//! take (non-finite values, or no AVX-512) are summed ray by ray with the
//! same per-brick code as the ray-by-ray walk, over the same intervals.

use super::project::{brick_sums, project_row, ProjRow};
use super::simd::ProjSimd;
use super::slabs::dominant_axis;
use super::walk::{RayWalk, TILE_ROWS};
use crate::camera::{Lens, PixelRect, Ray};
use glam::DVec3;
use rayon::prelude::*;

/// Columns of a sub-tile.
pub(super) const SUB_COLS: usize = 64;

/// Sub-tiles of a rectangle and the bricks listed on each.
pub(super) struct Bins {
    /// Per sub-tile (row of sub-tiles first), the bricks whose footprint
    /// covers it, in the order `order` gave them.
    pub(super) bins: Vec<Vec<u32>>,
    /// Per brick, its footprint in the rectangle's coordinates: columns
    /// `x0..x1`, rows `y0..y1` (empty where it misses the rectangle).
    pub(super) feet: Vec<(usize, usize, usize, usize)>,
    /// Sub-tiles across.
    pub(super) ntx: usize,
}

impl Bins {
    /// The bricks of `order` binned by their footprints through `lens`
    /// on the sub-tiles of `rect` ([`TILE_ROWS`] x [`SUB_COLS`] pixels).
    pub(super) fn new(
        tree: &crate::kdtree::KdTree,
        lens: &dyn Lens,
        rect: PixelRect,
        order: impl Iterator<Item = usize>,
    ) -> Bins {
        let (nty, ntx) = (rect.h.div_ceil(TILE_ROWS), rect.w.div_ceil(SUB_COLS));
        let mut bins: Vec<Vec<u32>> = vec![Vec::new(); nty * ntx];
        let mut feet = vec![(0, 0, 0, 0); tree.bricks.len()];
        for b in order {
            let (lo, hi) = tree.brick_bounds(&tree.bricks[b]);
            let fp = lens.footprint(lo, hi).intersect(&rect);
            let (x0, y0) = (fp.x0.saturating_sub(rect.x0), fp.y0.saturating_sub(rect.y0));
            feet[b] = (x0, x0 + fp.w, y0, y0 + fp.h);
            if fp.is_empty() {
                continue;
            }
            for ty in y0 / TILE_ROWS..=(y0 + fp.h - 1) / TILE_ROWS {
                for tx in x0 / SUB_COLS..=(x0 + fp.w - 1) / SUB_COLS {
                    bins[ty * ntx + tx].push(b as u32);
                }
            }
        }
        Bins { bins, feet, ntx }
    }
}

/// What every ray of the view needs of one brick.
struct Beam {
    /// The brick's box (code length): rays are clipped to it as the
    /// kd-tree's traversal clips them at its split planes.
    lo: [f64; 3],
    hi: [f64; 3],
    /// The rays' direction and its inverse.
    dir: [f64; 3],
    inv_d: [f64; 3],
    /// Inverse cell widths and the direction in cell units.
    ih: [f64; 3],
    bd: [f64; 3],
    /// The dominant axis and the other two.
    m: usize,
    u: usize,
    v: usize,
    /// `1 / bd[m]` (from the ray's inverse direction, as the slab walk).
    inv: f64,
    /// +1 or -1: the direction along `m`.
    kstep: f64,
    /// The other axes' rates per unit of `m` and their inverses (0 where the
    /// rate is 0).
    r: [f64; 2],
    inv_r: [f64; 2],
    /// Cells along `m`, `u`, `v`, and their index strides.
    n: [i64; 3],
    stride: [i64; 3],
    /// Path length per unit of `m`.
    dt: f64,
    /// Which of `u` (false) and `v` (true) is x, whose cells are adjacent
    /// in memory (None: neither, `m` is x): a packet's cells in a slab are
    /// then read as rows along it (see `avx512::packet`).
    rows_along_v: Option<bool>,
    /// Whether the lanes take this brick (else: ray by ray).
    lanes: bool,
    /// Packets of 4 x 2 pixels, not 8 x 1: where 8 pixels of a row span
    /// an eighth of a cell or more, the squarer packet keeps the cells its
    /// lanes meet in a slab within the row window.
    square: bool,
}

impl Beam {
    fn new(job: &ProjRow, b: usize, d: DVec3, inv_d: DVec3, counted: bool) -> Beam {
        let pixel = job.lens.pixel_size(0.0);
        let tree = &job.field.tree;
        let info = &tree.bricks[b];
        let (lo, hi) = tree.brick_bounds(info);
        let (h, ih) = job.widths[info.level as usize];
        let bd = [0, 1, 2].map(|a| d[a] * ih[a]);
        let m = dominant_axis(bd);
        let (u, v) = ((m + 1) % 3, (m + 2) % 3);
        let inv = inv_d[m] * h[m];
        let ext = [0, 1, 2].map(|a| info.cells.extent(a));
        let stride_of = |a: usize| [1, ext[0], ext[0] * ext[1]][a];
        let f = &job.field.data[b];
        let weight_ok = job.weight.is_none_or(|w| {
            let w = &w.data[b];
            w.nonfinite == 0 && w.cells.len() == f.cells.len()
        });
        Beam {
            lo: lo.to_array(),
            hi: hi.to_array(),
            dir: d.to_array(),
            inv_d: inv_d.to_array(),
            ih,
            bd,
            m,
            u,
            v,
            inv,
            kstep: if bd[m] > 0.0 { 1.0 } else { -1.0 },
            r: [u, v].map(|a| bd[a] * inv),
            inv_r: [u, v].map(|a| if bd[a] != 0.0 { bd[m] * inv_d[a] * h[a] } else { 0.0 }),
            n: [ext[m], ext[u], ext[v]],
            stride: [stride_of(m), stride_of(u), stride_of(v)],
            dt: inv.abs(),
            rows_along_v: if u == 0 {
                Some(false)
            } else if v == 0 {
                Some(true)
            } else {
                None
            },
            square: pixel * ih.iter().fold(0.0f64, |m, &x| m.max(x)) >= 0.125,
            lanes: counted
                && f.nonfinite == 0
                && weight_ok
                && bd[m] != 0.0
                && bd[m].is_finite()
                && !f.cells.is_empty()
                && f.cells.len() <= i32::MAX as usize,
        }
    }

    /// The ray's parameter interval in the brick (empty if `t1 <= t0`).
    #[inline(always)]
    fn clip(&self, o: [f64; 3], t0: f64, t1: f64) -> (f64, f64) {
        let (mut t0, mut t1) = (t0, t1);
        let (d, inv_d) = (self.dir, self.inv_d);
        for a in 0..3 {
            if d[a] == 0.0 {
                if o[a] < self.lo[a] || o[a] >= self.hi[a] {
                    return (0.0, 0.0);
                }
            } else {
                let (ta, tb) = ((self.lo[a] - o[a]) * inv_d[a], (self.hi[a] - o[a]) * inv_d[a]);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        (t0, t1)
    }
}

/// One sub-tile's rays, by component (lane loads).
struct Rays {
    o: [Vec<f64>; 3],
    t0: Vec<f64>,
    t1: Vec<f64>,
}

/// The exact projection of `job.rect` into `out`, brick by brick; false
/// (nothing written) if the lens has no common direction.
pub(super) fn project(job: &ProjRow, out: &mut [[f64; 2]], simd: ProjSimd) -> bool {
    let rect = job.rect;
    if job.lens.common_direction().is_none() || rect.is_empty() {
        return false;
    }
    // The direction as the rays carry it; a sub-tile with another one goes
    // ray by ray.
    let d = job.lens.ray(rect.y0, rect.x0).dir;
    let inv_d = DVec3::ONE / d;
    let tree = &job.field.tree;
    let counted = job.counted();
    let beams = (0..tree.bricks.len()).map(|b| Beam::new(job, b, d, inv_d, counted)).collect();
    let Bins { bins, feet, ntx } = Bins::new(tree, job.lens, rect, 0..tree.bricks.len());
    let plan = Plan { job, d, inv_d, counted, beams, feet, bins, ntx };
    out.par_chunks_mut(rect.w * TILE_ROWS).enumerate().for_each(|(ty, rows)| match simd {
        _ if crate::interrupt::requested() => {}
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `SimdChoice::resolve` checked that the CPU has these instructions.
        ProjSimd::Avx512 => unsafe { tile_row_avx512(&plan, ty, rows) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        ProjSimd::Avx2 => unsafe { tile_row_avx2(&plan, ty, rows) },
        ProjSimd::Baseline => tile_row::<0>(&plan, ty, rows),
    });
    true
}

/// What every task shares: the bricks' constants, their footprints (in the
/// rectangle's coordinates: columns, then rows, each `lo..hi`) and the
/// bricks listed per sub-tile.
struct Plan<'a> {
    job: &'a ProjRow<'a>,
    d: DVec3,
    inv_d: DVec3,
    counted: bool,
    beams: Vec<Beam>,
    feet: Vec<(usize, usize, usize, usize)>,
    bins: Vec<Vec<u32>>,
    ntx: usize,
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
unsafe fn tile_row_avx512(plan: &Plan, ty: usize, rows: &mut [[f64; 2]]) {
    tile_row::<2>(plan, ty, rows)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn tile_row_avx2(plan: &Plan, ty: usize, rows: &mut [[f64; 2]]) {
    tile_row::<1>(plan, ty, rows)
}

/// A packet's two halves (lanes 0-3 and 4-7): their first rays in the
/// sub-tile, their pixel counts and their pixels.
type Packet<'a> = ([usize; 2], [usize; 2], [&'a mut [[f64; 2]]; 2]);

/// One task: rows `ty * TILE_ROWS..` of the rectangle (`rows`), sub-tile
/// by sub-tile.
#[inline(always)]
fn tile_row<const L: u8>(plan: &Plan, ty: usize, rows: &mut [[f64; 2]]) {
    let job = plan.job;
    let w = job.rect.w;
    let nrows = rows.len() / w;
    // Written before it is read: a fresh zeroed buffer's first touch is
    // then a write (a read first maps the shared zero page, and the write
    // after it costs a second fault and a TLB shoot-down on every core).
    rows.fill([0.0; 2]);
    let mut rays = Rays {
        o: std::array::from_fn(|_| vec![0.0; TILE_ROWS * SUB_COLS]),
        t0: vec![0.0; TILE_ROWS * SUB_COLS],
        t1: vec![0.0; TILE_ROWS * SUB_COLS],
    };
    for tx in 0..plan.ntx {
        let bricks = &plan.bins[ty * plan.ntx + tx];
        let (c0, c1) = (tx * SUB_COLS, ((tx + 1) * SUB_COLS).min(w));
        let mut same = true;
        for rr in 0..nrows {
            for c in c0..c1 {
                let ray = job.lens.ray(job.rect.y0 + ty * TILE_ROWS + rr, job.rect.x0 + c);
                same &= ray.dir == plan.d;
                let i = rr * SUB_COLS + c - c0;
                for a in 0..3 {
                    rays.o[a][i] = ray.origin[a];
                }
                (rays.t0[i], rays.t1[i]) = (ray.t_min, ray.t_max);
            }
        }
        if !same {
            for rr in 0..nrows {
                project_row::<L>(job, ty * TILE_ROWS + rr, c0, &mut rows[rr * w + c0..rr * w + c1]);
            }
            continue;
        }
        for &b in bricks {
            let b = b as usize;
            let beam = &plan.beams[b];
            let (x0, x1, y0, y1) = plan.feet[b];
            let (xa, xb) = (x0.max(c0), x1.min(c1));
            let (ya, yb) = (y0.max(ty * TILE_ROWS), y1.min(ty * TILE_ROWS + nrows));
            #[cfg(target_arch = "x86_64")]
            if L == 2 && beam.lanes {
                let data = &job.field.data[b].cells[..];
                let wdata = job.weight.map_or(&[][..], |wv| &wv.data[b].cells[..]);
                let kernel =
                    if job.weight.is_some() { avx512::kernel::<true>(beam) } else { avx512::kernel::<false>(beam) };
                // Rows y and y + 1 (4 x 2 packets) or y alone (8 x 1).
                let tall = if beam.square { 2 } else { 1 };
                let wide = 8 / tall;
                for y in (ya..yb).step_by(tall) {
                    let rr = y - ty * TILE_ROWS;
                    let two = tall == 2 && y + 1 < yb;
                    let (px, below) = rows[rr * w..].split_at_mut(w);
                    let at = rr * SUB_COLS - c0;
                    let mut x = xa;
                    while x < xb {
                        let k = (xb - x).min(wide);
                        // Lanes 0-3 and 4-7: the next 4 pixels of this row,
                        // or the same 4 of the row below.
                        let (lanes, k2, out): Packet = if tall == 2 {
                            let (k1, down) = if two { (k, &mut below[x..x + k]) } else { (0, &mut [][..]) };
                            ([at + x, at + SUB_COLS + x], [k, k1], [&mut px[x..x + k], down])
                        } else {
                            let (a, b) = px[x..x + k].split_at_mut(k.min(4));
                            ([at + x, at + x + 4], [k.min(4), k - k.min(4)], [a, b])
                        };
                        // SAFETY: L = 2 only in the AVX-512 instance; the
                        // lanes read rays of the sub-tile only.
                        unsafe { kernel(beam, &rays, lanes, k2, (data, wdata), out) };
                        x += k;
                    }
                }
                continue;
            }
            // Ray by ray, with the walk the ray-by-ray projection uses on
            // this CPU.
            for y in ya..yb {
                let rr = y - ty * TILE_ROWS;
                let px = &mut rows[rr * w..(rr + 1) * w];
                let at = rr * SUB_COLS - c0;
                for (x, p) in (xa..xb).zip(&mut px[xa..xb]) {
                    let i = at + x;
                    let o = [rays.o[0][i], rays.o[1][i], rays.o[2][i]];
                    let (t0, t1) = beam.clip(o, rays.t0[i], rays.t1[i]);
                    if t1 > t0 {
                        let ray =
                            Ray { origin: DVec3::from_array(o), dir: plan.d, t_min: rays.t0[i], t_max: rays.t1[i] };
                        let ray = RayWalk { tree: &job.field.tree, ray, inv_d: plan.inv_d };
                        let (bn, bd) = brick_sums::<L>(job, job.walk, plan.counted, b, &ray, t0, t1);
                        p[0] += bn;
                        p[1] += bd;
                    }
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::super::slabs::avx512::{add_piece, piece, Side};
    use super::{Beam, Rays};
    use std::arch::x86_64::*;

    /// [`packet`] for a brick: its instance for the directions the rays
    /// move in on the other two axes, weighted (`W`) or not.
    pub(super) type Kernel = unsafe fn(&Beam, &Rays, [usize; 2], [usize; 2], (&[f32], &[f32]), [&mut [[f64; 2]]; 2]);

    pub(super) fn kernel<const W: bool>(bm: &Beam) -> Kernel {
        // As `Side::new` gives them.
        let sign = |x: f64| (x > 0.0) as i8 - (x < 0.0) as i8;
        match (sign(bm.r[0] * bm.kstep), sign(bm.r[1] * bm.kstep)) {
            (1, 1) => packet::<W, 1, 1>,
            (1, -1) => packet::<W, 1, -1>,
            (1, _) => packet::<W, 1, 0>,
            (-1, 1) => packet::<W, -1, 1>,
            (-1, -1) => packet::<W, -1, -1>,
            (-1, _) => packet::<W, -1, 0>,
            (_, 1) => packet::<W, 0, 1>,
            (_, -1) => packet::<W, 0, -1>,
            _ => packet::<W, 0, 0>,
        }
    }

    /// Rays `at[h]..at[h] + k[h]` (k[h] <= 4) in lanes `4h..`, through one
    /// brick: their `(sum f w dl, sum w dl)` added to `out[h]`. `DU`, `DV`: the direction
    /// all rays move in on the other two axes.
    #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
    pub(super) unsafe fn packet<const W: bool, const DU: i8, const DV: i8>(
        bm: &Beam,
        rays: &Rays,
        at: [usize; 2],
        k: [usize; 2],
        data: (&[f32], &[f32]),
        out: [&mut [[f64; 2]]; 2],
    ) {
        let set = _mm512_set1_pd;
        let (v0, v1) = (((1u32 << k[0]) - 1) as u8, ((1u32 << k[1]) - 1) as u8);
        let valid: u8 = v0 | (v1 << 4);
        let ld = |v: &[f64]| {
            let p = v.as_ptr();
            _mm512_mask_loadu_pd(
                _mm512_maskz_loadu_pd(v0, p.add(at[0])),
                v1 << 4,
                p.wrapping_add(at[1]).wrapping_sub(4),
            )
        };
        let o = [ld(&rays.o[0]), ld(&rays.o[1]), ld(&rays.o[2])];
        let (mut t0, mut t1) = (ld(&rays.t0), ld(&rays.t1));
        let mut live = valid;
        // The clip of `Beam::clip`, per lane.
        for (a, &oa) in o.iter().enumerate() {
            let (lo, hi) = (set(bm.lo[a]), set(bm.hi[a]));
            if bm.dir[a] == 0.0 {
                live &= _mm512_cmp_pd_mask::<_CMP_GE_OQ>(oa, lo) & _mm512_cmp_pd_mask::<_CMP_LT_OQ>(oa, hi);
            } else {
                let inv_d = set(bm.inv_d[a]);
                let ta = _mm512_mul_pd(_mm512_sub_pd(lo, oa), inv_d);
                let tb = _mm512_mul_pd(_mm512_sub_pd(hi, oa), inv_d);
                t0 = _mm512_max_pd(t0, _mm512_min_pd(ta, tb));
                t1 = _mm512_min_pd(t1, _mm512_max_pd(ta, tb));
            }
        }
        live &= _mm512_cmp_pd_mask::<_CMP_GT_OQ>(t1, t0);
        if live == 0 {
            return;
        }
        // Cell coordinates: a = (o - lo) / h; on m, z = a_m + t b_m; on the
        // other axes at m-coordinate z, o' + z r.
        let (m, u, v) = (bm.m, bm.u, bm.v);
        let cell = |a: usize| _mm512_mul_pd(_mm512_sub_pd(o[a], set(bm.lo[a])), set(bm.ih[a]));
        let am = cell(m);
        let bmm = set(bm.bd[m]);
        let z0 = _mm512_add_pd(am, _mm512_mul_pd(t0, bmm));
        let z1 = _mm512_add_pd(am, _mm512_mul_pd(t1, bmm));
        let am_inv = _mm512_mul_pd(am, set(bm.inv));
        let ou = _mm512_sub_pd(cell(u), _mm512_mul_pd(am_inv, set(bm.bd[u])));
        let ov = _mm512_sub_pd(cell(v), _mm512_mul_pd(am_inv, set(bm.bd[v])));
        // The slabs any lane crosses.
        let zlo = _mm512_mask_reduce_min_pd(live, _mm512_min_pd(z0, z1));
        let zhi = _mm512_mask_reduce_max_pd(live, _mm512_max_pd(z0, z1));
        let top = bm.n[0] - 1;
        // Truncation is floor after the clamp (no libm call).
        let klo = (zlo as i64).clamp(0, top);
        let khi = (zhi as i64).clamp(0, top);
        // The live lanes' positions on u and v at m = 0, bounded, and how
        // far a ray moves on each in one slab: the bounds of the cells
        // they can meet in any slab.
        let bounds = |o: __m512d, r: f64| {
            (_mm512_mask_reduce_min_pd(live, o) + r.min(0.0), _mm512_mask_reduce_max_pd(live, o) + r.max(0.0))
        };
        let (bu, bv) = (bounds(ou, bm.r[0]), bounds(ov, bm.r[1]));
        let sx = Side::new(bm.r[0], bm.kstep, bm.inv_r[0], bm.n[1]);
        let sy = Side::new(bm.r[1], bm.kstep, bm.inv_r[1], bm.n[2]);
        let st = bm.stride.map(|x| set(x as f64));
        // Rows along x (p), across them (q): their top cells, the stride
        // across, and the bounds and rates of the lanes' positions on each.
        let rows_axes = bm.rows_along_v.map(|along_v| {
            if along_v {
                (along_v, (bm.n[2] - 1, bm.n[1] - 1), bm.stride[1], (bv, bm.r[1]), (bu, bm.r[0]))
            } else {
                (along_v, (bm.n[1] - 1, bm.n[2] - 1), bm.stride[2], (bu, bm.r[0]), (bv, bm.r[1]))
            }
        });
        let zero = _mm512_setzero_pd();
        let (mut acc, mut acc_w) = (zero, zero);
        for kk in klo..=khi {
            // The slab's faces; the first and last slabs take what rounding
            // leaves of the ray beyond the brick's faces.
            let lower = set(if kk == 0 { f64::NEG_INFINITY } else { kk as f64 });
            let upper = set(if kk == top { f64::INFINITY } else { (kk + 1) as f64 });
            // Entry on m and length travelled along m, per lane.
            let (za, len) = if bm.kstep > 0.0 {
                let za = _mm512_max_pd(lower, z0);
                (za, _mm512_max_pd(_mm512_sub_pd(_mm512_min_pd(upper, z1), za), zero))
            } else {
                let za = _mm512_min_pd(upper, z0);
                (za, _mm512_max_pd(_mm512_sub_pd(za, _mm512_max_pd(lower, z1)), zero))
            };
            let lm = live & _mm512_cmp_pd_mask::<_CMP_GT_OQ>(len, zero);
            if lm == 0 {
                continue;
            }
            let cx = sx.cells_one_way::<DU>(_mm512_fmadd_pd(za, sx.r, ou), len);
            let cy = sy.cells_one_way::<DV>(_mm512_fmadd_pd(za, sy.r, ov), len);
            if let Some((along_v, (top_p, top_q), sq, bp, bq)) = rows_axes {
                // The cells any lane can meet in slab `kk`, along the rows
                // (p0..=p1) and across them (q0..=q1).
                let kf = kk as f64;
                let span = |((lo, hi), r): ((f64, f64), f64), top: i64| {
                    const EPS: f64 = 1e-9;
                    let c = |x: f64| ((x + kf * r).floor() as i64).clamp(0, top);
                    (c(lo - EPS), c(hi + EPS))
                };
                let ((p0, p1), (q0, q1)) = (span(bp, top_p), span(bq, top_q));
                if p1 - p0 < 8 && q1 - q0 < 8 {
                    // 4 rows (two registers) or, where the lanes spread
                    // wider across the rows, 8 (four).
                    let tall = q1 - q0 >= 4;
                    let at0 = kk * bm.stride[0] + q0 * sq + p0;
                    let width = (top_p - p0 + 1).min(8) as u32;
                    let row_mask = ((1u32 << width) - 1) as u16;
                    // Where 8 floats from every row of the window are in
                    // the brick's data, plain loads (masked loads cost far
                    // more here; the floats beyond the brick's rows are
                    // finite and never picked); else masked ones.
                    let last_row = if tall { 7 } else { 3 };
                    let plain = (at0 + last_row * sq + 8) as usize <= data.0.len();
                    let rows = |base: *const f32| {
                        // Rows q0..q0 + 3 or + 7 (those in the brick), two
                        // rows a register.
                        let row = |j: i64| base.wrapping_offset((at0 + j * sq) as isize);
                        let m = |j: i64| if q0 + j <= top_q { row_mask } else { 0 };
                        let pair = |j: i64| {
                            if plain {
                                let lo = _mm512_castps256_ps512(_mm256_loadu_ps(row(j)));
                                return _mm512_insertf32x8::<1>(lo, _mm256_loadu_ps(row(j + 1)));
                            }
                            let lo = _mm512_maskz_loadu_ps(m(j), row(j));
                            _mm512_mask_loadu_ps(lo, m(j + 1) << 8, row(j + 1).wrapping_sub(8))
                        };
                        let zero = _mm512_setzero_ps();
                        let (t45, t67) = if tall { (pair(4), pair(6)) } else { (zero, zero) };
                        [pair(0), pair(2), t45, t67]
                    };
                    // A = (ie, je), X = (ix, je), Y = (ie, jx), C = (ix, jx)
                    // in (u, v); in the table, (p - p0) + 8 (q - q0).
                    let ((ie, ix, lx), (je, jx, ly)) = (cx, cy);
                    let base = set(-((p0 + 8 * q0) as f64));
                    let eight = set(8.0);
                    let at = |pu: __m512d, qv: __m512d| {
                        let (p, q) = if along_v { (qv, pu) } else { (pu, qv) };
                        _mm512_castsi256_si512(_mm512_cvttpd_epi32(_mm512_add_pd(_mm512_fmadd_pd(q, eight, p), base)))
                    };
                    let idx = [at(ie, je), at(ix, je), at(ie, jx), at(ix, jx)];
                    let upper = _mm512_set1_epi32(32);
                    let look = |t: [__m512; 4]| {
                        idx.map(|i| {
                            let mut x = _mm512_permutex2var_ps(t[0], i, t[1]);
                            if tall {
                                let hi = _mm512_permutex2var_ps(t[2], i, t[3]);
                                x = _mm512_mask_blend_ps(_mm512_test_epi32_mask(i, upper), x, hi);
                            }
                            _mm512_cvtps_pd(_mm512_castps512_ps256(x))
                        })
                    };
                    let f = look(rows(data.0.as_ptr()));
                    let w = if W { look(rows(data.1.as_ptr())) } else { [zero; 4] };
                    add_piece::<W>((&mut acc, &mut acc_w), lm, f, w, len, lx, ly);
                    continue;
                }
            }
            piece::<W>((&mut acc, &mut acc_w), lm, st, set(kk as f64), cx, cy, len, data);
        }
        let dt = set(bm.dt);
        let num = _mm512_mul_pd(acc, dt);
        let den = if W { _mm512_mul_pd(acc_w, dt) } else { _mm512_sub_pd(t1, t0) };
        let (mut nv, mut dv) = ([0.0f64; 8], [0.0f64; 8]);
        _mm512_storeu_pd(nv.as_mut_ptr(), num);
        _mm512_storeu_pd(dv.as_mut_ptr(), den);
        for (h, out) in out.into_iter().enumerate() {
            for (j, px) in out.iter_mut().enumerate() {
                let lane = 4 * h + j;
                if live & (1 << lane) != 0 {
                    px[0] += nv[lane];
                    px[1] += dv[lane];
                }
            }
        }
    }
}
