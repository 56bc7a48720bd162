//! Volume renders of plane-parallel views 8 rays at a time (AVX-512).
//!
//! All rays of a plane-parallel view share one direction, so they meet the
//! kd-tree's bricks in one front-to-back order (at each split the near
//! child is the one the direction points away from). The image rectangle
//! is cut into sub-tiles of [`TILE_ROWS`] x [`SUB_COLS`] pixels and each
//! brick is listed, in that order, on the sub-tiles its footprint covers.
//!
//! Up to 8 adjacent rays of a row then go through the listed bricks
//! together, one ray per lane. In a brick, each lane clips its ray to the
//! brick's box (the traversal's split-plane formulas) and starts the
//! ray-by-ray walk's cell walk ([`march_init`], per lane). One step of the
//! packet is one cell crossing of every lane still in the brick:
//! * the crossing's corners are gathered;
//! * its record is written to lane `j` of a batch, the batch's 8
//!   crossings prepared together and composited two rays per register, as
//!   the ray-by-ray kernel does with 8 crossings of one ray.
//!
//! Each lane does the ray-by-ray kernel's operations, in its order, so the
//! image is the same to the bit (`tests/integration/invariance.rs`).
//! Empty-space skipping and early termination are per lane, as per ray.

use super::emission::{avx512_vr, Acc, Batch, RowJob};
use super::packets::{Bins, SUB_COLS};
use super::walk::{march_init, Coverage, TILE_ROWS};
use super::KernelCounts;
use crate::camera::Ray;
use crate::image::Pixel;
use crate::kdtree::{KdTree, Node};
use glam::DVec3;
use std::arch::x86_64::*;

/// What every task shares: the rays' direction and, per sub-tile, the
/// bricks whose footprint covers it, front to back.
pub(super) struct VrPlan {
    d: DVec3,
    bins: Vec<Vec<u32>>,
    ntx: usize,
}

impl VrPlan {
    /// None where the lens has no common direction.
    pub(super) fn new(job: &RowJob) -> Option<VrPlan> {
        job.lens.common_direction()?;
        let rect = job.rect;
        // The direction as the rays carry it; a sub-tile with another one
        // goes ray by ray.
        let d = job.lens.ray(rect.y0, rect.x0).dir;
        let tree = &job.volume.tree;
        let Bins { bins, ntx, .. } = Bins::new(tree, job.lens, rect, front_to_back(tree, d).into_iter());
        Some(VrPlan { d, bins, ntx })
    }
}

/// The bricks in the order every ray along `d` meets them.
fn front_to_back(tree: &KdTree, d: DVec3) -> Vec<usize> {
    let mut out = Vec::with_capacity(tree.bricks.len());
    if tree.nodes.is_empty() {
        return out;
    }
    let mut stack = vec![tree.root];
    while let Some(n) = stack.pop() {
        match tree.nodes[n] {
            Node::Leaf { brick } => out.extend(brick),
            Node::Split { axis, left, right, .. } => {
                // (Along an axis the rays do not move, a ray meets one side
                // only: either order is right.)
                let (near, far) = if d[axis] > 0.0 { (left, right) } else { (right, left) };
                stack.push(far);
                stack.push(near);
            }
        }
    }
    out
}

/// One task's rows (`rows`: rows `t * TILE_ROWS..` of the rectangle),
/// sub-tile by sub-tile, packets of 8 rays along each row.
///
/// # Safety
/// The CPU must have AVX-512F, AVX2 and FMA.
#[target_feature(enable = "avx512f,avx2,fma")]
pub(super) unsafe fn tile<const GREY: bool>(
    plan: &VrPlan,
    job: &RowJob,
    t: usize,
    rows: &mut [Pixel],
    bt: &mut Batch,
    counts: &mut KernelCounts,
) {
    let rect = job.rect;
    let w = rect.w;
    let nrows = rows.len() / w;
    let blank = Ray { origin: DVec3::ZERO, dir: plan.d, t_min: 0.0, t_max: 0.0 };
    // The sub-tile's rays, made once: rows of SUB_COLS, then 8 more so the
    // last packet of a row can take 8 (its lanes past `k` are unused).
    let mut made = vec![blank; TILE_ROWS * SUB_COLS + 8];
    for tx in 0..plan.ntx {
        let (c0, c1) = (tx * SUB_COLS, ((tx + 1) * SUB_COLS).min(w));
        let bricks = &plan.bins[t * plan.ntx + tx];
        let mut same = true;
        for rr in 0..nrows {
            for c in c0..c1 {
                let ray = job.lens.ray(rect.y0 + t * TILE_ROWS + rr, rect.x0 + c);
                same &= ray.dir == plan.d;
                made[rr * SUB_COLS + c - c0] = ray;
            }
        }
        for rr in 0..nrows {
            let image_row = rect.y0 + t * TILE_ROWS + rr;
            let row = &mut rows[rr * w..(rr + 1) * w];
            if !same {
                super::emission::render_row::<2, GREY>(job, image_row, c0, &mut row[c0..c1], bt, counts);
                continue;
            }
            for x in (c0..c1).step_by(8) {
                let k = (c1 - x).min(8);
                let at = rr * SUB_COLS + x - c0;
                let rays: &[Ray; 8] = made[at..at + 8].try_into().expect("8 rays");
                packet::<GREY>(job, bricks, rays, k, &mut row[x..x + k], bt, counts);
            }
        }
    }
}

/// Rays `rays[..k]` (one direction) through `bricks` (front to back), one
/// per lane; their pixels into `out`.
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn packet<const GREY: bool>(
    job: &RowJob,
    bricks: &[u32],
    rays: &[Ray; 8],
    k: usize,
    out: &mut [Pixel],
    bt: &mut Batch,
    counts: &mut KernelCounts,
) {
    let (kern, tf, tree) = (job.k, job.tf, &job.volume.tree);
    let lat = &tree.lattice;
    let set = _mm512_set1_pd;
    let valid: u8 = if k >= 8 { 0xff } else { (1u8 << k) - 1 };
    let lanes = |f: &dyn Fn(&Ray) -> f64| {
        let mut a = [0.0f64; 8];
        for j in 0..k {
            a[j] = f(&rays[j]);
        }
        _mm512_loadu_pd(a.as_ptr())
    };
    let d = rays[0].dir;
    let inv_d = DVec3::ONE / d;
    let o = [lanes(&|r| r.origin.x), lanes(&|r| r.origin.y), lanes(&|r| r.origin.z)];
    let (tmin, tmax) = (lanes(&|r| r.t_min), lanes(&|r| r.t_max));
    let inv_unit = match job.opt.path_unit {
        super::PathUnit::Code => set(1.0),
        super::PathUnit::Depth => lanes(&|r| 1.0 / (r.t_max - r.t_min)),
    };
    // Pair i: rays 2i (low 4 lanes) and 2i + 1 (high 4), as the compositing
    // leaves them.
    let mut ct = [_mm512_setzero_pd(); 4];
    let mut tt = [set(1.0); 4];
    let t_stop = set(kern.t_stop);
    let need: u8 = if GREY { 0b0001 } else { 0b0111 };
    let inv_ns = set(kern.inv_ns);
    let half = set(0.5);
    let zero = _mm512_setzero_pd();
    let (mut alive, mut stopped) = (valid, 0u8);
    let (mut sampled, mut skipped_cells, mut skipped_bricks) = (0u32, 0u32, 0u32);
    for &b in bricks {
        if alive == 0 {
            break;
        }
        let b = b as usize;
        let info = &tree.bricks[b];
        let (lo, hi) = tree.brick_bounds(info);
        // The clip of the traversal, per lane.
        let (mut ta, mut tb) = (tmin, tmax);
        let mut m = alive;
        for a in 0..3 {
            if d[a] == 0.0 {
                m &= _mm512_cmp_pd_mask::<_CMP_GE_OQ>(o[a], set(lo[a]))
                    & _mm512_cmp_pd_mask::<_CMP_LT_OQ>(o[a], set(hi[a]));
            } else {
                let t_lo = _mm512_mul_pd(_mm512_sub_pd(set(lo[a]), o[a]), set(inv_d[a]));
                let t_hi = _mm512_mul_pd(_mm512_sub_pd(set(hi[a]), o[a]), set(inv_d[a]));
                ta = _mm512_max_pd(ta, _mm512_min_pd(t_lo, t_hi));
                tb = _mm512_min_pd(tb, _mm512_max_pd(t_lo, t_hi));
            }
        }
        m &= _mm512_cmp_pd_mask::<_CMP_GT_OQ>(tb, ta);
        if m == 0 {
            continue;
        }
        let cov = kern.coverage.as_ref().map_or(Coverage::Full, |c| c[b]);
        if cov == Coverage::Empty {
            skipped_bricks += m.count_ones();
            continue;
        }
        // The walk's start, per lane (the ray-by-ray code).
        let (mut idx, mut tn) = ([[0.0f64; 8]; 3], [[f64::INFINITY; 8]; 3]);
        let mut tas = [0.0f64; 8];
        _mm512_storeu_pd(tas.as_mut_ptr(), ta);
        let mut step = [0i64; 3];
        for j in (0..8).filter(|j| m & (1 << j) != 0) {
            let (i3, t3, s3) = march_init(tree, info, rays[j].origin, d, inv_d, tas[j]);
            for a in 0..3 {
                idx[a][j] = i3[a] as f64;
                tn[a][j] = t3[a];
            }
            step = s3;
        }
        let mut idx = idx.map(|v| _mm512_loadu_pd(v.as_ptr()));
        let mut tn = tn.map(|v| _mm512_loadu_pd(v.as_ptr()));
        // The brick's geometry (BrickGeometry's formulas, per lane).
        let f = tree.fine_per_cell[info.level as usize];
        let ff = f as f64;
        let ih = [0, 1, 2].map(|a| 1.0 / (ff * lat.fine_width[a]));
        let a0 =
            [0, 1, 2].map(|a| _mm512_mul_pd(_mm512_sub_pd(o[a], set(lat.plane(a, info.cells.lo[a] * f))), set(ih[a])));
        let bd = [0, 1, 2].map(|a| set(d[a] * ih[a]));
        let n = [0, 1, 2].map(|a| info.cells.extent(a));
        let (sx, sy) = (n[0] + 1, (n[0] + 1) * (n[1] + 1));
        // The corners in adjacent pairs (000, 100), (010, 110), ...: one
        // 64-bit gather a pair.
        let pair_at = [0, sx, sy, sy + sx].map(|x| _mm256_set1_epi32(x as i32));
        let verts = job.volume.data[b].verts.as_ptr();
        let (sxv, syv) = (set(sx as f64), set(sy as f64));
        let top = n.map(|x| set(x as f64));
        let lo_cell = [0, 1, 2].map(|a| set(info.cells.lo[a] as f64));
        let (dl, fw) = (lat.domain_left, lat.fine_width);
        let mut t = ta;
        let mut act = m;
        while act != 0 {
            let t1 = _mm512_min_pd(_mm512_min_pd(tn[0], tn[1]), _mm512_min_pd(tn[2], tb));
            let mut e = act & _mm512_cmp_pd_mask::<_CMP_GT_OQ>(t1, t);
            if e != 0 {
                let base = _mm512_cvttpd_epi32(_mm512_fmadd_pd(idx[2], syv, _mm512_fmadd_pd(idx[1], sxv, idx[0])));
                let pairs = pair_at.map(|at| {
                    _mm512_mask_i32gather_epi64::<4>(_mm512_setzero_si512(), e, _mm256_add_epi32(base, at), verts as _)
                });
                let lo32 = |g: __m512i| _mm256_castsi256_ps(_mm512_cvtepi64_epi32(g));
                let hi32 = |g: __m512i| _mm256_castsi256_ps(_mm512_cvtepi64_epi32(_mm512_srli_epi64::<32>(g)));
                let c =
                    [0, 1, 2, 3, 4, 5, 6, 7].map(|m| if m % 2 == 0 { lo32(pairs[m / 2]) } else { hi32(pairs[m / 2]) });
                if cov == Coverage::Partial {
                    // range8's order and comparisons (in f32: the same).
                    let (mut clo, mut chi) = (c[0], c[0]);
                    for &x in &c[1..] {
                        clo = _mm256_blendv_ps(x, clo, _mm256_cmp_ps::<_CMP_LT_OQ>(clo, x));
                        chi = _mm256_blendv_ps(chi, x, _mm256_cmp_ps::<_CMP_GT_OQ>(x, chi));
                    }
                    let (clo, chi) = (_mm512_cvtps_pd(clo), _mm512_cvtps_pd(chi));
                    let empty = e
                        & (_mm512_cmp_pd_mask::<_CMP_LT_OQ>(chi, set(kern.support.0))
                            | _mm512_cmp_pd_mask::<_CMP_GT_OQ>(clo, set(kern.support.1)));
                    skipped_cells += empty.count_ones();
                    e &= !empty;
                }
                if e != 0 {
                    sampled += e.count_ones();
                    let dt = _mm512_mul_pd(_mm512_sub_pd(t1, t), inv_ns);
                    let tm = _mm512_add_pd(t, _mm512_mul_pd(half, dt));
                    for (mi, cm) in c.iter().enumerate() {
                        _mm256_storeu_ps(bt.c[mi].as_mut_ptr(), *cm);
                    }
                    for a in 0..3 {
                        let p = _mm512_add_pd(_mm512_sub_pd(a0[a], idx[a]), _mm512_mul_pd(tm, bd[a]));
                        _mm512_storeu_pd(bt.p[a].as_mut_ptr(), p);
                        _mm512_storeu_pd(bt.q[a].as_mut_ptr(), _mm512_mul_pd(dt, bd[a]));
                    }
                    _mm512_storeu_pd(bt.ds.as_mut_ptr(), _mm512_mul_pd(dt, inv_unit));
                    if kern.zero_inside {
                        avx512_vr::prepare_batch::<true>(bt, kern);
                    } else {
                        avx512_vr::prepare_batch::<false>(bt, kern);
                    }
                    for i in 0..4 {
                        let two = (e >> (2 * i)) & 3;
                        if two == 0 {
                            continue;
                        }
                        let (sum, prod) = avx512_vr::composite_pair::<GREY>(bt, 2 * i, kern, tf);
                        let kk = (if two & 1 != 0 { 0x0f } else { 0 }) | (if two & 2 != 0 { 0xf0 } else { 0 });
                        ct[i] = _mm512_mask_mov_pd(ct[i], kk, _mm512_fmadd_pd(tt[i], sum, ct[i]));
                        tt[i] = _mm512_mask_mov_pd(tt[i], kk, _mm512_mul_pd(tt[i], prod));
                        // go_ray's test, per ray.
                        let below = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(tt[i], t_stop);
                        // Rays 2i and 2i + 1 (bits 0 and 1) that turned opaque.
                        let stops = |bits: u8| (bits & need == need) as u8;
                        let op = (stops(below) | stops(below >> 4) << 1) & two;
                        if op != 0 {
                            let op = op << (2 * i);
                            stopped |= op;
                            alive &= !op;
                            act &= !op;
                        }
                    }
                }
            }
            // The walk's step (march_while), per lane.
            act &= !_mm512_cmp_pd_mask::<_CMP_GE_OQ>(t1, tb);
            for a in 0..3 {
                if act == 0 || step[a] == 0 {
                    continue;
                }
                let hit = act & _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(tn[a], t1);
                if hit == 0 {
                    continue;
                }
                idx[a] = _mm512_mask_add_pd(idx[a], hit, idx[a], set(step[a] as f64));
                let gone = hit
                    & (_mm512_cmp_pd_mask::<_CMP_LT_OQ>(idx[a], zero)
                        | _mm512_cmp_pd_mask::<_CMP_GE_OQ>(idx[a], top[a]));
                act &= !gone;
                let next = if step[a] > 0 { _mm512_add_pd(idx[a], set(1.0)) } else { idx[a] };
                // lat.plane(a, (lo + i) f) - o, times 1/d.
                let plane = _mm512_add_pd(
                    set(dl[a]),
                    _mm512_mul_pd(_mm512_mul_pd(_mm512_add_pd(lo_cell[a], next), set(ff)), set(fw[a])),
                );
                tn[a] =
                    _mm512_mask_mov_pd(tn[a], hit & !gone, _mm512_mul_pd(_mm512_sub_pd(plane, o[a]), set(inv_d[a])));
            }
            t = t1;
        }
    }
    counts.sampled += sampled as u64;
    counts.skipped_cells += skipped_cells as u64;
    counts.skipped_bricks += skipped_bricks as u64;
    counts.stopped += stopped.count_ones() as u64;
    let (mut cs, mut ts) = ([0.0f64; 32], [0.0f64; 32]);
    for i in 0..4 {
        _mm512_storeu_pd(cs.as_mut_ptr().add(8 * i), ct[i]);
        _mm512_storeu_pd(ts.as_mut_ptr().add(8 * i), tt[i]);
    }
    for (j, px) in out.iter_mut().enumerate().take(k) {
        let at = 4 * j;
        let acc =
            Acc { c: [cs[at], cs[at + 1], cs[at + 2], cs[at + 3]], t: [ts[at], ts[at + 1], ts[at + 2], ts[at + 3]] };
        *px = acc.pixel();
    }
}
