//! Cameras and lenses: which ray each pixel casts.
//!
//! The standard convention (docs/conventions.md): a viewer looks along the
//! unit `normal`; `up` is `north` made orthogonal to it and `right = normal x up`.
//! Image row 0 is the top (+up), columns increase along `right`. Pixel
//! (row, col) of an `nx x ny` image of extent `width = (wh, wv)` is centred at
//! `center + right (-wh/2 + (col + 1/2) wh/nx) + up (wv/2 - (row + 1/2) wv/ny)`.
//! Rays run along `+normal` through the slab `|(x - center).normal| <= depth/2`.
//!
//! A [`Lens`] only generates rays; sampling and compositing do not know which
//! lens made them, so perspective or fisheye lenses slot in beside
//! [`PlaneParallel`].

use crate::error::{Error, Result};
use glam::DVec3;

/// One ray: points `origin + t dir` for `t` in `[t_min, t_max]`, `dir` unit length.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: DVec3,
    pub dir: DVec3,
    pub t_min: f64,
    pub t_max: f64,
}

/// A rectangle of pixels: columns `x0..x0+w`, rows `y0..y0+h`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct PixelRect {
    pub x0: usize,
    pub y0: usize,
    pub w: usize,
    pub h: usize,
}

impl PixelRect {
    pub fn full(nx: usize, ny: usize) -> Self {
        PixelRect { x0: 0, y0: 0, w: nx, h: ny }
    }
    pub fn is_empty(&self) -> bool {
        self.w == 0 || self.h == 0
    }
    pub fn area(&self) -> usize {
        self.w * self.h
    }
    pub fn intersect(&self, o: &PixelRect) -> PixelRect {
        let x0 = self.x0.max(o.x0);
        let y0 = self.y0.max(o.y0);
        let x1 = (self.x0 + self.w).min(o.x0 + o.w);
        let y1 = (self.y0 + self.h).min(o.y0 + o.h);
        if x1 <= x0 || y1 <= y0 {
            PixelRect { x0, y0, w: 0, h: 0 }
        } else {
            PixelRect { x0, y0, w: x1 - x0, h: y1 - y0 }
        }
    }
}

/// Ray generation for an image.
pub trait Lens: Sync {
    /// (columns, rows).
    fn resolution(&self) -> (usize, usize);
    /// The ray of pixel (row, col).
    fn ray(&self, row: usize, col: usize) -> Ray;
    /// Pixels whose rays may cross the axis-aligned box `[lo, hi]` (conservative).
    fn footprint(&self, lo: DVec3, hi: DVec3) -> PixelRect;
    /// A direction along which all rays travel, if there is one (orders bricks).
    fn common_direction(&self) -> Option<DVec3>;
}

/// The plane-parallel (orthographic) camera.
#[derive(Clone, Debug)]
pub struct PlaneParallel {
    pub center: DVec3,
    pub normal: DVec3,
    pub up: DVec3,
    pub right: DVec3,
    /// Image extent (horizontal, vertical), code length.
    pub width: (f64, f64),
    /// Slab depth along the normal, code length.
    pub depth: f64,
    pub nx: usize,
    pub ny: usize,
}

impl PlaneParallel {
    pub fn new(
        center: DVec3,
        normal: DVec3,
        north: DVec3,
        width: (f64, f64),
        depth: f64,
        nx: usize,
        ny: usize,
    ) -> Result<Self> {
        if !(normal.length() > 0.0) || !normal.is_finite() {
            return Err(Error::invalid("the view normal must be a non-zero vector"));
        }
        let n = normal.normalize();
        let north_perp = north - north.dot(n) * n;
        if !north.is_finite() || north_perp.length() <= 1e-9 * north.length().max(1e-300) {
            return Err(Error::invalid(format!(
                "north vector {:?} is parallel to the normal {:?}: choose another --north",
                north.to_array(),
                normal.to_array()
            )));
        }
        let up = north_perp.normalize();
        let right = n.cross(up).normalize();
        if !(width.0 > 0.0 && width.1 > 0.0) || !width.0.is_finite() || !width.1.is_finite() {
            return Err(Error::invalid(format!("width {width:?} must be positive")));
        }
        if !(depth > 0.0) || !depth.is_finite() {
            return Err(Error::invalid(format!("depth {depth} must be positive")));
        }
        if nx == 0 || ny == 0 {
            return Err(Error::invalid(format!("resolution {nx}x{ny} must be at least 1x1")));
        }
        if !center.is_finite() {
            return Err(Error::invalid("center must be finite"));
        }
        Ok(PlaneParallel { center, normal: n, up, right, width, depth, nx, ny })
    }

    /// The centre of pixel (row, col) on the plane through `center`.
    pub fn pixel_center(&self, row: usize, col: usize) -> DVec3 {
        let x = -self.width.0 / 2.0 + (col as f64 + 0.5) * self.width.0 / self.nx as f64;
        let y = self.width.1 / 2.0 - (row as f64 + 0.5) * self.width.1 / self.ny as f64;
        self.center + x * self.right + y * self.up
    }
}

impl Lens for PlaneParallel {
    fn resolution(&self) -> (usize, usize) {
        (self.nx, self.ny)
    }

    fn ray(&self, row: usize, col: usize) -> Ray {
        let p = self.pixel_center(row, col);
        Ray { origin: p - 0.5 * self.depth * self.normal, dir: self.normal, t_min: 0.0, t_max: self.depth }
    }

    fn footprint(&self, lo: DVec3, hi: DVec3) -> PixelRect {
        let (mut xmin, mut xmax, mut ymin, mut ymax) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for k in 0..8 {
            let c = DVec3::new(
                if k & 1 == 0 { lo.x } else { hi.x },
                if k & 2 == 0 { lo.y } else { hi.y },
                if k & 4 == 0 { lo.z } else { hi.z },
            ) - self.center;
            let (x, y) = (c.dot(self.right), c.dot(self.up));
            xmin = xmin.min(x);
            xmax = xmax.max(x);
            ymin = ymin.min(y);
            ymax = ymax.max(y);
        }
        // Column c is centred at -wh/2 + (c + 1/2) wh/nx; one pixel of margin.
        let col = |x: f64| (x + self.width.0 / 2.0) * self.nx as f64 / self.width.0 - 0.5;
        let row = |y: f64| (self.width.1 / 2.0 - y) * self.ny as f64 / self.width.1 - 0.5;
        let c0 = (col(xmin).floor() - 1.0).max(0.0);
        let c1 = (col(xmax).ceil() + 1.0).min(self.nx as f64 - 1.0);
        let r0 = (row(ymax).floor() - 1.0).max(0.0);
        let r1 = (row(ymin).ceil() + 1.0).min(self.ny as f64 - 1.0);
        if c1 < c0 || r1 < r0 {
            return PixelRect { x0: 0, y0: 0, w: 0, h: 0 };
        }
        PixelRect { x0: c0 as usize, y0: r0 as usize, w: (c1 - c0) as usize + 1, h: (r1 - r0) as usize + 1 }
    }

    fn common_direction(&self) -> Option<DVec3> {
        Some(self.normal)
    }
}
