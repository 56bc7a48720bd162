//! The exact projection's slab walk: a ray's path through a brick in
//! slabs of its dominant axis, each integrated in closed form
//! ([`slab_sum`]), 8 slabs per instruction with AVX-512 ([`avx512`]).

use super::walk::BrickGeometry;
use crate::kdtree::{BrickInfo, KdTree};
use glam::DVec3;

#[cfg(target_arch = "x86_64")]
pub(super) mod avx512;

/// One ray's path through one brick in slabs of its dominant axis `m` (the
/// axis it crosses fastest in cell units, so in one slab it crosses at most
/// one cell boundary of each other axis): a piece of a slab where it enters,
/// `count` full slabs, and a piece where it leaves.
pub(super) struct Slabs {
    /// +1 or -1: the direction along `m`.
    pub(super) kstep: i64,
    /// Coordinates on `m` (cell units) where the ray enters and leaves, and
    /// where the full slabs begin and end (`None`: the ray stays in one slab).
    pub(super) z0: f64,
    pub(super) z1: f64,
    pub(super) full: Option<(f64, f64)>,
    pub(super) count: i64,
    /// Path length per unit of `m`.
    pub(super) dt: f64,
    /// The other axes' fractional coordinates at `m`-coordinate `z`:
    /// `o[a] + z * r[a]`, and their cell counts.
    pub(super) o: [f64; 2],
    pub(super) r: [f64; 2],
    /// `1 / r` (0 where `r` is 0).
    pub(super) inv_r: [f64; 2],
    pub(super) n: [i64; 3],
    /// Index strides of `m`, `u`, `v` in the brick's cells.
    pub(super) stride: [i64; 3],
}

/// The slabs of a ray's `[t0, t1]` in brick `info` (`widths`: per level the
/// cell widths and their inverses).
#[inline(always)]
pub(super) fn brick_slabs(
    tree: &KdTree,
    info: &BrickInfo,
    ray: &crate::camera::Ray,
    inv_d: DVec3,
    widths: &[([f64; 3], [f64; 3])],
    t0: f64,
    t1: f64,
) -> Option<Slabs> {
    let (h, ih) = widths[info.level as usize];
    let geo = BrickGeometry::with_widths(tree, info, ray.origin, ray.dir, ih);
    slabs(&geo, [0, 1, 2].map(|a| info.cells.extent(a)), t0, t1, inv_d, h)
}

/// The axis a ray with direction `b` (cell units) crosses fastest. Ties go
/// to z, then y: the other axes then include x, whose cells are adjacent in
/// memory.
#[inline(always)]
pub(super) fn dominant_axis(b: [f64; 3]) -> usize {
    let (ax, ay, az) = (b[0].abs(), b[1].abs(), b[2].abs());
    if az >= ax && az >= ay {
        2
    } else if ay >= ax {
        1
    } else {
        0
    }
}

/// The slabs of `[t0, t1]` (None for a ray that does not move in cell units).
#[inline(always)]
fn slabs(g: &BrickGeometry, n: [i64; 3], t0: f64, t1: f64, inv_d: DVec3, h: [f64; 3]) -> Option<Slabs> {
    let b = g.bd;
    let m = dominant_axis(b);
    let (u, v) = ((m + 1) % 3, (m + 2) % 3);
    if b[m] == 0.0 || !b[m].is_finite() {
        return None;
    }
    let (z0, z1) = (g.a0[m] + t0 * b[m], g.a0[m] + t1 * b[m]);
    let nm = n[m] as f64;
    // Boundaries crossed: ze (entry of the first full slab) .. zx (exit of the last).
    let (ze, zx, kstep) = if b[m] > 0.0 {
        (z0.ceil().clamp(0.0, nm), z1.floor().clamp(0.0, nm), 1)
    } else {
        (z0.floor().clamp(0.0, nm), z1.ceil().clamp(0.0, nm), -1)
    };
    let count = ((zx - ze) * kstep as f64) as i64;
    // 1 / b[m] and 1 / r[a] from the ray's inverse direction and the cell
    // widths (b = d / h): no division per brick.
    let inv = inv_d[m] * h[m];
    let stride_of = |a: usize| [1, n[0], n[0] * n[1]][a];
    Some(Slabs {
        kstep,
        z0,
        z1,
        full: (count >= 0).then_some((ze, zx)),
        count: count.max(0),
        dt: inv.abs(),
        o: [u, v].map(|a| g.a0[a] - g.a0[m] * inv * b[a]),
        r: [u, v].map(|a| b[a] * inv),
        inv_r: [u, v].map(|a| if b[a] != 0.0 { b[m] * inv_d[a] * h[a] } else { 0.0 }),
        n: [n[m], n[u], n[v]],
        stride: [stride_of(m), stride_of(u), stride_of(v)],
    })
}

/// The cells at entry `xe` and exit `xx` on one of the other axes (moving
/// in direction `dir`; `ceil(x) - 1` on the side the ray leaves through, so
/// a boundary is never a crossing of zero length) and the fraction before
/// the boundary (1: none), `inv = 1 / (xx - xe)`. Coordinates are within a
/// rounding error of [0, n]: truncation is floor there, after the clamp.
#[inline(always)]
fn slab_side(dir: f64, top: i64, xe: f64, xx: f64, inv: f64) -> (i64, i64, f64) {
    #[inline(always)]
    fn below(x: f64) -> i64 {
        let f = x as i64;
        f - (f as f64 == x) as i64
    }
    let (ie, ix) = if dir > 0.0 {
        (xe as i64, below(xx))
    } else if dir < 0.0 {
        (below(xe), xx as i64)
    } else {
        (xe as i64, xe as i64)
    };
    let (ie, ix) = (ie.max(0).min(top), ix.max(0).min(top));
    // (Not `clamp`: `max` then `min` take a NaN to 0, as this walk has
    // always done; `clamp` would keep it.)
    #[allow(clippy::manual_clamp)]
    let f = ((ie.max(ix) as f64 - xe) * inv).max(0.0).min(1.0);
    (ie, ix, if ie == ix { 1.0 } else { f })
}

/// The mean over a slab of `m`-cell `k` (see [`slab_sum`]).
#[inline(always)]
fn slab_mean(s: &Slabs, cells: &[f32], k: i64, (ie, ix, fx): (i64, i64, f64), (je, jx, fy): (i64, i64, f64)) -> f64 {
    let base = k * s.stride[0];
    let (su, sv) = (s.stride[1], s.stride[2]);
    let a = cells[(base + ie * su + je * sv) as usize] as f64;
    let x = cells[(base + ix * su + je * sv) as usize] as f64;
    let y = cells[(base + ie * su + jx * sv) as usize] as f64;
    let c = cells[(base + ix * su + jx * sv) as usize] as f64;
    a + (x - a) * (1.0 - fx) + (y - a) * (1.0 - fy) + ((c - x) - (y - a)) * (1.0 - fx.max(fy))
}

/// `sum f dl` over a piece of a slab from `m`-coordinate `za` to `zb`.
#[inline(always)]
fn slab_piece(s: &Slabs, cells: &[f32], za: f64, zb: f64) -> f64 {
    let len = (zb - za) * s.kstep as f64;
    if len <= 0.0 {
        return 0.0;
    }
    let k = ((0.5 * (za + zb)) as i64).max(0).min(s.n[0] - 1);
    let (xe, xx) = (s.o[0] + za * s.r[0], s.o[0] + zb * s.r[0]);
    let (ye, yx) = (s.o[1] + za * s.r[1], s.o[1] + zb * s.r[1]);
    let inv = |a: f64, b: f64| if a != b { 1.0 / (b - a) } else { 0.0 };
    let dx = s.r[0] * s.kstep as f64;
    let dy = s.r[1] * s.kstep as f64;
    let sx = slab_side(dx, s.n[1] - 1, xe, xx, inv(xe, xx));
    let sy = slab_side(dy, s.n[2] - 1, ye, yx, inv(ye, yx));
    slab_mean(s, cells, k, sx, sy) * len * s.dt
}

/// `sum f dl` of the cells along the ray's path through the brick.
///
/// In a slab (or a piece of one) the ray passes through the cells
/// `A = (i, j)`, then `X = (i', j)` or `Y = (i, j')`, then `C = (i', j')`
/// (any of them absent), where `i`, `i'` (`j`, `j'`) are the cells at the
/// entry and exit on the other two axes and `fx`, `fy` the fractions of the
/// slab before their boundary (1 if there is none). The value along the
/// slab is bilinear in the two step functions, so its mean is
/// `A + (X - A)(1 - fx) + (Y - A)(1 - fy) + ((C - X) - (Y - A))(1 - max(fx, fy))`
/// (exactly `A` where no boundary is crossed). Full slabs have constant
/// steps, so their loop has no division and no data-dependent branch.
#[inline(always)]
pub(super) fn slab_sum<const L: u8>(s: &Slabs, cells: &[f32]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if L == 2 && cells.len() <= i32::MAX as usize {
        // SAFETY: L = 2 only in the AVX-512 instance (`SimdChoice::resolve`
        // checked the CPU).
        return unsafe { avx512::slab_lanes(s, cells) };
    }
    let Some((ze, zx)) = s.full else {
        return slab_piece(s, cells, s.z0, s.z1);
    };
    let dx = s.r[0] * s.kstep as f64;
    let dy = s.r[1] * s.kstep as f64;
    let ix = s.inv_r[0] * s.kstep as f64;
    let iy = s.inv_r[1] * s.kstep as f64;
    let (tx, ty) = (s.n[1] - 1, s.n[2] - 1);
    let mut total = 0.0;
    let half = if s.kstep > 0 { 0.0 } else { -1.0 };
    let mut z = ze;
    for _ in 0..s.count {
        // Slab k lies between z and z + kstep.
        let k = (z + half) as i64;
        let xe = s.o[0] + z * s.r[0];
        let ye = s.o[1] + z * s.r[1];
        let sx = slab_side(dx, tx, xe, xe + dx, ix);
        let sy = slab_side(dy, ty, ye, ye + dy, iy);
        total += slab_mean(s, cells, k, sx, sy);
        z += s.kstep as f64;
    }
    slab_piece(s, cells, s.z0, ze) + total * s.dt + slab_piece(s, cells, zx, s.z1)
}
