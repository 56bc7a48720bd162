//! Ray casting: integrate the emission/absorption equation (volume render) or
//! the line integral (projection) along each pixel's ray through the bricks.
//!
//! Each ray visits the bricks front to back through the kd-tree; inside a
//! brick it steps cell by cell, each cell plane's crossing computed directly
//! from the global lattice (never accumulated), so a ray crosses the same
//! cells whatever bricks the cells were cut into. Every cell crossing
//! `[t0, t1]` gets `samples_per_cell` samples at `t0 + (k + 1/2) dt`,
//! `dt = (t1 - t0)/n`; each sample is the trilinear interpolation of the
//! cell's 8 vertex values and updates, front to back,
//! `C_c += T_c j_c ds`, `T_c *= max(1 - a_c ds, 0)` — the front-to-back form of
//! `v <- j ds + (1 - a ds) v` — with `a_c = A` (grey opacity) or `a_c = j_c`
//! (yt's per-channel default). `ds` is the path length between samples in
//! code length, or in units of the slab depth (yt's convention).
//!
//! Threads (rayon) work over image rows; each ray is computed by one thread
//! in a fixed order, so the image is bit-identical for any thread count.

use crate::camera::{Lens, PixelRect};
use crate::image::{PartialImage, Pixel};
use crate::kdtree::{BrickInfo, KdTree};
use crate::transfer::TfLookup;
use crate::volume::{BrickData, Volume};
use glam::DVec3;
use rayon::prelude::*;

/// Unit of the path length `ds` in the opacity update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathUnit {
    /// Code length (physical: emission and absorption per unit length).
    Code,
    /// Fractions of the slab depth, as yt measures `dt`.
    Depth,
}

/// Options of the volume render integrator.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    pub samples_per_cell: usize,
    pub path_unit: PathUnit,
}

/// Render the volume's bricks into a partial image over `rect`.
pub fn render(volume: &Volume, lens: &dyn Lens, tf: &TfLookup, opt: &RenderOptions, rect: PixelRect) -> PartialImage {
    let mut img = PartialImage::clear(rect);
    if rect.is_empty() || volume.tree.bricks.is_empty() {
        return img;
    }
    let ns = opt.samples_per_cell.max(1);
    let inv_ns = 1.0 / ns as f64;
    img.pixels.par_chunks_mut(rect.w).enumerate().for_each(|(r, row)| {
        for (c, px) in row.iter_mut().enumerate() {
            let ray = lens.ray(rect.y0 + r, rect.x0 + c);
            let inv_unit = match opt.path_unit {
                PathUnit::Code => 1.0,
                PathUnit::Depth => 1.0 / (ray.t_max - ray.t_min),
            };
            let mut st = RayState { c: [0.0; 3], t: [1.0; 3] };
            let inv_d = DVec3::ONE / ray.dir;
            volume.tree.traverse(ray.origin, ray.dir, inv_d, ray.t_min, ray.t_max, |b, t0, t1| {
                let info = &volume.tree.bricks[b];
                let data = &volume.data[b];
                let geo = BrickGeometry::new(&volume.tree, info, ray.origin, ray.dir);
                march(&volume.tree, info, data, ray.origin, ray.dir, inv_d, t0, t1, |cell, ta, tb| {
                    sample_cell(&mut st, data, &geo, cell, ta, tb, ns, inv_ns, inv_unit, tf);
                });
            });
            *px = Pixel {
                c: [st.c[0] as f32, st.c[1] as f32, st.c[2] as f32],
                t: [st.t[0] as f32, st.t[1] as f32, st.t[2] as f32],
            };
        }
    });
    img
}

/// Line integrals over `rect`: per pixel `(sum f w dl, sum w dl)` (`w = 1` without a weight).
pub fn project(field: &Volume, weight: Option<&Volume>, lens: &dyn Lens, rect: PixelRect) -> Vec<[f64; 2]> {
    let mut out = vec![[0.0f64; 2]; rect.area()];
    if rect.is_empty() {
        return out;
    }
    out.par_chunks_mut(rect.w).enumerate().for_each(|(r, row)| {
        for (c, px) in row.iter_mut().enumerate() {
            let ray = lens.ray(rect.y0 + r, rect.x0 + c);
            let inv_d = DVec3::ONE / ray.dir;
            let (mut num, mut den) = (0.0f64, 0.0f64);
            field.tree.traverse(ray.origin, ray.dir, inv_d, ray.t_min, ray.t_max, |b, t0, t1| {
                let info = &field.tree.bricks[b];
                let fd = &field.data[b];
                let wd = weight.map(|w| &w.data[b]);
                let n = [0, 1, 2].map(|a| info.cells.extent(a) as usize);
                march(&field.tree, info, fd, ray.origin, ray.dir, inv_d, t0, t1, |cell, ta, tb| {
                    let i = cell[0] + n[0] * (cell[1] + n[1] * cell[2]);
                    let dl = tb - ta;
                    let f = fd.cells[i] as f64;
                    match wd {
                        Some(w) => {
                            let w = w.cells[i] as f64;
                            num += f * w * dl;
                            den += w * dl;
                        }
                        None => {
                            num += f * dl;
                            den += dl;
                        }
                    }
                });
            });
            *px = [num, den];
        }
    });
    out
}

struct RayState {
    c: [f64; 3],
    t: [f64; 3],
}

/// Step through the cells of one brick for `t` in `[ta, tb]`, calling
/// `visit(local cell index, t0, t1)` for every crossing, front to back.
#[inline]
#[allow(clippy::too_many_arguments)]
fn march(
    tree: &KdTree,
    b: &BrickInfo,
    _data: &BrickData,
    o: DVec3,
    d: DVec3,
    inv_d: DVec3,
    ta: f64,
    tb: f64,
    mut visit: impl FnMut([usize; 3], f64, f64),
) {
    let f = tree.fine_per_cell[b.level as usize];
    let lat = &tree.lattice;
    let n = [0, 1, 2].map(|a| b.cells.extent(a));
    let mut idx = [0i64; 3];
    let mut t_next = [f64::INFINITY; 3];
    let mut step = [0i64; 3];
    let plane = |a: usize, i: i64| lat.plane(a, (b.cells.lo[a] + i) * f);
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
    let mut t = ta;
    loop {
        let t1 = fmin(fmin(t_next[0], t_next[1]), fmin(t_next[2], tb));
        if t1 > t {
            visit([idx[0] as usize, idx[1] as usize, idx[2] as usize], t, t1);
        }
        if t1 >= tb {
            break;
        }
        for a in 0..3 {
            if t_next[a] == t1 {
                idx[a] += step[a];
                if idx[a] < 0 || idx[a] >= n[a] {
                    return;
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

/// What one ray needs of one brick: vertex strides and the linear map from
/// the ray parameter to fractional cell coordinates, `frac = a + t * bd`.
struct BrickGeometry {
    sx: usize,
    sy: usize,
    /// Lower corner of the brick's cell (0, 0, 0) mapped: (o - lo) / h.
    a0: [f64; 3],
    bd: [f64; 3],
}

impl BrickGeometry {
    #[inline(always)]
    fn new(tree: &KdTree, b: &BrickInfo, o: DVec3, d: DVec3) -> Self {
        let f = tree.fine_per_cell[b.level as usize];
        let lat = &tree.lattice;
        let mut a0 = [0.0; 3];
        let mut bd = [0.0; 3];
        for ax in 0..3 {
            let ih = 1.0 / (f as f64 * lat.fine_width[ax]);
            a0[ax] = (o[ax] - lat.plane(ax, b.cells.lo[ax] * f)) * ih;
            bd[ax] = d[ax] * ih;
        }
        let nx = b.cells.extent(0) as usize + 1;
        let ny = b.cells.extent(1) as usize + 1;
        BrickGeometry { sx: nx, sy: nx * ny, a0, bd }
    }
}

/// Samples taken per batch: values first, then lookups, then the
/// (sequential) accumulation, so independent work overlaps.
const BATCH: usize = 16;

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn sample_cell(
    st: &mut RayState,
    data: &BrickData,
    g: &BrickGeometry,
    cell: [usize; 3],
    t0: f64,
    t1: f64,
    ns: usize,
    inv_ns: f64,
    inv_unit: f64,
    tf: &TfLookup,
) {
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
    // Trilinear form k0 + k1 x + k2 y + k3 z + k4 xy + k5 xz + k6 yz + k7 xyz.
    let k1 = c100 - c000;
    let k2 = c010 - c000;
    let k3 = c001 - c000;
    let k4 = c110 - c100 - c010 + c000;
    let k5 = c101 - c100 - c001 + c000;
    let k6 = c011 - c010 - c001 + c000;
    let k7 = c111 - c110 - c101 - c011 + c100 + c010 + c001 - c000;
    let dt = (t1 - t0) * inv_ns;
    let ds = dt * inv_unit;
    // Fractional coordinates of sample u: p + q u (u = 0, 1, ...).
    let tm = t0 + 0.5 * dt;
    let p = [0, 1, 2].map(|a| g.a0[a] - cell[a] as f64 + tm * g.bd[a]);
    let q = [0, 1, 2].map(|a| dt * g.bd[a]);
    // Along the ray the interpolant is a cubic in u: a0 + a1 u + a2 u^2 + a3 u^3.
    let (px, py, pz) = (p[0], p[1], p[2]);
    let (qx, qy, qz) = (q[0], q[1], q[2]);
    let a0 = c000 + k1 * px + k2 * py + k3 * pz + k4 * px * py + k5 * px * pz + k6 * py * pz + k7 * px * py * pz;
    let a1 = k1 * qx + k2 * qy + k3 * qz
        + k4 * (px * qy + qx * py)
        + k5 * (px * qz + qx * pz)
        + k6 * (py * qz + qy * pz)
        + k7 * (qx * py * pz + px * qy * pz + px * py * qz);
    let a2 = k4 * qx * qy + k5 * qx * qz + k6 * qy * qz + k7 * (qx * qy * pz + qx * py * qz + px * qy * qz);
    let a3 = k7 * qx * qy * qz;
    let mut start = 0;
    while start < ns {
        let n = (ns - start).min(BATCH);
        let mut vals = [0.0f64; BATCH];
        for (i, val) in vals.iter_mut().enumerate().take(n) {
            let u = (start + i) as f64;
            *val = a0 + u * (a1 + u * (a2 + u * a3));
        }
        let mut samples = [crate::transfer::Sample::default(); BATCH];
        let mut live = [false; BATCH];
        for i in 0..n {
            if let Some(s) = tf.eval(vals[i]) {
                samples[i] = s;
                live[i] = true;
            }
        }
        if tf.grey {
            for i in 0..n {
                if !live[i] {
                    continue;
                }
                let s = &samples[i];
                let tr = st.t[0];
                for ch in 0..3 {
                    st.c[ch] += tr * s.emission[ch] * ds;
                }
                let a = pos(1.0 - s.alpha * ds);
                st.t = [tr * a; 3];
            }
        } else {
            for i in 0..n {
                if !live[i] {
                    continue;
                }
                let s = &samples[i];
                for ch in 0..3 {
                    let j = s.emission[ch] * ds;
                    st.c[ch] += st.t[ch] * j;
                    st.t[ch] *= pos(1.0 - j);
                }
            }
        }
        start += n;
    }
}

/// Cell crossings per pixel over `rect` (for sample counts in benchmarks:
/// a render takes `samples_per_cell` samples per crossing).
pub fn count_crossings(volume: &Volume, lens: &dyn Lens, rect: PixelRect) -> u64 {
    (0..rect.h)
        .into_par_iter()
        .map(|r| {
            let mut n = 0u64;
            for c in 0..rect.w {
                let ray = lens.ray(rect.y0 + r, rect.x0 + c);
                let inv_d = DVec3::ONE / ray.dir;
                volume.tree.traverse(ray.origin, ray.dir, inv_d, ray.t_min, ray.t_max, |b, t0, t1| {
                    march(&volume.tree, &volume.tree.bricks[b], &volume.data[b], ray.origin, ray.dir, inv_d, t0, t1, |_, _, _| n += 1);
                });
            }
            n
        })
        .sum()
}

/// `max(x, 0)` without NaN handling (x is never NaN here).
#[inline(always)]
fn pos(x: f64) -> f64 {
    if x > 0.0 { x } else { 0.0 }
}

#[inline(always)]
fn fmin(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}
