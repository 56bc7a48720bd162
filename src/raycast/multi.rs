//! Multivariate transfer functions ([`crate::transfer::multi`]) and
//! gradient lighting ([`Light`]): every field's interpolant per cell
//! crossing, the tables evaluated per sample, with empty-space skipping and
//! early termination ([`MultiWork`]). Portable code.

use super::emission::{go_ray, pos, Acc};
use super::walk::{corners, crossing, range8, BrickGeometry, Coverage, Crossing, RayWalk};
use super::{KernelCounts, PathUnit, RenderOptions};
use crate::camera::{Lens, PixelRect};
use crate::image::PartialImage;
use crate::volume::{BrickData, Volume};
use glam::DVec3;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Gradient lighting (no shadows): emission is shaded by the angle between
/// the first field's gradient and the light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// Unit vector towards the light, world coordinates.
    pub dir: DVec3,
    /// Per-channel strength of the diffuse term.
    pub rgb: [f64; 3],
    /// yt 4.4.3's model (`--yt-light`): finite differences over 0.05 of a
    /// cell, emission `(1 - b) E (1 + dot L)` (quadratic in the table), grey
    /// absorption by the sum of the colour emissions. Else the sound one:
    /// the trilinear interpolant's exact gradient in physical units,
    /// emission `E ds (1 + dot L)` (clamped at 0), absorption unchanged.
    pub yt: bool,
}

impl Light {
    /// The unit direction of decreasing values (`-grad/|grad|`, 0 where the
    /// gradient vanishes) of the trilinear interpolant of corner values `c`
    /// (order 000, 100, 010, 110, 001, 101, 011, 111) at fractional
    /// coordinates `f`; `ih` are the inverse cell widths.
    #[inline]
    fn normal(&self, c: &[f64; 8], f: [f64; 3], ih: [f64; 3]) -> DVec3 {
        let tri = |x: f64, y: f64, z: f64| trilinear(c, x, y, z);
        let g = if self.yt {
            // yt's eval_gradient: steps of 0.05 in the cell's fractions; at
            // the lower edge the lower point is 0, not f - 0.05.
            let mut g = [0.0; 3];
            for a in 0..3 {
                let (lo, hi) = if f[a] >= 0.95 {
                    (f[a] - 0.05, f[a])
                } else if f[a] <= 0.05 {
                    (0.0, f[a] + 0.05)
                } else {
                    (f[a] - 0.05, f[a] + 0.05)
                };
                let (mut pl, mut ph) = (f, f);
                pl[a] = lo;
                ph[a] = hi;
                g[a] = (tri(ph[0], ph[1], ph[2]) - tri(pl[0], pl[1], pl[2])) / (hi - lo);
            }
            DVec3::from_array(g)
        } else {
            let [x, y, z] = f;
            let (dx, dy, dz) = (
                (1.0 - y) * (1.0 - z) * (c[1] - c[0])
                    + y * (1.0 - z) * (c[3] - c[2])
                    + (1.0 - y) * z * (c[5] - c[4])
                    + y * z * (c[7] - c[6]),
                (1.0 - x) * (1.0 - z) * (c[2] - c[0])
                    + x * (1.0 - z) * (c[3] - c[1])
                    + (1.0 - x) * z * (c[6] - c[4])
                    + x * z * (c[7] - c[5]),
                (1.0 - x) * (1.0 - y) * (c[4] - c[0])
                    + x * (1.0 - y) * (c[5] - c[1])
                    + (1.0 - x) * y * (c[6] - c[2])
                    + x * y * (c[7] - c[3]),
            );
            DVec3::new(dx * ih[0], dy * ih[1], dz * ih[2])
        };
        let n = g.length();
        if n > 0.0 && n.is_finite() {
            -g / n
        } else {
            DVec3::ZERO
        }
    }
}

/// The trilinear interpolant of corner values `c` (order 000, 100, 010,
/// 110, 001, 101, 011, 111) at fractional coordinates `(x, y, z)`.
#[inline(always)]
fn trilinear(c: &[f64; 8], x: f64, y: f64, z: f64) -> f64 {
    let c00 = c[0] + (c[1] - c[0]) * x;
    let c10 = c[2] + (c[3] - c[2]) * x;
    let c01 = c[4] + (c[5] - c[4]) * x;
    let c11 = c[6] + (c[7] - c[6]) * x;
    let c0 = c00 + (c10 - c00) * y;
    let c1 = c01 + (c11 - c01) * y;
    c0 + (c1 - c0) * z
}

/// One table a multivariate sample reads, as empty-space skipping tests it:
/// the table is 0 where its field's values miss its live interval, or
/// where its weight table's field misses that table's.
#[derive(Clone, Copy, Debug)]
struct TableTest {
    field: usize,
    live: Option<(f64, f64)>,
    weight: Option<(usize, Option<(f64, f64)>)>,
}

impl TableTest {
    /// The table is exactly 0 wherever field `f` lies in `range(f)`.
    fn dead(&self, range: &impl Fn(usize) -> (f64, f64)) -> bool {
        let miss = |f: usize, live: Option<(f64, f64)>| {
            let (lo, hi) = range(f);
            live.is_none_or(|(a, b)| hi <= a || lo >= b)
        };
        miss(self.field, self.live) || self.weight.is_some_and(|(f, l)| miss(f, l))
    }

    /// No cell inside these ranges can find the table dead.
    fn inside(&self, range: &impl Fn(usize) -> (f64, f64)) -> bool {
        let within = |f: usize, live: Option<(f64, f64)>| {
            let (lo, hi) = range(f);
            live.is_some_and(|(a, b)| lo > a && hi < b)
        };
        within(self.field, self.live) && self.weight.is_none_or(|(f, l)| within(f, l))
    }
}

/// Empty-space skipping and early termination of a multivariate render.
///
/// **Skipping** (exact): a sample whose read tables (R, G, B, plus A with
/// grey opacity or channels 3-5 with extinction) are all 0 changes
/// nothing, lit or not. A table is 0 where its field misses its
/// [`FieldTable::live`](crate::transfer::multi::FieldTable::live) interval
/// or its weight table's does; the samples of a cell lie in its 8 corners'
/// range (trilinear interpolation). Bricks where any field has a NaN or
/// infinite vertex value are never skipped (`0 * NaN` is NaN).
///
/// **Termination** (bounded): with per-channel absorption, non-negative
/// tables and weight fields, and each sample's `j = e ds` below 1, what the
/// rest of a ray adds to channel `c` is at most `T_c` (times the largest
/// shading factor `1 + |rgb|` of a sound-model light), so a ray stops once
/// every `T_c` is below `eps` over that factor. Grey opacity (emission and
/// absorption from independent tables: no bound), emission-only functions
/// and yt's light model never stop early.
struct MultiWork {
    coverage: Option<Vec<Coverage>>,
    tests: Vec<TableTest>,
    /// The fields the tests read.
    fields: Vec<usize>,
    t_stop: f64,
}

impl MultiWork {
    fn new(
        fields: &[&Volume],
        tf: &crate::transfer::multi::MultiVariate,
        light: Option<&Light>,
        opt: &RenderOptions,
    ) -> Self {
        let mut chans = vec![0, 1, 2];
        if tf.grey_opacity {
            chans.push(3);
        } else if tf.extinction {
            chans.extend([3, 4, 5]);
        }
        let mut tables: Vec<usize> = chans.iter().map(|&c| tf.channels[c]).collect();
        tables.sort_unstable();
        tables.dedup();
        let tests: Vec<TableTest> = tables
            .iter()
            .map(|&t| {
                let ft = &tf.tables[t];
                TableTest {
                    field: ft.field,
                    live: ft.live(),
                    weight: ft.weight_table.map(|w| (tf.tables[w].field, tf.tables[w].live())),
                }
            })
            .collect();
        let mut used: Vec<usize> =
            tests.iter().flat_map(|t| [Some(t.field), t.weight.map(|w| w.0)]).flatten().collect();
        used.sort_unstable();
        used.dedup();
        let ranges: Vec<&[(f32, f32, bool)]> = fields.iter().map(|f| f.vertex_ranges()).collect();
        let finite_tables = tf.tables.iter().all(|t| t.y.iter().all(|y| y.is_finite()));
        let coverage = (opt.skip_empty && finite_tables).then(|| {
            (0..fields[0].data.len())
                .map(|b| {
                    let finite = ranges.iter().all(|r| !r[b].2 && r[b].0.is_finite() && r[b].1.is_finite());
                    let range = |f: usize| (ranges[f][b].0 as f64, ranges[f][b].1 as f64);
                    if !finite || tests.iter().any(|t| t.inside(&range)) {
                        Coverage::Full
                    } else if tests.iter().all(|t| t.dead(&range)) {
                        Coverage::Empty
                    } else {
                        Coverage::Partial
                    }
                })
                .collect()
        });
        let non_negative = tf.tables.iter().all(|t| t.y.iter().all(|&y| y >= 0.0))
            && tf.tables.iter().filter_map(|t| t.weight_field).all(|w| ranges[w].iter().all(|r| !r.2 && r.0 >= 0.0));
        let bounded = !tf.emission_only && !tf.grey_opacity && non_negative && !light.is_some_and(|l| l.yt);
        let shade = light.map_or(1.0, |l| 1.0 + l.rgb.iter().fold(0.0f64, |m, c| m.max(c.abs())));
        let t_stop = match opt.early_termination {
            Some(eps) if eps > 0.0 && bounded => eps / shade,
            _ => 0.0,
        };
        MultiWork { coverage, tests, fields: used, t_stop }
    }
}

/// Crossings a multivariate ray records before compositing them (then, if
/// the ray is not yet opaque, the walk goes on).
const MULTI_CHUNK: usize = 16;

/// Render with a multivariate transfer function ([`crate::transfer::multi`]):
/// `fields[i]` holds the vertex values of the function's field `i`, all
/// built on one kd-tree. The traversal and the cell crossings are the
/// single-field path's; per crossing every field's interpolant is a cubic
/// along the ray, and every sample evaluates the tables. Empty-space
/// skipping and early termination as [`MultiWork`] states. Portable code
/// (no SIMD path): bit-identical for any thread count. Returns the image
/// and what the kernel did; adds the image rows to `progress` as they are
/// done (for a progress display).
// (The function's three parts, `fields`, `tf` and `light`, are what
// `Shading::Multi` holds; then the arguments of every render.)
#[allow(clippy::too_many_arguments)]
pub fn render_multi(
    fields: &[&Volume],
    lens: &dyn Lens,
    tf: &crate::transfer::multi::MultiVariate,
    light: Option<&Light>,
    opt: &RenderOptions,
    rect: PixelRect,
    lines: Option<&crate::annotate::LineSet>,
    progress: Option<&AtomicUsize>,
) -> crate::error::Result<(PartialImage, KernelCounts)> {
    let mut img = PartialImage::try_clear(rect)?;
    let lines = lines.filter(|l| !l.segments.is_empty());
    let Some(first) = fields.first() else {
        return Err(crate::error::Error::invalid("a multivariate render needs at least one field"));
    };
    if fields.len() != tf.fields.len() || fields.iter().any(|f| f.data.len() != first.data.len()) {
        return Err(crate::error::Error::invalid("multivariate render: the fields' bricks differ"));
    }
    if rect.is_empty() || (first.tree.bricks.is_empty() && lines.is_none()) {
        return Ok((img, KernelCounts::default()));
    }
    let work = MultiWork::new(fields, tf, light, opt);
    let ns = opt.samples_per_cell.max(1);
    let inv_ns = 1.0 / ns as f64;
    let nf = fields.len();
    let grey = tf.grey_opacity;
    let counts = img.pixels.par_chunks_mut(rect.w).enumerate().map(|(r, row)| {
        if crate::interrupt::requested() {
            return KernelCounts::default();
        }
        let image_row = rect.y0 + r;
        // (Portable code only.)
        let mut counts = KernelCounts { portable_rows: 1, ..KernelCounts::default() };
        let mut st = MultiRay {
            crossings: Vec::with_capacity(MULTI_CHUNK * nf),
            lit: Vec::new(),
            events: Vec::new(),
            ev: 0,
            dvs: vec![0.0; nf],
            d: vec![[0.0f64; 3]; nf],
            v: vec![0.0; tf.tables.len()],
            acc: Acc::START,
        };
        let mut cell_ranges = vec![(0.0, 0.0); nf];
        for (c, px) in row.iter_mut().enumerate() {
            let w = RayWalk::new(&first.tree, lens, image_row, rect.x0 + c);
            let ray = &w.ray;
            let inv_unit = match opt.path_unit {
                PathUnit::Code => 1.0,
                PathUnit::Depth => 1.0 / (ray.t_max - ray.t_min),
            };
            st.crossings.clear();
            st.lit.clear();
            st.events.clear();
            if let Some(l) = lines {
                l.events(lens, image_row, rect.x0 + c, &mut st.events);
            }
            st.ev = 0;
            st.acc = Acc::START;
            let mut go = w.walk(
                |b, _, _| {
                    let cov = work.coverage.as_ref().map_or(Coverage::Full, |c| c[b]);
                    if cov == Coverage::Empty {
                        counts.skipped_bricks += 1;
                        return None;
                    }
                    Some((cov, w.geometry(b)))
                },
                |&(cov, ref geo), b, cell, ta, tb| {
                    if cov == Coverage::Partial {
                        let base = cell[0] + geo.sx * cell[1] + geo.sy * cell[2];
                        for &f in &work.fields {
                            cell_ranges[f] = range8(&corners(&fields[f].data[b], geo, base).map(f64::from));
                        }
                        if work.tests.iter().all(|t| t.dead(&|f| cell_ranges[f])) {
                            counts.skipped_cells += 1;
                            return true;
                        }
                    }
                    for f in fields {
                        st.crossings.push(crossing(&f.data[b], geo, cell, ta, tb, inv_ns, inv_unit));
                    }
                    if light.is_some() {
                        st.lit.push(cell_frame(&first.data[b], geo, cell, ta, tb, inv_ns));
                    }
                    if st.crossings.len() == MULTI_CHUNK * nf {
                        return st.composite(tf, light, ns, grey, work.t_stop, &mut counts.sampled);
                    }
                    true
                },
            );
            if go {
                go = st.composite(tf, light, ns, grey, work.t_stop, &mut counts.sampled);
            }
            if !go {
                counts.stopped += 1;
            }
            for ev in &st.events[st.ev..] {
                st.acc.line(ev.1, ev.2, grey);
            }
            *px = st.acc.pixel();
        }
        if let Some(p) = progress {
            p.fetch_add(1, Ordering::Relaxed);
        }
        counts
    });
    let counts = counts.reduce(KernelCounts::default, |a, b| a + b);
    Ok((img, counts))
}

/// A lit crossing's frame ([`cell_frame`]): field 0's corner values, the
/// fractional coordinates of its first sample and their step, and the
/// inverse cell widths.
type CellFrame = ([f64; 8], [f64; 3], [f64; 3], [f64; 3]);

/// One multivariate ray's state: the crossings recorded and not yet
/// composited (every field's per crossing), the lit frames, the annotation
/// events and the accumulator.
struct MultiRay {
    crossings: Vec<Crossing>,
    /// Lit renders: per crossing, field 0's corners, the fractional
    /// coordinates of sample 0 and their step, and the inverse cell widths.
    lit: Vec<CellFrame>,
    events: Vec<(f64, f64, [f64; 3])>,
    ev: usize,
    dvs: Vec<f64>,
    d: Vec<[f64; 3]>,
    v: Vec<f64>,
    acc: Acc,
}

impl MultiRay {
    /// Composite the recorded crossings in order (adding them to
    /// `sampled`) and clear them; false once every channel's transmittance
    /// is below `t_stop` (the rest is dropped).
    fn composite(
        &mut self,
        tf: &crate::transfer::multi::MultiVariate,
        light: Option<&Light>,
        ns: usize,
        grey: bool,
        t_stop: f64,
        sampled: &mut u64,
    ) -> bool {
        let nf = self.dvs.len();
        let mut e = [0.0f64; 6];
        let MultiRay { crossings, lit, events, ev, dvs, d, v, acc } = self;
        let mut go = true;
        for (gi, group) in crossings.chunks_exact(nf).enumerate() {
            let x0 = &group[0];
            while *ev < events.len() && events[*ev].0 <= x0.t0 {
                acc.line(events[*ev].1, events[*ev].2, grey);
                *ev += 1;
            }
            for (f, x) in group.iter().enumerate() {
                dvs[f] = x.a[0];
                d[f] = [x.a[1], x.a[2], x.a[3]];
            }
            let ds = x0.ds;
            *sampled += 1;
            for u in 0..ns {
                tf.eval(dvs, v, &mut e);
                for f in 0..nf {
                    dvs[f] += d[f][0];
                    d[f][0] += d[f][1];
                    d[f][1] += d[f][2];
                }
                if let Some(l) = light {
                    let (corners, p, q, ih) = &lit[gi];
                    let fr = [0, 1, 2].map(|a| p[a] + u as f64 * q[a]);
                    let dot = l.dir.dot(l.normal(corners, fr, *ih));
                    lit_sample(acc, &e, ds, dot, l, grey);
                    continue;
                }
                if tf.emission_only {
                    for (c, &ec) in acc.c.iter_mut().zip(&e[..3]) {
                        *c += ec * ds;
                    }
                    continue;
                }
                if grey {
                    let w = acc.t[0] * ds;
                    for (c, &ec) in acc.c.iter_mut().zip(&e[..3]) {
                        *c += w * ec;
                    }
                    let a = pos(1.0 - e[3] * ds);
                    for ch in 0..4 {
                        acc.t[ch] *= a;
                    }
                } else {
                    for ch in 0..3 {
                        let j = e[ch] * ds;
                        // Extinction never amplifies: a negative density
                        // (extrapolated vertex values without ghost
                        // zones) gives no scattering, not gain.
                        let k = if tf.extinction { ((e[ch] + e[ch + 3].max(0.0)) * ds).max(0.0) } else { j };
                        acc.c[ch] += acc.t[ch] * j;
                        acc.t[ch] *= pos(1.0 - k);
                    }
                }
            }
            if !go_ray(acc, grey, t_stop) {
                go = false;
                break;
            }
        }
        crossings.clear();
        lit.clear();
        go
    }
}

/// One lit sample (see [`Light`]), front to back.
#[inline]
fn lit_sample(acc: &mut Acc, e: &[f64; 6], ds: f64, dot: f64, l: &Light, grey: bool) {
    let shade = |c: usize| 1.0 + dot * l.rgb[c];
    if l.yt {
        if grey {
            let b = pos(1.0 - ds * (e[0] + e[1] + e[2]));
            for (c, &ec) in e[..3].iter().enumerate() {
                acc.c[c] += acc.t[0] * (1.0 - b) * ec * shade(c);
            }
            for c in 0..4 {
                acc.t[c] *= b;
            }
        } else {
            for (c, &ec) in e[..3].iter().enumerate() {
                let b = pos(1.0 - ds * ec);
                acc.c[c] += acc.t[c] * (1.0 - b) * ec * shade(c);
                acc.t[c] *= b;
            }
        }
    } else if grey {
        let w = acc.t[0] * ds;
        for (c, &ec) in e[..3].iter().enumerate() {
            acc.c[c] += w * ec * pos(shade(c));
        }
        let a = pos(1.0 - e[3] * ds);
        for c in 0..4 {
            acc.t[c] *= a;
        }
    } else {
        for (c, &ec) in e[..3].iter().enumerate() {
            let j = ec * ds;
            acc.c[c] += acc.t[c] * j * pos(shade(c));
            acc.t[c] *= pos(1.0 - j);
        }
    }
}

/// Field 0's corner values of a cell, the fractional coordinates of the
/// crossing's first sample and their step per sample, and the inverse cell
/// widths (for lighting; the same sample positions as [`crossing`]).
#[inline]
fn cell_frame(data: &BrickData, g: &BrickGeometry, cell: [usize; 3], t0: f64, t1: f64, inv_ns: f64) -> CellFrame {
    let base = cell[0] + g.sx * cell[1] + g.sy * cell[2];
    let v = &data.verts[base..base + g.sy + g.sx + 2];
    let (sx, sy) = (g.sx, g.sy);
    let c = [v[0], v[1], v[sx], v[sx + 1], v[sy], v[sy + 1], v[sy + sx], v[sy + sx + 1]].map(|x| x as f64);
    let dt = (t1 - t0) * inv_ns;
    let tm = t0 + 0.5 * dt;
    let p = [0, 1, 2].map(|a| g.a0[a] - cell[a] as f64 + tm * g.bd[a]);
    let q = [0, 1, 2].map(|a| dt * g.bd[a]);
    (c, p, q, g.ih)
}
