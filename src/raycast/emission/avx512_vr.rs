//! The AVX-512 kernel: the batch's 8 crossings in one register for the
//! preparation, and two crossings at a time in the compositing (crossing j
//! in the low 4 lanes, j + 1 in the high 4), with per lane the same
//! operations as [`avx`], so the same bits: half the instructions.

use super::{Acc, Batch, Kernel, BATCH};
use crate::transfer::TfLookup;
use std::arch::x86_64::*;

/// [`super::avx::prepare_batch`] with the batch's 8 crossings in one
/// register.
#[target_feature(enable = "avx512f,avx2,fma")]
#[inline]
pub(in crate::raycast) unsafe fn prepare_batch<const ZERO: bool>(bt: &mut Batch, k: &Kernel) {
    let (xs, xoff, top) = (_mm512_set1_pd(k.xs), _mm512_set1_pd(k.xoff), _mm512_set1_pd(k.top));
    let one = _mm512_set1_pd(1.0);
    let twelve = _mm512_set1_pd(12.0);
    let tiny = _mm512_set1_pd(f64::MIN_POSITIVE);
    let (w, off) = (bt.w.as_mut_ptr(), bt.off.as_mut_ptr());
    let c = [0, 1, 2, 3, 4, 5, 6, 7].map(|m| _mm512_cvtps_pd(_mm256_loadu_ps(bt.c[m].as_ptr())));
    let ld = |a: &[f64; BATCH]| _mm512_loadu_pd(a.as_ptr());
    let (p, q) = ([ld(&bt.p[0]), ld(&bt.p[1]), ld(&bt.p[2])], [ld(&bt.q[0]), ld(&bt.q[1]), ld(&bt.q[2])]);
    let v = node_values!(_mm512_fmadd_pd, _mm512_sub_pd, _mm512_set1_pd, c, p, q, k, xs, xoff, ZERO);
    for s in 0..k.ns {
        let l = |i: usize| _mm512_set1_pd(*k.lag.get_unchecked(i * k.ns4 + s));
        let mut x = _mm512_fmadd_pd(
            l(3),
            v[3],
            _mm512_fmadd_pd(l(2), v[2], _mm512_fmadd_pd(l(1), v[1], _mm512_mul_pd(l(0), v[0]))),
        );
        let mut keep: __mmask8 = 0xFF;
        if ZERO {
            keep = _mm512_cmp_pd_mask(_mm512_abs_pd(x), tiny, _CMP_NLT_UQ);
            x = _mm512_fmadd_pd(x, xs, xoff);
        }
        // At or below x0 (and NaN): row 0; at or above x1: row nbins.
        x = _mm512_maskz_mov_pd(_mm512_cmp_pd_mask(x, one, _CMP_GT_OQ), x);
        x = _mm512_maskz_min_pd(keep, x, top);
        let f = _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(x);
        let at = s * BATCH;
        _mm512_storeu_pd(w.add(at), _mm512_sub_pd(x, f));
        _mm256_storeu_si256(off.add(at) as *mut __m256i, _mm512_cvttpd_epi32(_mm512_mul_pd(f, twelve)));
    }
}

/// Composite crossings `j` and `j + 1` of a prepared batch (`j + 1`
/// may be a stale lane, computed and never joined): per half the two
/// interleaved chains of [`super::avx::composite`], returned as
/// (gathered emission x ds, transmittance) for [`join`].
#[target_feature(enable = "avx512f,avx2,fma")]
#[inline]
pub(in crate::raycast) unsafe fn composite_pair<const GREY: bool>(
    bt: &Batch,
    j: usize,
    k: &Kernel,
    tf: &TfLookup,
) -> (__m512d, __m512d) {
    let rows = tf.rows.as_ptr() as *const f64;
    let (wbuf, obuf) = (bt.w.as_ptr().add(j), bt.off.as_ptr().add(j));
    let dsv = _mm512_insertf64x4::<1>(_mm512_set1_pd(bt.ds[j]), _mm256_set1_pd(bt.ds[j + 1]));
    let one = _mm512_set1_pd(1.0);
    let zero = _mm512_setzero_pd();
    let spread = _mm512_set_epi64(1, 1, 1, 1, 0, 0, 0, 0);
    macro_rules! step {
        ($pr:ident, $sm:ident, $s:expr) => {{
            let s: usize = $s;
            // Lanes 0 and 1 of the 8 read (the batch has a sample of
            // padding) are crossings j and j + 1.
            let w = _mm512_permutexvar_pd(spread, _mm512_loadu_pd(wbuf.add(s * BATCH)));
            let ra = rows.add(*obuf.add(s * BATCH) as usize);
            let rb = rows.add(*obuf.add(s * BATCH + 1) as usize);
            let row = |o: usize| {
                _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(_mm256_load_pd(ra.add(o))), _mm256_load_pd(rb.add(o)))
            };
            let e = _mm512_fmadd_pd(_mm512_fmadd_pd(row(8), w, row(4)), w, row(0));
            let mut m = _mm512_max_pd(_mm512_fnmadd_pd(e, dsv, one), zero);
            if GREY {
                m = _mm512_permutex_pd::<0xFF>(m);
            }
            $sm = _mm512_fmadd_pd($pr, e, $sm);
            $pr = _mm512_mul_pd($pr, m);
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
    (_mm512_mul_pd(_mm512_fmadd_pd(pa, sb, sa), dsv), _mm512_mul_pd(pa, pb))
}

/// `C += T S`, `T *= P` with half `h` of a [`composite_pair`].
#[target_feature(enable = "avx512f,avx2,fma")]
#[inline]
pub(in crate::raycast) unsafe fn join(acc: &mut Acc, (sum, prod): (__m512d, __m512d), h: usize) {
    let (sum, prod) = if h == 0 {
        (_mm512_castpd512_pd256(sum), _mm512_castpd512_pd256(prod))
    } else {
        (_mm512_extractf64x4_pd::<1>(sum), _mm512_extractf64x4_pd::<1>(prod))
    };
    let ct = _mm256_load_pd(acc.c.as_ptr());
    let tt = _mm256_load_pd(acc.t.as_ptr());
    _mm256_store_pd(acc.c.as_mut_ptr(), _mm256_fmadd_pd(tt, sum, ct));
    _mm256_store_pd(acc.t.as_mut_ptr(), _mm256_mul_pd(tt, prod));
}
