//! [`slab_sum`] 8 slabs at a time, one per lane of a 512-bit register: the
//! entry piece, the full slabs and the exit piece are all lanes, each with
//! its entry coordinate `za` and its length `len` on the dominant axis (1
//! for a full slab), so a brick is a few iterations of one branch-free
//! loop. Per lane the integral is the slab formula in lengths,
//! `A len + (X - A)(len - lx) + (Y - A)(len - ly) + ((C - X) - (Y - A))(len - max(lx, ly))`
//! with `lx`, `ly` the lengths before the boundaries (no division); floor
//! and ceil stand for the scalar loop's truncation (equal after the clamp);
//! the 4 cells per lane are gathered, the lanes summed at the end.

use super::Slabs;
use std::arch::x86_64::*;

const FLOOR: i32 = _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC;
const CEIL: i32 = _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC;

/// One of the two other axes of a slab walk, broadcast: its rate per
/// unit of the dominant axis, its step per unit of length travelled
/// (`r * kstep`), that step's reciprocal (0 where it is 0), its top
/// cell, and the side all rays move to (+1, -1 or 0).
#[derive(Clone, Copy)]
pub(in crate::raycast) struct Side {
    pub(in crate::raycast) r: __m512d,
    d: __m512d,
    inv: __m512d,
    top: __m512d,
    pub(in crate::raycast) dir: i8,
}

impl Side {
    #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
    #[inline]
    pub(in crate::raycast) unsafe fn new(r: f64, ks: f64, inv_r: f64, cells: i64) -> Side {
        let d = r * ks;
        Side {
            r: _mm512_set1_pd(r),
            d: _mm512_set1_pd(d),
            inv: _mm512_set1_pd(inv_r * ks),
            top: _mm512_set1_pd((cells - 1) as f64),
            dir: (d > 0.0) as i8 - (d < 0.0) as i8,
        }
    }

    /// [`Side::cells_one_way`] for this side's direction.
    #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
    #[inline]
    pub(in crate::raycast) unsafe fn cells(&self, xe: __m512d, len: __m512d) -> (__m512d, __m512d, __m512d) {
        match self.dir {
            1 => self.cells_one_way::<1>(xe, len),
            -1 => self.cells_one_way::<-1>(xe, len),
            _ => self.cells_one_way::<0>(xe, len),
        }
    }

    /// The entry and exit cells (clamped) of a piece starting at `xe`
    /// with length `len` on the dominant axis, every lane moving one
    /// way, `D`: +1, -1 or 0 (not moving); and the length before the
    /// boundary between them (`len` where the ray does not move). Where
    /// the entry and exit cells are the same that length is left as it
    /// comes: the slab formula's terms that use it are then exactly 0
    /// (`X = A`, `C = Y`).
    #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
    #[inline]
    pub(in crate::raycast) unsafe fn cells_one_way<const D: i8>(
        &self,
        xe: __m512d,
        len: __m512d,
    ) -> (__m512d, __m512d, __m512d) {
        let one = _mm512_set1_pd(1.0);
        if D == 0 {
            let i = clamp(_mm512_roundscale_pd::<FLOOR>(xe), self.top);
            return (i, i, len);
        }
        let xx = _mm512_fmadd_pd(self.d, len, xe);
        let (ie, ix) = if D > 0 {
            (_mm512_roundscale_pd::<FLOOR>(xe), _mm512_sub_pd(_mm512_roundscale_pd::<CEIL>(xx), one))
        } else {
            (_mm512_sub_pd(_mm512_roundscale_pd::<CEIL>(xe), one), _mm512_roundscale_pd::<FLOOR>(xx))
        };
        let (ie, ix) = (clamp(ie, self.top), clamp(ix, self.top));
        // The boundary between them: the far side of the entry cell.
        let b = if D > 0 { ix } else { ie };
        let l = _mm512_mul_pd(_mm512_sub_pd(b, xe), self.inv);
        (ie, ix, _mm512_min_pd(_mm512_max_pd(l, _mm512_setzero_pd()), len))
    }
}

/// `x` clamped to `[0, top]`.
#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
#[inline]
pub(in crate::raycast) unsafe fn clamp(x: __m512d, top: __m512d) -> __m512d {
    _mm512_min_pd(_mm512_max_pd(x, _mm512_setzero_pd()), top)
}

/// The slab integral of the lanes `m` of one piece each: cell `k` on
/// the dominant axis (strides `st`), entry and exit cells and lengths
/// before the boundaries from [`Side::cells`], added to `acc` (and, for
/// a weighted projection, `f w` to `acc` and `w` to `acc_w`).
#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
#[inline]
#[allow(clippy::too_many_arguments)]
pub(in crate::raycast) unsafe fn piece<const W: bool>(
    acc: (&mut __m512d, &mut __m512d),
    m: u8,
    st: [__m512d; 3],
    k: __m512d,
    (ie, ix, lx): (__m512d, __m512d, __m512d),
    (je, jx, ly): (__m512d, __m512d, __m512d),
    len: __m512d,
    (cells, weights): (&[f32], &[f32]),
) {
    // Cell indices (exact in f64): A, X = A + (i' - i) su,
    // Y = A + (j' - j) sv, C = X + (j' - j) sv.
    let ia = _mm512_fmadd_pd(k, st[0], _mm512_fmadd_pd(ie, st[1], _mm512_mul_pd(je, st[2])));
    let ddx = _mm512_mul_pd(_mm512_sub_pd(ix, ie), st[1]);
    let ddy = _mm512_mul_pd(_mm512_sub_pd(jx, je), st[2]);
    let ixx = _mm512_add_pd(ia, ddx);
    let (iy, ic) = (_mm512_add_pd(ia, ddy), _mm512_add_pd(ixx, ddy));
    let gather = |base: *const f32| {
        let g = |idx: __m512d| {
            let i = _mm512_cvttpd_epi32(_mm512_maskz_mov_pd(m, idx));
            _mm512_cvtps_pd(_mm256_i32gather_ps::<4>(base, i))
        };
        [g(ia), g(ixx), g(iy), g(ic)]
    };
    let w = if W { gather(weights.as_ptr()) } else { [_mm512_setzero_pd(); 4] };
    add_piece::<W>(acc, m, gather(cells.as_ptr()), w, len, lx, ly);
}

/// The slab formula in lengths for the lanes `m`, from the values of
/// their cells A, X, Y, C (`f`, and `w` if weighted), added up.
#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
#[inline]
pub(in crate::raycast) unsafe fn add_piece<const W: bool>(
    (acc, acc_w): (&mut __m512d, &mut __m512d),
    m: u8,
    f: [__m512d; 4],
    w: [__m512d; 4],
    len: __m512d,
    lx: __m512d,
    ly: __m512d,
) {
    let integral = |[a, x, y, c]: [__m512d; 4]| {
        let xa = _mm512_sub_pd(x, a);
        let ya = _mm512_sub_pd(y, a);
        let cross = _mm512_sub_pd(_mm512_sub_pd(c, x), ya);
        let mut v = _mm512_mul_pd(a, len);
        v = _mm512_fmadd_pd(xa, _mm512_sub_pd(len, lx), v);
        v = _mm512_fmadd_pd(ya, _mm512_sub_pd(len, ly), v);
        _mm512_fmadd_pd(cross, _mm512_sub_pd(len, _mm512_max_pd(lx, ly)), v)
    };
    if W {
        let p = [0, 1, 2, 3].map(|i| _mm512_mul_pd(f[i], w[i]));
        *acc = _mm512_mask_add_pd(*acc, m, *acc, integral(p));
        *acc_w = _mm512_mask_add_pd(*acc_w, m, *acc_w, integral(w));
    } else {
        *acc = _mm512_mask_add_pd(*acc, m, *acc, integral(f));
    }
}

#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
#[inline]
pub(in crate::raycast) unsafe fn slab_lanes(s: &Slabs, cells: &[f32]) -> f64 {
    slab_lanes_by::<false>(s, cells, &[]).0
}

/// `(sum f w dl, sum w dl)` over the brick (the weight's cells `w` on
/// the same lattice; the products `f w` per cell are exact in f64).
#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
#[inline]
pub(in crate::raycast) unsafe fn slab_lanes_weighted(s: &Slabs, cells: &[f32], w: &[f32]) -> (f64, f64) {
    slab_lanes_by::<true>(s, cells, w)
}

#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
#[inline]
unsafe fn slab_lanes_by<const W: bool>(s: &Slabs, cells: &[f32], weights: &[f32]) -> (f64, f64) {
    let ks = s.kstep as f64;
    let set = _mm512_set1_pd;
    let (zero, one) = (_mm512_setzero_pd(), set(1.0));
    // Lanes: 0 = the entry piece, 1..=count the full slabs, count + 1
    // the exit piece (one lane only when the ray stays in one slab).
    let (ze, zx, lanes, len0) = match s.full {
        Some((ze, zx)) => (ze, zx, s.count as usize + 2, (ze - s.z0) * ks),
        None => (s.z0, s.z1, 1, (s.z1 - s.z0) * ks),
    };
    let len_last = (s.z1 - zx) * ks;
    let lane = _mm512_set_pd(7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0, 0.0);
    let (vks, vze, last) = (set(ks), set(ze), set(lanes as f64 - 1.0));
    let (first_za, first_len) = (set(s.z0), set(len0.max(0.0)));
    let (last_za, last_len) = (set(zx), set(len_last.max(0.0)));
    let top_m = set((s.n[0] - 1) as f64);
    let st = s.stride.map(|x| set(x as f64));
    let sx = Side::new(s.r[0], ks, s.inv_r[0], s.n[1]);
    let sy = Side::new(s.r[1], ks, s.inv_r[1], s.n[2]);
    let (ox, oy) = (set(s.o[0]), set(s.o[1]));
    let mut acc = zero;
    let mut acc_w = zero;
    let mut j = 0;
    while j < lanes {
        let rem = lanes - j;
        let m: u8 = if rem >= 8 { 0xff } else { (1u8 << rem) - 1 };
        let i = _mm512_add_pd(lane, set(j as f64));
        let mut za = _mm512_fmadd_pd(_mm512_sub_pd(i, one), vks, vze);
        let mut len = one;
        let is_first = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(i, zero);
        let is_last = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(i, last) & !is_first;
        za = _mm512_mask_blend_pd(is_first, za, first_za);
        len = _mm512_mask_blend_pd(is_first, len, first_len);
        za = _mm512_mask_blend_pd(is_last, za, last_za);
        len = _mm512_mask_blend_pd(is_last, len, last_len);
        // The lane's cell on the dominant axis: the one holding its midpoint.
        let k = clamp(_mm512_roundscale_pd::<FLOOR>(_mm512_fmadd_pd(_mm512_mul_pd(len, vks), set(0.5), za)), top_m);
        let cx = sx.cells(_mm512_fmadd_pd(za, sx.r, ox), len);
        let cy = sy.cells(_mm512_fmadd_pd(za, sy.r, oy), len);
        piece::<W>((&mut acc, &mut acc_w), m, st, k, cx, cy, len, (cells, weights));
        j += 8;
    }
    (_mm512_reduce_add_pd(acc) * s.dt, _mm512_reduce_add_pd(acc_w) * s.dt)
}
