//! AVX2 + FMA compositing: the four lanes of a transfer-function row and of
//! the accumulator live in one 256-bit register. The same arithmetic as the
//! portable path except that multiply-adds are fused (rounding only).
//! Macros, not closures: the intrinsics must inline into the AVX2
//! functions.

use super::{Acc, Batch, Kernel, BATCH};
use crate::transfer::TfLookup;
use std::arch::x86_64::*;

/// The portable `prepare_batch` with 4 crossings per register.
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(super) unsafe fn prepare_batch<const ZERO: bool>(bt: &mut Batch, k: &Kernel) {
    let (xs, xoff, top) = (_mm256_set1_pd(k.xs), _mm256_set1_pd(k.xoff), _mm256_set1_pd(k.top));
    let one = _mm256_set1_pd(1.0);
    let twelve = _mm256_set1_pd(12.0);
    let absmask = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
    let tiny = _mm256_set1_pd(f64::MIN_POSITIVE);
    let (w, off) = (bt.w.as_mut_ptr(), bt.off.as_mut_ptr());
    for o in (0..BATCH).step_by(4) {
        macro_rules! ld {
            ($a:expr) => {
                _mm256_loadu_pd($a.as_ptr().add(o))
            };
        }
        let c = [0, 1, 2, 3, 4, 5, 6, 7].map(|m| _mm256_cvtps_pd(_mm_loadu_ps(bt.c[m].as_ptr().add(o))));
        let (p, q) = ([ld!(bt.p[0]), ld!(bt.p[1]), ld!(bt.p[2])], [ld!(bt.q[0]), ld!(bt.q[1]), ld!(bt.q[2])]);
        let v = node_values!(_mm256_fmadd_pd, _mm256_sub_pd, _mm256_set1_pd, c, p, q, k, xs, xoff, ZERO);
        for s in 0..k.ns {
            let l = |i: usize| _mm256_set1_pd(*k.lag.get_unchecked(i * k.ns4 + s));
            let mut x = _mm256_fmadd_pd(
                l(3),
                v[3],
                _mm256_fmadd_pd(l(2), v[2], _mm256_fmadd_pd(l(1), v[1], _mm256_mul_pd(l(0), v[0]))),
            );
            let mut small = _mm256_setzero_pd();
            if ZERO {
                small = _mm256_cmp_pd(_mm256_and_pd(x, absmask), tiny, _CMP_LT_OQ);
                x = _mm256_fmadd_pd(x, xs, xoff);
            }
            // At or below x0 (and NaN): row 0; at or above x1: row nbins.
            x = _mm256_and_pd(_mm256_cmp_pd(x, one, _CMP_GT_OQ), x);
            x = _mm256_andnot_pd(small, _mm256_min_pd(x, top));
            let f = _mm256_floor_pd(x);
            let at = s * BATCH + o;
            _mm256_storeu_pd(w.add(at), _mm256_sub_pd(x, f));
            _mm_storeu_si128(off.add(at) as *mut __m128i, _mm256_cvttpd_epi32(_mm256_mul_pd(f, twelve)));
        }
    }
}

#[target_feature(enable = "avx2,fma")]
#[inline]
pub(super) unsafe fn composite<const GREY: bool>(
    acc: &mut Acc,
    ds: f64,
    k: &Kernel,
    tf: &TfLookup,
    wbuf: &[f64],
    obuf: &[i32],
) {
    let rows = tf.rows.as_ptr() as *const f64;
    let dsv = _mm256_set1_pd(ds);
    let one = _mm256_set1_pd(1.0);
    let zero = _mm256_setzero_pd();
    macro_rules! step {
        ($pr:ident, $sm:ident, $s:expr) => {{
            let s: usize = $s;
            let w = _mm256_set1_pd(*wbuf.get_unchecked(s * BATCH));
            let r = rows.add(*obuf.get_unchecked(s * BATCH) as usize);
            let e = _mm256_fmadd_pd(
                _mm256_fmadd_pd(_mm256_load_pd(r.add(8)), w, _mm256_load_pd(r.add(4))),
                w,
                _mm256_load_pd(r),
            );
            let mut m = _mm256_max_pd(_mm256_fnmadd_pd(e, dsv, one), zero);
            if GREY {
                m = _mm256_permute4x64_pd(m, 0xFF);
            }
            $sm = _mm256_fmadd_pd($pr, e, $sm);
            $pr = _mm256_mul_pd($pr, m);
        }};
    }
    let (nb, na) = (k.ns / 2, k.ns - k.ns / 2);
    let (mut pa, mut sa, mut pb, mut sb) = (one, zero, one, zero);
    for s in 0..nb {
        step!(pa, sa, s);
        step!(pb, sb, na + s);
    }
    if na > nb {
        step!(pa, sa, nb);
    }
    let mut ct = _mm256_load_pd(acc.c.as_ptr());
    let mut tt = _mm256_load_pd(acc.t.as_ptr());
    ct = _mm256_fmadd_pd(tt, _mm256_mul_pd(_mm256_fmadd_pd(pa, sb, sa), dsv), ct);
    tt = _mm256_mul_pd(tt, _mm256_mul_pd(pa, pb));
    _mm256_store_pd(acc.c.as_mut_ptr(), ct);
    _mm256_store_pd(acc.t.as_mut_ptr(), tt);
}
