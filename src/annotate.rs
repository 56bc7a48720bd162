//! Annotations drawn into the volume: the domain box, grid outlines
//! coloured by level and a coordinate-axes triad, as 3D line segments that
//! are part of the ray integration at their depth.
//!
//! A ray meets a segment where they pass closest. If that distance, in
//! pixels at that depth ([`crate::camera::Lens::pixel_size`]), is `d`, the
//! line covers the pixel by `a = clamp(w/2 + 1/2 - d, 0, 1)` (`w` the width
//! in pixels: a box-filtered, anti-aliased line), and it is composited
//! there like an opaque sheet of coverage `a * alpha`:
//! `C += T a alpha rgb`, `T *= 1 - a alpha`, in front of the gas behind it
//! and behind the gas in front of it (to the cell: a line inside a cell is
//! composited before that cell's samples). Both opacity modes, every lens.
//!
//! Under MPI a line event belongs to the rank whose region (half-open box,
//! closed on the domain's upper faces) holds the ray's point at the event:
//! the event lies in that rank's part of the ray, so every event is
//! composited once, at its depth, and the image is the single-process one.

use crate::amr::Hierarchy;
use crate::camera::{Lens, PixelRect};
use glam::DVec3;

/// What to draw.
#[derive(Clone, Debug, PartialEq)]
pub struct Annotations {
    pub domain: bool,
    /// Grid outlines of levels `0..=L`.
    pub grids: Option<u32>,
    pub axes: bool,
    /// Line width, pixels.
    pub width: f64,
    /// Opacity of a line where it covers a pixel fully.
    pub alpha: f64,
    /// A colorbar of the transfer function on the PNG ([`crate::overlay`]).
    pub colorbar: bool,
}

impl Default for Annotations {
    fn default() -> Self {
        Annotations { domain: false, grids: None, axes: false, width: 1.5, alpha: 1.0, colorbar: false }
    }
}

impl Annotations {
    pub fn any(&self) -> bool {
        self.domain || self.grids.is_some() || self.axes
    }
}

/// A coloured 3D segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    pub a: DVec3,
    pub b: DVec3,
    pub rgb: [f64; 3],
}

/// The 12 edges of a box.
fn box_edges(lo: DVec3, hi: DVec3, rgb: [f64; 3], out: &mut Vec<Segment>) {
    let corners = crate::camera::box_corners(lo, hi);
    let c = |i: usize| corners[i];
    for i in 0..8 {
        for bit in [1, 2, 4] {
            if i & bit == 0 {
                out.push(Segment { a: c(i), b: c(i | bit), rgb });
            }
        }
    }
}

/// Level colours: bright, distinct, coarse to fine (white, cyan, yellow,
/// magenta, green, orange, then repeating).
pub fn level_colour(level: u32) -> [f64; 3] {
    const C: [[f64; 3]; 6] =
        [[1.0, 1.0, 1.0], [0.2, 0.9, 1.0], [1.0, 0.9, 0.2], [1.0, 0.3, 0.9], [0.3, 1.0, 0.3], [1.0, 0.55, 0.1]];
    C[level as usize % C.len()]
}

/// All segments of `what` for the hierarchy `h` (unclipped).
pub fn segments(h: &Hierarchy, what: &Annotations) -> Vec<Segment> {
    let mut out = Vec::new();
    if let Some(max) = what.grids {
        for g in &h.grids {
            if g.level <= max {
                box_edges(g.left_edge, g.right_edge, level_colour(g.level), &mut out);
            }
        }
    }
    if what.domain {
        box_edges(h.domain_left, h.domain_right, [1.0, 1.0, 1.0], &mut out);
    }
    if what.axes {
        let o = h.domain_left;
        let l = 0.25 * (h.domain_right - h.domain_left);
        out.push(Segment { a: o, b: o + DVec3::new(l.x, 0.0, 0.0), rgb: [1.0, 0.15, 0.15] });
        out.push(Segment { a: o, b: o + DVec3::new(0.0, l.y, 0.0), rgb: [0.15, 1.0, 0.15] });
        out.push(Segment { a: o, b: o + DVec3::new(0.0, 0.0, l.z), rgb: [0.3, 0.4, 1.0] });
    }
    out
}

/// The part of `s` inside the box `[lo, hi)` (closed on the axes where
/// `closed_hi` says the box ends on the domain's upper face).
pub fn clip(s: &Segment, lo: DVec3, hi: DVec3, closed_hi: [bool; 3]) -> Option<Segment> {
    let d = s.b - s.a;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for ax in 0..3 {
        let inside = |x: f64| x >= lo[ax] && (x < hi[ax] || (closed_hi[ax] && x <= hi[ax]));
        if d[ax] == 0.0 {
            if !inside(s.a[ax]) {
                return None;
            }
            continue;
        }
        let (mut ta, mut tb) = ((lo[ax] - s.a[ax]) / d[ax], (hi[ax] - s.a[ax]) / d[ax]);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        t0 = t0.max(ta);
        t1 = t1.min(tb);
    }
    if t1 <= t0 {
        return None;
    }
    Some(Segment { a: s.a + t0 * d, b: s.a + t1 * d, rgb: s.rgb })
}

/// Segments binned by image row for one lens and rect: a pixel only tests
/// the segments whose (grown) screen footprint contains it.
pub struct LineSet {
    pub segments: Vec<Segment>,
    /// Per segment, the pixels it may cover.
    rects: Vec<PixelRect>,
    /// Per image row (from `rect.y0`), the segments that may cover it.
    rows: Vec<Vec<u32>>,
    y0: usize,
    pub width: f64,
    pub alpha: f64,
    /// Only events whose ray point lies in this box (lo, hi, closed upper
    /// faces) are this rank's.
    region: Option<(DVec3, DVec3, [bool; 3])>,
}

impl LineSet {
    pub fn new(
        segments: Vec<Segment>,
        lens: &dyn Lens,
        rect: PixelRect,
        width: f64,
        alpha: f64,
        region: Option<(DVec3, DVec3, [bool; 3])>,
    ) -> LineSet {
        let grow = (width / 2.0).ceil() as usize + 2;
        let mut rows = vec![Vec::new(); rect.h];
        let mut rects = Vec::with_capacity(segments.len());
        for (i, s) in segments.iter().enumerate() {
            let (lo, hi) = (s.a.min(s.b), s.a.max(s.b));
            let f = lens.footprint(lo, hi);
            let g = PixelRect {
                x0: f.x0.saturating_sub(grow),
                y0: f.y0.saturating_sub(grow),
                w: if f.is_empty() { 0 } else { f.w + 2 * grow },
                h: if f.is_empty() { 0 } else { f.h + 2 * grow },
            }
            .intersect(&rect);
            for r in g.y0..g.y0 + g.h {
                rows[r - rect.y0].push(i as u32);
            }
            rects.push(g);
        }
        LineSet { segments, rects, rows, y0: rect.y0, width, alpha, region }
    }

    /// The line events on the ray of pixel (row, col): (t, coverage x
    /// alpha, rgb), sorted by t.
    pub fn events(&self, lens: &dyn Lens, row: usize, col: usize, out: &mut Vec<(f64, f64, [f64; 3])>) {
        out.clear();
        let Some(list) = self.rows.get(row.wrapping_sub(self.y0)) else { return };
        if list.is_empty() {
            return;
        }
        let ray = lens.ray(row, col);
        // Not `<=`: a NaN interval must also end here.
        if !(ray.t_max > ray.t_min) {
            return;
        }
        for &i in list {
            let r = &self.rects[i as usize];
            if col < r.x0 || col >= r.x0 + r.w {
                continue;
            }
            let s = &self.segments[i as usize];
            let Some((t, d)) = closest(ray.origin, ray.dir, ray.t_min, ray.t_max, s.a, s.b) else { continue };
            if let Some((lo, hi, closed)) = &self.region {
                let p = ray.origin + t * ray.dir;
                let inside = (0..3).all(|ax| p[ax] >= lo[ax] && (p[ax] < hi[ax] || (closed[ax] && p[ax] <= hi[ax])));
                if !inside {
                    continue;
                }
            }
            let px = lens.pixel_size(t);
            // Not `<= 0.0`: a NaN pixel size must also be skipped.
            if !(px > 0.0) {
                continue;
            }
            let a = (self.width / 2.0 + 0.5 - d / px).clamp(0.0, 1.0) * self.alpha;
            if a > 0.0 {
                out.push((t, a, s.rgb));
            }
        }
        out.sort_by(|x, y| x.0.total_cmp(&y.0));
    }
}

/// Closest approach of the ray `o + t d` (`d` unit, `t` in `[t0, t1]`)
/// and the segment `[a, b]`: (t, distance).
fn closest(o: DVec3, d: DVec3, t0: f64, t1: f64, a: DVec3, b: DVec3) -> Option<(f64, f64)> {
    let u = b - a;
    let w = o - a;
    let (uu, du, dw, uw) = (u.dot(u), d.dot(u), d.dot(w), u.dot(w));
    let den = uu - du * du; // |d| = 1
    let (mut t, mut s);
    if uu == 0.0 {
        s = 0.0;
        t = -dw;
    } else if den > 1e-14 * uu {
        t = (du * uw - uu * dw) / den;
        s = (uw + du * t) / uu;
    } else {
        // Parallel: the segment's midpoint.
        s = 0.5;
        t = (a + 0.5 * u - o).dot(d);
    }
    // Clamp to the segment, then to the ray, re-solving the other.
    if !(0.0..=1.0).contains(&s) {
        s = s.clamp(0.0, 1.0);
        t = (a + s * u - o).dot(d);
    }
    if t < t0 || t > t1 {
        t = t.clamp(t0, t1);
        if uu > 0.0 {
            s = ((o + t * d - a).dot(u) / uu).clamp(0.0, 1.0);
        }
    }
    if !t.is_finite() {
        return None;
    }
    Some((t, (o + t * d - (a + s * u)).length()))
}
