//! The single-field emission/absorption kernel: per cell crossing the
//! samples' bins in the transfer function's table, prepared in batches of
//! 8 crossings (one per SIMD lane) and composited front to back
//! ([`Kernel`]); its AVX2 ([`avx`]) and AVX-512 ([`avx512_vr`]) forms are
//! beside it, and `vr_packets` takes plane-parallel views 8 rays at a time.

use super::simd::RenderSimd;
#[cfg(target_arch = "x86_64")]
use super::vr_packets;
use super::walk::{corners, range8, tile_segments, Coverage, RayWalk, TILE_ROWS};
use super::{KernelCounts, PathUnit, RenderOptions};
use crate::camera::{Lens, PixelRect};
use crate::image::{PartialImage, Pixel};
use crate::transfer::TfLookup;
use crate::volume::Volume;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// [`super::render_annotated`], also returning what its kernel did, and
/// adding the image rows to `progress` as they are done (for a progress
/// display).
pub fn render_counted(
    volume: &Volume,
    lens: &dyn Lens,
    tf: &TfLookup,
    opt: &RenderOptions,
    rect: PixelRect,
    lines: Option<&crate::annotate::LineSet>,
    progress: Option<&AtomicUsize>,
) -> crate::error::Result<(PartialImage, KernelCounts)> {
    let mut img = PartialImage::try_clear(rect)?;
    let lines = lines.filter(|l| !l.segments.is_empty());
    if rect.is_empty() || (volume.tree.bricks.is_empty() && lines.is_none()) {
        return Ok((img, KernelCounts::default()));
    }
    if opt.preintegrate {
        let counts = super::preint::render_rows(&mut img, volume, lens, tf, opt, lines, progress);
        return Ok((img, counts));
    }
    let kernel = Kernel::new(volume, tf, opt);
    let simd = opt.simd.render;
    #[cfg(target_arch = "x86_64")]
    let vr_plan = if simd == RenderSimd::Avx512 && opt.packets && lines.is_none() {
        vr_packets::VrPlan::new(&RowJob { volume, lens, tf, opt, rect, k: &kernel, lines })
    } else {
        None
    };
    let counts = img.pixels.par_chunks_mut(rect.w * TILE_ROWS).enumerate().map(|(t, rows)| {
        if crate::interrupt::requested() {
            return KernelCounts::default();
        }
        let job = RowJob { volume, lens, tf, opt, rect, k: &kernel, lines };
        let mut counts = KernelCounts::default();
        let mut bt = Batch::new(kernel.ns);
        let nrows = rows.len() / rect.w;
        match simd {
            #[cfg(target_arch = "x86_64")]
            RenderSimd::Avx2Fma | RenderSimd::Avx512 => counts.simd_rows += nrows as u64,
            _ => counts.portable_rows += nrows as u64,
        };
        #[cfg(target_arch = "x86_64")]
        let packed = vr_plan.as_ref().map(|plan| {
            // SAFETY: a plan is made only for the AVX-512 kernel, which
            // `SimdChoice::resolve` chose after checking the CPU.
            unsafe {
                if tf.grey {
                    vr_packets::tile::<true>(plan, &job, t, rows, &mut bt, &mut counts)
                } else {
                    vr_packets::tile::<false>(plan, &job, t, rows, &mut bt, &mut counts)
                }
            }
        });
        #[cfg(not(target_arch = "x86_64"))]
        let packed: Option<()> = None;
        if packed.is_none() {
            tile_segments(rows, rect.w, t, |r, c0, seg| {
                let (image_row, bt, counts) = (rect.y0 + r, &mut bt, &mut counts);
                match (simd, tf.grey) {
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: Avx2Fma only where `SimdChoice::resolve`
                    // found the CPU has it.
                    (RenderSimd::Avx2Fma, true) => unsafe {
                        render_row_avx2::<true>(&job, image_row, c0, seg, bt, counts)
                    },
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: as above.
                    (RenderSimd::Avx2Fma, false) => unsafe {
                        render_row_avx2::<false>(&job, image_row, c0, seg, bt, counts)
                    },
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: Avx512 only where `SimdChoice::resolve` found
                    // the CPU has it.
                    (RenderSimd::Avx512, true) => unsafe {
                        render_row_avx512::<true>(&job, image_row, c0, seg, bt, counts)
                    },
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: as above.
                    (RenderSimd::Avx512, false) => unsafe {
                        render_row_avx512::<false>(&job, image_row, c0, seg, bt, counts)
                    },
                    (_, true) => render_row::<0, true>(&job, image_row, c0, seg, bt, counts),
                    (_, false) => render_row::<0, false>(&job, image_row, c0, seg, bt, counts),
                }
            });
        }
        if let Some(p) = progress {
            p.fetch_add(nrows, Ordering::Relaxed);
        }
        counts
    });
    let counts = counts.reduce(KernelCounts::default, |a, b| a + b);
    Ok((img, counts))
}

pub(super) struct RowJob<'a> {
    pub(super) volume: &'a Volume,
    pub(super) lens: &'a dyn Lens,
    pub(super) tf: &'a TfLookup,
    pub(super) opt: &'a RenderOptions,
    pub(super) rect: PixelRect,
    pub(super) k: &'a Kernel,
    pub(super) lines: Option<&'a crate::annotate::LineSet>,
}

/// Per-render constants of the sampling kernel.
///
/// Per cell crossing the trilinear interpolant along the ray is a cubic in
/// the sample index; it is evaluated at 4 nodes (`0, h, 2h, 3h`,
/// `h = (n - 1)/3`) and every sample is the Lagrange combination of those 4
/// values (weights tabulated once per render), so the samples are
/// independent of each other. The cell walk only records crossings; a
/// batch of 8 is prepared together, one crossing per SIMD lane (no
/// branches, so the CPU overlaps the crossings' long dependency chains),
/// then composited in order. Per sample the bin
/// `floor(x)` of `x = (v - x0)/dbin + 1` (clamped to `[0, nbins]`, rows 0 and
/// `nbins` zero) and the position `w = x - floor(x)` select the emission and
/// absorption as quadratics in `w` ([`crate::transfer::KernelRow`]). The
/// samples of a crossing are composited in two interleaved chains of
/// transmittance products and gathered emission, joined at the end, so the
/// ray's own dependency chain is two operations per crossing.
pub(super) struct Kernel {
    pub(super) ns: usize,
    /// `1 / ns`.
    pub(super) inv_ns: f64,
    /// `lag[i * ns4 + k]`: the weight of node `i` at sample `k`.
    pub(super) lag: Vec<f64>,
    pub(super) ns4: usize,
    pub(super) nodes: [f64; 4],
    pub(super) xs: f64,
    pub(super) xoff: f64,
    pub(super) top: f64,
    /// Per brick (empty-space skipping), or `None` when it is off.
    pub(super) coverage: Option<Vec<Coverage>>,
    pub(super) support: (f64, f64),
    /// A ray stops once every channel's transmittance is below this (0: never).
    pub(super) t_stop: f64,
    /// Zero lies inside the table: zero and subnormal values must be
    /// excluded explicitly (yt's `isnormal` test).
    pub(super) zero_inside: bool,
}

impl Kernel {
    fn new(volume: &Volume, tf: &TfLookup, opt: &RenderOptions) -> Kernel {
        let ns = opt.samples_per_cell.max(1);
        let ns4 = ns.div_ceil(4) * 4;
        let h = if ns >= 4 { (ns - 1) as f64 / 3.0 } else { 1.0 };
        let nodes = [0.0, h, 2.0 * h, 3.0 * h];
        let mut lag = vec![0.0; 4 * ns4];
        for i in 0..4 {
            for k in 0..ns4 {
                let mut l = 1.0;
                for j in 0..4 {
                    if j != i {
                        l *= (k as f64 - nodes[j]) / (nodes[i] - nodes[j]);
                    }
                }
                lag[i * ns4 + k] = l;
            }
        }
        let support = support(tf);
        let coverage = opt.skip_empty.then(|| coverage(volume, support));
        let t_stop = stop_threshold(opt, tf);
        Kernel {
            ns,
            inv_ns: 1.0 / ns as f64,
            lag,
            ns4,
            nodes,
            xs: tf.idbin,
            xoff: 1.0 - tf.x0 * tf.idbin,
            top: tf.nbins as f64,
            coverage,
            support,
            t_stop,
            zero_inside: tf.x0 < 0.0 && 0.0 < tf.x1,
        }
    }
}

/// The values whose samples can emit or absorb (empty where none can).
pub(super) fn support(tf: &TfLookup) -> (f64, f64) {
    tf.support.unwrap_or((f64::INFINITY, f64::NEG_INFINITY))
}

/// Per brick, whether its vertex values lie outside `support` (skipped),
/// inside it, or across it (each cell checked).
pub(super) fn coverage(volume: &Volume, support: (f64, f64)) -> Vec<Coverage> {
    volume
        .vertex_ranges()
        .iter()
        .map(|&(lo, hi, nan)| {
            let (lo, hi) = (lo as f64, hi as f64);
            if nan {
                Coverage::Partial
            } else if hi < support.0 || lo > support.1 {
                Coverage::Empty
            } else if lo >= support.0 && hi <= support.1 {
                Coverage::Full
            } else {
                Coverage::Partial
            }
        })
        .collect()
}

/// Early termination's transmittance threshold (0: never).
pub(super) fn stop_threshold(opt: &RenderOptions, tf: &TfLookup) -> f64 {
    match opt.early_termination {
        Some(eps) if eps > 0.0 => eps / tf.max_rgb.max(1.0),
        _ => 0.0,
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn render_row_avx2<const GREY: bool>(
    job: &RowJob,
    image_row: usize,
    col0: usize,
    row: &mut [Pixel],
    bt: &mut Batch,
    counts: &mut KernelCounts,
) {
    render_row::<1, GREY>(job, image_row, col0, row, bt, counts)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn render_row_avx512<const GREY: bool>(
    job: &RowJob,
    image_row: usize,
    col0: usize,
    row: &mut [Pixel],
    bt: &mut Batch,
    counts: &mut KernelCounts,
) {
    render_row::<2, GREY>(job, image_row, col0, row, bt, counts)
}

/// Crossings prepared ahead of their compositing: the bins and positions of
/// their samples, their path length per sample and where they start.
/// Preparing a batch is independent work (the CPU overlaps it); only the
/// compositing is a chain along the ray.
pub(super) const BATCH: usize = 8;

pub(super) struct Batch {
    /// `w[s * BATCH + j]`, `off[s * BATCH + j]`: sample `s` of crossing `j`.
    pub(super) w: Vec<f64>,
    pub(super) off: Vec<i32>,
    /// Per crossing `j` (lane `j` of each array): its corner values and
    /// the fractional coordinates of its first sample and their step
    /// ([`prepare_batch`]'s inputs), recorded by the cell walk and prepared
    /// together at the flush, one crossing per SIMD lane, so the walk's
    /// branches never wait on the preparation's long dependency chain.
    pub(super) c: [[f32; BATCH]; 8],
    pub(super) p: [[f64; BATCH]; 3],
    pub(super) q: [[f64; BATCH]; 3],
    pub(super) ds: [f64; BATCH],
    pub(super) t0: [f64; BATCH],
    pub(super) n: usize,
}

impl Batch {
    /// An empty batch for `ns` samples per crossing.
    fn new(ns: usize) -> Self {
        Batch {
            // (One sample over: the AVX-512 compositing reads 8 lanes from a
            // crossing's own, [`avx512_vr::composite_pair`].)
            w: vec![0.0; BATCH * (ns + 1)],
            off: vec![0; BATCH * ns],
            c: [[0.0; BATCH]; 8],
            p: [[0.0; BATCH]; 3],
            q: [[0.0; BATCH]; 3],
            ds: [0.0; BATCH],
            t0: [0.0; BATCH],
            n: 0,
        }
    }
}

/// One image row, ray by ray: walk the bricks front to back and their cells,
/// preparing crossings in batches and compositing each batch, until the ray
/// leaves the region or (early termination) is opaque.
#[inline(always)]
pub(super) fn render_row<const L: u8, const GREY: bool>(
    job: &RowJob,
    image_row: usize,
    col0: usize,
    row: &mut [Pixel],
    bt: &mut Batch,
    counts: &mut KernelCounts,
) {
    let RowJob { volume, lens, tf, opt, rect, k, lines } = *job;
    let mut events: Vec<(f64, f64, [f64; 3])> = Vec::new();
    // (Counted in locals, not through `counts`: the walk's stores were
    // kept in memory.)
    let (mut sampled, mut skipped_cells, mut skipped_bricks) = (0u64, 0u64, 0u64);
    for (c, px) in row.iter_mut().enumerate() {
        let w = RayWalk::new(&volume.tree, lens, image_row, rect.x0 + col0 + c);
        let ray = &w.ray;
        let inv_unit = match opt.path_unit {
            PathUnit::Code => 1.0,
            PathUnit::Depth => 1.0 / (ray.t_max - ray.t_min),
        };
        if let Some(l) = lines {
            l.events(lens, image_row, rect.x0 + col0 + c, &mut events);
        }
        let mut ev = 0;
        let mut acc = Acc::START;
        bt.n = 0;
        let mut go = w.walk(
            |b, _, _| {
                let cov = k.coverage.as_ref().map_or(Coverage::Full, |c| c[b]);
                if cov == Coverage::Empty {
                    skipped_bricks += 1;
                    return None;
                }
                Some((cov, &volume.data[b], w.geometry(b)))
            },
            |&(cov, data, ref geo), _, cell, ta, tb| {
                let base = cell[0] + geo.sx * cell[1] + geo.sy * cell[2];
                let corners = corners(data, geo, base);
                if cov == Coverage::Partial {
                    let (lo, hi) = range8(&corners.map(f64::from));
                    if hi < k.support.0 || lo > k.support.1 {
                        skipped_cells += 1;
                        return true;
                    }
                }
                sampled += 1;
                let dt = (tb - ta) * k.inv_ns;
                let tm = ta + 0.5 * dt;
                // (Through i64: one conversion instruction, not usize's four.)
                let p = [0, 1, 2].map(|a| geo.a0[a] - cell[a] as i64 as f64 + tm * geo.bd[a]);
                let q = [0, 1, 2].map(|a| dt * geo.bd[a]);
                // (bt.n < BATCH here: a full batch is flushed at once; the
                // mask drops the bounds checks.)
                let j = bt.n & (BATCH - 1);
                for (m, &c) in corners.iter().enumerate() {
                    bt.c[m][j] = c;
                }
                for a in 0..3 {
                    bt.p[a][j] = p[a];
                    bt.q[a][j] = q[a];
                }
                bt.ds[j] = dt * inv_unit;
                bt.t0[j] = ta;
                bt.n += 1;
                if bt.n == BATCH {
                    return flush::<L, GREY>(&mut acc, bt, k, tf, &events, &mut ev);
                }
                true
            },
        );
        if go {
            go = flush::<L, GREY>(&mut acc, bt, k, tf, &events, &mut ev);
        }
        if !go {
            counts.stopped += 1;
        }
        for e in &events[ev..] {
            acc.line(e.1, e.2, GREY);
        }
        *px = acc.pixel();
    }
    counts.sampled += sampled;
    counts.skipped_cells += skipped_cells;
    counts.skipped_bricks += skipped_bricks;
}

/// Prepare the batch's crossings, then composite them in order (annotation
/// lines go in at their depth); false once the ray is opaque (the rest is
/// dropped). `L`: the kernel (0 portable, 1 AVX2+FMA, 2 AVX-512), never
/// above what `SimdChoice::resolve` found on this CPU.
#[inline(always)]
fn flush<const L: u8, const GREY: bool>(
    acc: &mut Acc,
    bt: &mut Batch,
    k: &Kernel,
    tf: &TfLookup,
    events: &[(f64, f64, [f64; 3])],
    ev: &mut usize,
) -> bool {
    let n = bt.n;
    bt.n = 0;
    let mut lines = |acc: &mut Acc, t0: f64| {
        while *ev < events.len() && events[*ev].0 <= t0 {
            acc.line(events[*ev].1, events[*ev].2, GREY);
            *ev += 1;
        }
    };
    #[cfg(target_arch = "x86_64")]
    if L == 2 {
        // SAFETY: L is 2 only in the AVX-512 instance, which runs only where
        // `SimdChoice::resolve` found the CPU has AVX-512.
        unsafe {
            if k.zero_inside {
                avx512_vr::prepare_batch::<true>(bt, k)
            } else {
                avx512_vr::prepare_batch::<false>(bt, k)
            }
            for j in (0..n).step_by(2) {
                let pair = avx512_vr::composite_pair::<GREY>(bt, j, k, tf);
                for (h, jj) in [j, j + 1].into_iter().enumerate().take(n - j) {
                    lines(acc, bt.t0[jj]);
                    avx512_vr::join(acc, pair, h);
                    if !go_ray(acc, GREY, k.t_stop) {
                        return false;
                    }
                }
            }
        }
        return true;
    }
    #[cfg(target_arch = "x86_64")]
    if L == 1 {
        // SAFETY: L is 1 only in the AVX2+FMA instance, which runs only
        // where `SimdChoice::resolve` found the CPU has AVX2 and FMA.
        unsafe {
            if k.zero_inside {
                avx::prepare_batch::<true>(bt, k)
            } else {
                avx::prepare_batch::<false>(bt, k)
            }
        }
    }
    if L == 0 {
        if k.zero_inside {
            prepare_batch::<true>(bt, k);
        } else {
            prepare_batch::<false>(bt, k);
        }
    }
    for j in 0..n {
        lines(acc, bt.t0[j]);
        let (w, off) = (&bt.w[j..], &bt.off[j..]);
        #[cfg(target_arch = "x86_64")]
        if L == 1 {
            // SAFETY: as said.
            unsafe { avx::composite::<GREY>(acc, bt.ds[j], k, tf, w, off) };
        }
        if L == 0 {
            composite::<GREY>(acc, bt.ds[j], k, tf, w, off);
        }
        if !go_ray(acc, GREY, k.t_stop) {
            return false;
        }
    }
    true
}

/// Whether a ray still transmits more than `t_stop` in some channel.
#[inline(always)]
pub(super) fn go_ray(acc: &Acc, grey: bool, t_stop: f64) -> bool {
    let n = if grey { 1 } else { 3 };
    !acc.t[..n].iter().all(|&t| t < t_stop)
}

/// Prepare every lane of a batch (lanes past `bt.n` hold stale crossings,
/// computed and never used), one crossing per lane: the interpolant at the
/// 4 nodes, then per sample the position `w` in its bin and the offset of
/// the bin's row (in f64s) in the kernel table (portable; the AVX one, 4
/// lanes per register, in scalar form without fused multiply-adds).
/// `ZERO`: zero lies inside the table, so the values themselves are needed
/// (exactly 0 in a cell of zeros, yt's `isnormal`).
#[inline(always)]
fn prepare_batch<const ZERO: bool>(bt: &mut Batch, k: &Kernel) {
    const B: usize = BATCH;
    let c = bt.c.map(|cm| cm.map(f64::from));
    let (p, q) = (&bt.p, &bt.q);
    let mut v = [[0.0; B]; 4];
    for (vi, &u) in v.iter_mut().zip(&k.nodes) {
        for j in 0..B {
            let fx = fmadd(u, q[0][j], p[0][j]);
            let fy = fmadd(u, q[1][j], p[1][j]);
            let fz = fmadd(u, q[2][j], p[2][j]);
            let lerp = |a: f64, b: f64, f: f64| fmadd(b - a, f, a);
            let c00 = lerp(c[0][j], c[1][j], fx);
            let c10 = lerp(c[2][j], c[3][j], fx);
            let c01 = lerp(c[4][j], c[5][j], fx);
            let c11 = lerp(c[6][j], c[7][j], fx);
            let val = lerp(lerp(c00, c10, fy), lerp(c01, c11, fy), fz);
            // The bin coordinate x = v / dbin + 1 - x0 / dbin is linear in
            // v, so it is interpolated from the nodes' (the weights sum to
            // 1), unless the values themselves are needed.
            vi[j] = if ZERO { val } else { fmadd(val, k.xs, k.xoff) };
        }
    }
    for s in 0..k.ns {
        let l = [0, 1, 2, 3].map(|i| k.lag[i * k.ns4 + s]);
        let (w, off) = (&mut bt.w[s * B..(s + 1) * B], &mut bt.off[s * B..(s + 1) * B]);
        for j in 0..B {
            let mut x = fmadd(l[3], v[3][j], fmadd(l[2], v[2][j], fmadd(l[1], v[1][j], l[0] * v[0][j])));
            let zero = ZERO && x.abs() < f64::MIN_POSITIVE;
            if ZERO {
                x = fmadd(x, k.xs, k.xoff);
            }
            let (f, wf) = crate::transfer::kernel_bin(x, zero, k.top);
            w[j] = wf;
            // SAFETY: f is an integer in [0, nbins] (`kernel_bin`).
            off[j] = unsafe { (f * 12.0).to_int_unchecked::<i32>() };
        }
    }
}

/// `a b + c`, unfused (the portable kernel).
#[inline(always)]
fn fmadd(a: f64, b: f64, c: f64) -> f64 {
    a * b + c
}

/// Composite one prepared crossing (portable): two interleaved chains of
/// transmittance products `P` and gathered emission `S = sum P e`, joined,
/// then `C += T S ds`, `T *= P`.
#[inline(always)]
fn composite<const GREY: bool>(acc: &mut Acc, ds: f64, k: &Kernel, tf: &TfLookup, wbuf: &[f64], obuf: &[i32]) {
    let rows = tf.rows.as_ptr() as *const f64;
    let step = |pr: &mut [f64; 4], sm: &mut [f64; 4], s: usize| {
        // SAFETY: offsets are 12 x a row index in [0, nbins]
        // (`prepare_batch`), so they point at a whole row.
        let e = unsafe { &*(rows.add(obuf[s * BATCH] as usize) as *const crate::transfer::KernelRow) }
            .eval(wbuf[s * BATCH]);
        let mut m = [0.0; 4];
        for ch in 0..4 {
            let e = e[ch];
            sm[ch] += pr[ch] * e;
            m[ch] = pos(1.0 - e * ds);
        }
        if GREY {
            m = [m[3]; 4];
        }
        for ch in 0..4 {
            pr[ch] *= m[ch];
        }
    };
    let (nb, na) = (k.ns / 2, k.ns - k.ns / 2);
    let (mut pa, mut sa, mut pb, mut sb) = ([1.0; 4], [0.0; 4], [1.0; 4], [0.0; 4]);
    for s in 0..nb {
        step(&mut pa, &mut sa, s);
        step(&mut pb, &mut sb, na + s);
    }
    if na > nb {
        step(&mut pa, &mut sa, nb);
    }
    for ch in 0..4 {
        let sum = (sa[ch] + pa[ch] * sb[ch]) * ds;
        acc.c[ch] += acc.t[ch] * sum;
        acc.t[ch] *= pa[ch] * pb[ch];
    }
}

/// Accumulated colour and transmittance in four lanes (R, G, B, and alpha
/// or unused), the layout the SIMD path keeps in one register.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
pub(super) struct Acc {
    pub(super) c: [f64; 4],
    pub(super) t: [f64; 4],
}

impl Acc {
    /// An annotation line of coverage `a` and colour `rgb` in front of what
    /// follows: `C += T a rgb`, `T *= 1 - a`.
    #[inline]
    pub(super) fn line(&mut self, a: f64, rgb: [f64; 3], grey: bool) {
        for (ch, &v) in rgb.iter().enumerate() {
            let t = if grey { self.t[0] } else { self.t[ch] };
            self.c[ch] += t * a * v;
        }
        for ch in 0..4 {
            self.t[ch] *= 1.0 - a;
        }
    }

    pub(super) const START: Acc = Acc { c: [0.0; 4], t: [1.0; 4] };

    pub(super) fn pixel(&self) -> Pixel {
        Pixel {
            c: [self.c[0] as f32, self.c[1] as f32, self.c[2] as f32],
            t: [self.t[0] as f32, self.t[1] as f32, self.t[2] as f32],
        }
    }
}

/// `max(x, 0)` without NaN handling (x is never NaN here).
#[inline(always)]
pub(super) fn pos(x: f64) -> f64 {
    if x > 0.0 {
        x
    } else {
        0.0
    }
}

/// The interpolant of a register of crossings at the kernel's 4 nodes
/// (`c`: corner values, `p`: first-sample coordinates, `q`: their step),
/// as bin coordinates unless `ZERO`, with one vector width's intrinsics:
/// the AVX2 and AVX-512 preparations' common part.
#[cfg(target_arch = "x86_64")]
macro_rules! node_values {
    ($fmadd:ident, $sub:ident, $set1:ident, $c:expr, $p:expr, $q:expr, $k:expr, $xs:expr, $xoff:expr, $zero:expr) => {{
        let (c, p, q) = (&$c, &$p, &$q);
        let d = [$sub(c[1], c[0]), $sub(c[3], c[2]), $sub(c[5], c[4]), $sub(c[7], c[6])];
        $k.nodes.map(|u| {
            let u = $set1(u);
            let fx = $fmadd(u, q[0], p[0]);
            let fy = $fmadd(u, q[1], p[1]);
            let fz = $fmadd(u, q[2], p[2]);
            let c00 = $fmadd(d[0], fx, c[0]);
            let c10 = $fmadd(d[1], fx, c[2]);
            let c01 = $fmadd(d[2], fx, c[4]);
            let c11 = $fmadd(d[3], fx, c[6]);
            let c0 = $fmadd($sub(c10, c00), fy, c00);
            let c1 = $fmadd($sub(c11, c01), fy, c01);
            let val = $fmadd($sub(c1, c0), fz, c0);
            if $zero {
                val
            } else {
                $fmadd(val, $xs, $xoff)
            }
        })
    }};
}

#[cfg(target_arch = "x86_64")]
mod avx;
#[cfg(target_arch = "x86_64")]
pub(super) mod avx512_vr;
