//! Pre-integrated sampling of a colour transfer function (Engel, Kraus &
//! Ertl 2001): each of a crossing's `n` segments takes the transfer
//! function's *mean* over the values it spans, not its value at one point.
//!
//! Along a segment the value is taken as linear between the interpolant at
//! the segment's two ends, `x_a` and `x_b` (bin coordinates). The mean of
//! each lane (emission R, G, B and absorption) is then exact:
//! `(E(x_b) - E(x_a)) / (x_b - x_a)`, where `E` is the lane's integral over
//! the bin coordinate, a cubic in each bin (the table's rows are quadratics,
//! [`crate::transfer::KernelRow`]) tabulated once per render
//! ([`Integrals`]). Where the ends are closer than `1e-6` bins the value at
//! the midpoint is used (the limit, without the cancellation). The segment
//! is then composited as a sample is, `C += T e ds`, `T *= max(0, 1 - e
//! ds)`, so as the segments shrink the render converges to the sampled
//! one's limit; a layer thinner than a segment's value span is never
//! missed or hit by chance, which is where point sampling aliases.
//!
//! It is a portable ray-by-ray kernel (no packets, no SIMD intrinsics: the
//! single SIMD source of issue 26 is to carry it), so it is opt-in
//! (`--preintegrate`); the same image for any P and thread count, as every
//! kernel.

use super::emission::{coverage, go_ray, pos, stop_threshold, support, Acc};
use super::walk::{corners, range8, tile_segments, Coverage, RayWalk, TILE_ROWS};
use super::{KernelCounts, PathUnit, RenderOptions};
use crate::camera::Lens;
use crate::image::PartialImage;
use crate::transfer::{kernel_bin, TfLookup};
use crate::volume::Volume;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Below this span of a segment's ends (in bins) its midpoint's value is
/// taken instead of the difference quotient.
const TINY_SPAN: f64 = 1e-6;

/// The integral of each lane of the kernel's table over the bin
/// coordinate, a cubic per bin: `E(f + w) = b + w (q0 + w (q1 / 2 + w q2 /
/// 3))` with row `f`'s quadratics `q` and `b` the integral of rows `0 ..
/// f` (each over its bin, `w` from 0 to 1). Row `f` holds `[b, q0, q1 / 2,
/// q2 / 3]` lane by lane, so a lookup divides nothing.
pub(super) struct Integrals {
    rows: Vec<[[f64; 4]; 4]>,
}

impl Integrals {
    pub(super) fn new(tf: &TfLookup) -> Integrals {
        let mut rows = Vec::with_capacity(tf.rows.len());
        let mut acc = [0.0f64; 4];
        for r in &tf.rows {
            let q: [[f64; 4]; 3] = [
                std::array::from_fn(|c| r.0[c]),
                std::array::from_fn(|c| r.0[4 + c] / 2.0),
                std::array::from_fn(|c| r.0[8 + c] / 3.0),
            ];
            rows.push([acc, q[0], q[1], q[2]]);
            for (c, a) in acc.iter_mut().enumerate() {
                *a += q[0][c] + q[1][c] + q[2][c];
            }
        }
        Integrals { rows }
    }

    /// `E` at bin coordinate `x` (clamped as the kernel clamps: below the
    /// table the integral is 0, above it the whole table's).
    #[inline(always)]
    fn at(&self, x: f64, top: f64) -> [f64; 4] {
        let (f, w) = kernel_bin(x, false, top);
        let [b, q0, q1, q2] = &self.rows[f as usize];
        std::array::from_fn(|c| b[c] + w * (q0[c] + w * (q1[c] + w * q2[c])))
    }
}

/// The rows of `img` with pre-integrated segments (what
/// [`super::emission::render_counted`] runs with `opt.preintegrate`, once
/// it has found the image non-empty).
pub(super) fn render_rows(
    img: &mut PartialImage,
    volume: &Volume,
    lens: &dyn Lens,
    tf: &TfLookup,
    opt: &RenderOptions,
    lines: Option<&crate::annotate::LineSet>,
    progress: Option<&AtomicUsize>,
) -> KernelCounts {
    let rect = img.rect;
    let ints = Integrals::new(tf);
    let ns = opt.samples_per_cell.max(1);
    let support = support(tf);
    let coverage: Option<Vec<Coverage>> = opt.skip_empty.then(|| coverage(volume, support));
    let t_stop = stop_threshold(opt, tf);
    let (xs, xoff, top) = (tf.idbin, 1.0 - tf.x0 * tf.idbin, tf.nbins as f64);
    let counts = img.pixels.par_chunks_mut(rect.w * TILE_ROWS).enumerate().map(|(t, rows)| {
        let mut counts = KernelCounts::default();
        if crate::interrupt::requested() {
            return counts;
        }
        counts.portable_rows += (rows.len() / rect.w) as u64;
        let mut events: Vec<(f64, f64, [f64; 3])> = Vec::new();
        tile_segments(rows, rect.w, t, |r, c0, seg| {
            let image_row = rect.y0 + r;
            for (c, px) in seg.iter_mut().enumerate() {
                let col = rect.x0 + c0 + c;
                let w = RayWalk::new(&volume.tree, lens, image_row, col);
                let inv_unit = match opt.path_unit {
                    PathUnit::Code => 1.0,
                    PathUnit::Depth => 1.0 / (w.ray.t_max - w.ray.t_min),
                };
                if let Some(l) = lines {
                    l.events(lens, image_row, col, &mut events);
                }
                let mut ev = 0;
                let mut acc = Acc::START;
                let go = w.walk(
                    |b, _, _| {
                        if coverage.as_ref().is_some_and(|cv| cv[b] == Coverage::Empty) {
                            counts.skipped_bricks += 1;
                            return None;
                        }
                        Some((&volume.data[b], w.geometry(b)))
                    },
                    |&(data, ref geo), _, cell, ta, tb| {
                        let c = corners(data, geo, geo_base(geo, cell)).map(f64::from);
                        if coverage.is_some() {
                            let (lo, hi) = range8(&c);
                            if hi < support.0 || lo > support.1 {
                                counts.skipped_cells += 1;
                                return true;
                            }
                        }
                        counts.sampled += 1;
                        while ev < events.len() && events[ev].0 <= ta {
                            acc.line(events[ev].1, events[ev].2, tf.grey);
                            ev += 1;
                        }
                        let dt = (tb - ta) / ns as f64;
                        let ds = dt * inv_unit;
                        // The interpolant (as a bin coordinate) at the
                        // segments' ends t = ta + k dt, k = 0 ..= n.
                        let at = |k: usize| {
                            let t = ta + k as f64 * dt;
                            let f = [0, 1, 2].map(|a| geo.a0[a] - cell[a] as i64 as f64 + t * geo.bd[a]);
                            let lerp = |a: f64, b: f64, u: f64| (b - a) * u + a;
                            let c00 = lerp(c[0], c[1], f[0]);
                            let c10 = lerp(c[2], c[3], f[0]);
                            let c01 = lerp(c[4], c[5], f[0]);
                            let c11 = lerp(c[6], c[7], f[0]);
                            lerp(lerp(c00, c10, f[1]), lerp(c01, c11, f[1]), f[2]) * xs + xoff
                        };
                        let mut xa = at(0);
                        let mut ea = ints.at(xa, top);
                        for k in 1..=ns {
                            let xb = at(k);
                            let eb = ints.at(xb, top);
                            let span = xb - xa;
                            let e: [f64; 4] = if span.abs() > TINY_SPAN {
                                std::array::from_fn(|ch| (eb[ch] - ea[ch]) / span)
                            } else {
                                let (f, wf) = kernel_bin(0.5 * (xa + xb), false, top);
                                tf.rows[f as usize].eval(wf)
                            };
                            segment(&mut acc, e, ds, tf.grey);
                            (xa, ea) = (xb, eb);
                        }
                        go_ray(&acc, tf.grey, t_stop)
                    },
                );
                if !go {
                    counts.stopped += 1;
                }
                for e in &events[ev..] {
                    acc.line(e.1, e.2, tf.grey);
                }
                *px = acc.pixel();
            }
        });
        if let Some(p) = progress {
            p.fetch_add(rows.len() / rect.w, Ordering::Relaxed);
        }
        counts
    });
    counts.reduce(KernelCounts::default, |a, b| a + b)
}

#[inline(always)]
fn geo_base(geo: &super::walk::BrickGeometry, cell: [usize; 3]) -> usize {
    cell[0] + geo.sx * cell[1] + geo.sy * cell[2]
}

/// Composite one segment of mean emission/absorption `e` and length `ds`.
#[inline(always)]
fn segment(acc: &mut Acc, e: [f64; 4], ds: f64, grey: bool) {
    let m: [f64; 4] = if grey { [pos(1.0 - e[3] * ds); 4] } else { std::array::from_fn(|c| pos(1.0 - e[c] * ds)) };
    for ch in 0..4 {
        acc.c[ch] += acc.t[ch] * e[ch] * ds;
        acc.t[ch] *= m[ch];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transfer::ColorTransferFunction;

    #[test]
    fn the_integrals_differentiate_to_the_table() {
        let mut tf = ColorTransferFunction::new((0.0, 1.0), 64, false).unwrap();
        tf.add_gaussian(0.4, 0.002, [0.2, 0.7, 1.0, 0.9]);
        let lk = tf.lookup();
        let ints = Integrals::new(&lk);
        let top = lk.nbins as f64;
        // The difference quotient over a tiny span is the table's value.
        for i in 1..600 {
            let x = 1.0 + (top - 1.0) * i as f64 / 600.0;
            let h = 1e-5;
            let (a, b) = (ints.at(x - h, top), ints.at(x + h, top));
            let (f, w) = kernel_bin(x, false, top);
            let want = lk.rows[f as usize].eval(w);
            for c in 0..4 {
                let got = (b[c] - a[c]) / (2.0 * h);
                assert!((got - want[c]).abs() < 1e-6 * (1.0 + want[c].abs()), "x {x} lane {c}: {got} vs {}", want[c]);
            }
        }
        // Flat outside the table.
        assert_eq!(ints.at(-5.0, top), [0.0; 4]);
        assert_eq!(ints.at(top + 3.0, top), ints.at(top, top));
    }
}
