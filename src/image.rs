//! Image buffers: partial premultiplied images and the "over" operator.
//!
//! A pixel carries accumulated colour `c` (premultiplied, per channel) and
//! transmittance `t` per channel. With grey opacity the three transmittances
//! are equal and alpha = 1 - t. "Over" (front F, back B):
//! `c = c_F + t_F c_B`, `t = t_F t_B`; it is associative, which is what lets
//! ranks composite in any grouping as long as the order is the visibility order.

use crate::camera::PixelRect;

/// One pixel of a partial image.
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Pixel {
    pub c: [f32; 3],
    pub t: [f32; 3],
}

impl Pixel {
    /// Nothing: no emission, full transmission.
    pub const CLEAR: Pixel = Pixel { c: [0.0; 3], t: [1.0; 3] };

    /// `self` over `back`.
    #[inline]
    pub fn over(&self, back: &Pixel) -> Pixel {
        Pixel {
            c: [
                self.c[0] + self.t[0] * back.c[0],
                self.c[1] + self.t[1] * back.c[1],
                self.c[2] + self.t[2] * back.c[2],
            ],
            t: [self.t[0] * back.t[0], self.t[1] * back.t[1], self.t[2] * back.t[2]],
        }
    }
}

/// Pixels of a rectangle of the full image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct PartialImage {
    pub rect: PixelRect,
    pub pixels: Vec<Pixel>,
}

impl PartialImage {
    pub fn clear(rect: PixelRect) -> Self {
        PartialImage { rect, pixels: vec![Pixel::CLEAR; rect.area()] }
    }

    /// The pixel at full-image (row, col), CLEAR outside the rectangle.
    pub fn get(&self, row: usize, col: usize) -> Pixel {
        let r = &self.rect;
        if row < r.y0 || row >= r.y0 + r.h || col < r.x0 || col >= r.x0 + r.w {
            return Pixel::CLEAR;
        }
        self.pixels[(row - r.y0) * r.w + (col - r.x0)]
    }

    /// Composite `self` over `back`, or `back` over `self`, into `self` on
    /// the rectangle `region` (full-image coordinates), which must lie inside
    /// `self.rect`.
    pub fn blend_from(&mut self, other: &PartialImage, self_in_front: bool) {
        let o = self.rect.intersect(&other.rect);
        for row in o.y0..o.y0 + o.h {
            for col in o.x0..o.x0 + o.w {
                let i = (row - self.rect.y0) * self.rect.w + (col - self.rect.x0);
                let b = other.get(row, col);
                self.pixels[i] = if self_in_front { self.pixels[i].over(&b) } else { b.over(&self.pixels[i]) };
            }
        }
    }

    /// A copy restricted to `rect` (CLEAR where outside `self.rect`).
    pub fn crop(&self, rect: PixelRect) -> PartialImage {
        let mut out = PartialImage::clear(rect);
        for row in 0..rect.h {
            for col in 0..rect.w {
                out.pixels[row * rect.w + col] = self.get(rect.y0 + row, rect.x0 + col);
            }
        }
        out
    }
}

/// The final RGBA float image, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbaImage {
    pub width: usize,
    pub height: usize,
    /// `[height][width][4]`, row-major.
    pub data: Vec<f32>,
}

impl RgbaImage {
    /// Resolve a composited full image: grey opacity gives alpha = 1 - t;
    /// per-channel opacity gives alpha = 1 (as yt does).
    pub fn from_partial(img: &PartialImage, width: usize, height: usize, grey: bool) -> RgbaImage {
        let mut data = Vec::with_capacity(width * height * 4);
        for row in 0..height {
            for col in 0..width {
                let p = img.get(row, col);
                let a = if grey { 1.0 - p.t[0] } else { 1.0 };
                data.extend_from_slice(&[p.c[0], p.c[1], p.c[2], a]);
            }
        }
        RgbaImage { width, height, data }
    }

    pub fn pixel(&self, row: usize, col: usize) -> [f32; 4] {
        let i = (row * self.width + col) * 4;
        [self.data[i], self.data[i + 1], self.data[i + 2], self.data[i + 3]]
    }
}

/// A single-channel float image (projections), row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct ScalarImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f64>,
}
