//! Borrowed rectangles of an image's pixels ([`View`], [`Rows`]) and the
//! pixel-level blends between them, shared by every strategy and the
//! gather.

use crate::camera::PixelRect;
use crate::image::{PartialImage, Pixel};

/// Pixels `at..at + len` of a rect `w` pixels wide, cut at its rows' ends:
/// `f(row, col, done, k)` for each piece of `k` pixels from `(row, col)`,
/// `done` pixels into the span.
pub(super) fn row_pieces(w: usize, at: usize, len: usize, mut f: impl FnMut(usize, usize, usize, usize)) {
    let mut done = 0;
    while done < len {
        let (r, c) = ((at + done) / w, (at + done) % w);
        let k = (w - c).min(len - done);
        f(r, c, done, k);
        done += k;
    }
}

/// `dst[i]` over `src[i]` (`dst_in_front`) or under it.
#[inline(always)]
pub(super) fn blend_slices(dst: &mut [Pixel], src: impl Iterator<Item = Pixel>, dst_in_front: bool) {
    if dst_in_front {
        for (d, s) in dst.iter_mut().zip(src) {
            *d = d.over(&s);
        }
    } else {
        for (d, s) in dst.iter_mut().zip(src) {
            *d = s.over(d);
        }
    }
}

/// The rows of a part to send: in place, copied chunk by chunk when the
/// part is narrower than its image.
pub(super) struct Rows<'a> {
    pub(super) rect: PixelRect,
    pub(super) view: View<'a>,
}

impl Rows<'_> {
    pub(super) fn chunk<'s>(&'s self, r0: usize, r1: usize, scratch: &'s mut Vec<Pixel>) -> &'s [Pixel] {
        let w = self.rect.w;
        if self.view.stride == w {
            return &self.view.pixels[r0 * w..r1 * w];
        }
        scratch.clear();
        for r in r0..r1 {
            scratch.extend_from_slice(self.view.row(r));
        }
        scratch
    }
}

/// A rectangle of an image's pixels, in place.
pub(super) struct View<'a> {
    pub(super) rect: PixelRect,
    /// From the rect's first pixel to its last, rows `stride` apart.
    pub(super) pixels: &'a [Pixel],
    pub(super) stride: usize,
}

impl<'a> View<'a> {
    pub(super) fn of(img: &'a PartialImage, clip: &PixelRect) -> View<'a> {
        View::clipped(&img.rect, &img.pixels, clip)
    }

    /// The part of whole rows `pixels` (covering `rect`) inside `clip`.
    pub(super) fn clipped(rect: &PixelRect, pixels: &'a [Pixel], clip: &PixelRect) -> View<'a> {
        let r = rect.intersect(clip);
        if r.is_empty() {
            return View { rect: PixelRect::default(), pixels: &[], stride: 0 };
        }
        let a = (r.y0 - rect.y0) * rect.w + (r.x0 - rect.x0);
        let end = a + (r.h - 1) * rect.w + r.w;
        View { rect: r, pixels: &pixels[a..end], stride: rect.w }
    }
    /// The pixels as one slice when the rows are adjacent.
    pub(super) fn contiguous(&self) -> Option<&'a [Pixel]> {
        (self.rect.w == self.stride || self.rect.h <= 1).then_some(self.pixels)
    }
    pub(super) fn row(&self, i: usize) -> &'a [Pixel] {
        &self.pixels[i * self.stride..i * self.stride + self.rect.w]
    }
    pub(super) fn to_rows(&self) -> Rows<'a> {
        Rows { rect: self.rect, view: View { rect: self.rect, pixels: self.pixels, stride: self.stride } }
    }
    pub(super) fn to_vec(&self) -> Vec<Pixel> {
        let mut out = Vec::with_capacity(self.rect.area());
        for i in 0..self.rect.h {
            out.extend_from_slice(self.row(i));
        }
        out
    }
}

/// Blend `src` into `dst` where they overlap: `dst` over `src` when
/// `dst_in_front`, else `src` over `dst`.
pub(super) fn blend_view(dst: &mut PartialImage, src: &View, dst_in_front: bool) {
    blend_into(dst.rect, &mut dst.pixels, src, dst_in_front)
}

/// [`blend_view`] into whole rows `dst` of rect `dst_rect`.
pub(super) fn blend_into(dst_rect: PixelRect, dst: &mut [Pixel], src: &View, dst_in_front: bool) {
    let o = dst_rect.intersect(&src.rect);
    if o.is_empty() {
        return;
    }
    for row in o.y0..o.y0 + o.h {
        let a0 = (row - dst_rect.y0) * dst_rect.w + (o.x0 - dst_rect.x0);
        let s = &src.row(row - src.rect.y0)[o.x0 - src.rect.x0..o.x0 - src.rect.x0 + o.w];
        let d = &mut dst[a0..a0 + o.w];
        if dst_in_front {
            for (d, s) in d.iter_mut().zip(s) {
                *d = d.over(s);
            }
        } else {
            for (d, s) in d.iter_mut().zip(s) {
                *d = s.over(d);
            }
        }
    }
}
