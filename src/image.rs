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

    /// [`PartialImage::clear`] that reports an allocation failure as an error
    /// (for the large buffers: a rank's render footprint, rank 0's image).
    pub fn try_clear(rect: PixelRect) -> crate::error::Result<Self> {
        let mut pixels = Vec::new();
        pixels.try_reserve_exact(rect.area()).map_err(|_| {
            crate::error::Error::Message(format!(
                "out of memory for a {}x{} image buffer ({} MB): use more ranks or a smaller --tile-size",
                rect.w,
                rect.h,
                rect.area() * std::mem::size_of::<Pixel>() / 1_000_000
            ))
        })?;
        pixels.resize(rect.area(), Pixel::CLEAR);
        Ok(PartialImage { rect, pixels })
    }

    /// The pixel at full-image (row, col), CLEAR outside the rectangle.
    pub fn get(&self, row: usize, col: usize) -> Pixel {
        let r = &self.rect;
        if row < r.y0 || row >= r.y0 + r.h || col < r.x0 || col >= r.x0 + r.w {
            return Pixel::CLEAR;
        }
        self.pixels[(row - r.y0) * r.w + (col - r.x0)]
    }

    /// Composite `other` into `self` where they overlap: `self` over
    /// `other` if `self_in_front`, else `other` over `self`. Only the part of
    /// `other` inside `self.rect` is used.
    pub fn blend_from(&mut self, other: &PartialImage, self_in_front: bool) {
        let o = self.rect.intersect(&other.rect);
        if o.is_empty() {
            return;
        }
        for row in o.y0..o.y0 + o.h {
            let a0 = (row - self.rect.y0) * self.rect.w + (o.x0 - self.rect.x0);
            let b0 = (row - other.rect.y0) * other.rect.w + (o.x0 - other.rect.x0);
            let dst = &mut self.pixels[a0..a0 + o.w];
            let src = &other.pixels[b0..b0 + o.w];
            if self_in_front {
                for (d, s) in dst.iter_mut().zip(src) {
                    *d = d.over(s);
                }
            } else {
                for (d, s) in dst.iter_mut().zip(src) {
                    *d = s.over(d);
                }
            }
        }
    }

    /// A copy restricted to `rect` (CLEAR where outside `self.rect`).
    pub fn crop(&self, rect: PixelRect) -> PartialImage {
        let mut out = PartialImage::clear(rect);
        let o = self.rect.intersect(&rect);
        if o.is_empty() {
            return out;
        }
        for row in o.y0..o.y0 + o.h {
            let a0 = (row - rect.y0) * rect.w + (o.x0 - rect.x0);
            let b0 = (row - self.rect.y0) * self.rect.w + (o.x0 - self.rect.x0);
            out.pixels[a0..a0 + o.w].copy_from_slice(&self.pixels[b0..b0 + o.w]);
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
    /// Two images of one size side by side (`a` left) or one above the
    /// other (`a` on top).
    pub fn joined(a: &RgbaImage, b: &RgbaImage, side_by_side: bool) -> RgbaImage {
        assert_eq!((a.width, a.height), (b.width, b.height), "joined images differ in size");
        let (w, h) = (a.width, a.height);
        if !side_by_side {
            let mut data = a.data.clone();
            data.extend_from_slice(&b.data);
            return RgbaImage { width: w, height: 2 * h, data };
        }
        let mut data = Vec::with_capacity(2 * a.data.len());
        for r in 0..h {
            data.extend_from_slice(&a.data[r * w * 4..(r + 1) * w * 4]);
            data.extend_from_slice(&b.data[r * w * 4..(r + 1) * w * 4]);
        }
        RgbaImage { width: 2 * w, height: h, data }
    }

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
