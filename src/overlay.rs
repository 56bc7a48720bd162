//! 2D overlays drawn on the composited image, after the ray integration:
//! the colorbar of the transfer function with the field's name, scaling
//! and units (`--colorbar`). Text uses the public-domain 8x8 bitmap font of
//! the `font8x8` crate (no font file needed).
//!
//! Overlays go on the PNG only; `--raw` keeps the rendered values.
//! They are drawn in display units (`scale` is the value the PNG shows
//! as full brightness), so they look the same over any render.

use crate::image::RgbaImage;
use crate::transfer::ColorTransferFunction;
use font8x8::UnicodeFonts;

/// Paint an opaque pixel with display colour `rgb` (0..1).
fn put(img: &mut RgbaImage, x: usize, y: usize, rgb: [f64; 3], scale: f64) {
    if x >= img.width || y >= img.height {
        return;
    }
    let i = (y * img.width + x) * 4;
    for (d, v) in img.data[i..i + 3].iter_mut().zip(rgb) {
        *d = (v * scale) as f32;
    }
    img.data[i + 3] = 1.0;
}

/// Text at (x, y) (top left), `px` screen pixels per font pixel; returns
/// the width drawn.
pub fn text(img: &mut RgbaImage, x: usize, y: usize, s: &str, px: usize, rgb: [f64; 3], scale: f64) -> usize {
    let mut cx = x;
    for ch in s.chars() {
        let glyph = font8x8::BASIC_FONTS.get(ch).or_else(|| font8x8::BASIC_FONTS.get('?')).unwrap_or([0; 8]);
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0 {
                    for dy in 0..px {
                        for dx in 0..px {
                            put(img, cx + col * px + dx, y + row * px + dy, rgb, scale);
                        }
                    }
                }
            }
        }
        cx += 8 * px;
    }
    cx - x
}

/// A number for a colorbar label: short, with an exponent when needed.
pub fn label(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if (1e-2..1e4).contains(&a) {
        let s = format!("{v:.3}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    } else {
        format!("{v:.2e}")
    }
}

/// The colorbar of `tf` on the right of `img`: the transfer function's
/// colour tables over its range (bottom to top; black where it emits no
/// colour), ticks at the ends and the middle labelled in the scaled
/// variable, and `title` (field, scaling, units) above it.
pub fn colorbar(img: &mut RgbaImage, tf: &ColorTransferFunction, title: &str, scale: f64) {
    let (lo, hi) = tf.x_bounds;
    let colour = |t: f64| {
        let x = lo + (hi - lo) * t;
        [0, 1, 2].map(|c| tf.eval_table(c, x).clamp(0.0, 1.0))
    };
    let ticks = [(0.0, label(lo)), (0.5, label(0.5 * (lo + hi))), (1.0, label(hi))];
    bar(img, &colour, &ticks, title, scale, 6);
}

/// The colorbar of a projection's PNG: the colormap over `[lo, hi]`
/// (values, log-spaced when `log`), ticks labelled in the field's values.
pub fn colormap_bar(img: &mut RgbaImage, cmap: &crate::transfer::Colormap, lo: f64, hi: f64, log: bool, title: &str) {
    let colour = |t: f64| cmap.rgb(t);
    let at = |t: f64| if log { 10f64.powf(lo.log10() + t * (hi.log10() - lo.log10())) } else { lo + t * (hi - lo) };
    let ticks = [(0.0, label(at(0.0))), (0.5, label(at(0.5))), (1.0, label(at(1.0)))];
    bar(img, &colour, &ticks, title, 1.0, 9);
}

/// A vertical colour bar on the right of `img` (`colour(t)`, t = 0 at the
/// bottom), framed, with labelled ticks (room for `chars` characters) and a
/// title above it.
fn bar(
    img: &mut RgbaImage,
    colour: &dyn Fn(f64) -> [f64; 3],
    ticks: &[(f64, String)],
    title: &str,
    scale: f64,
    chars: usize,
) {
    let (w, h) = (img.width, img.height);
    if w < 48 || h < 48 {
        return; // no room
    }
    let px = if h >= 700 { 2 } else { 1 };
    let bar_w = (w / 40).max(6);
    let bar_h = h * 6 / 10;
    let x1 = w - 6 * px - chars * 8 * px; // room for the labels on the right
    let x0 = x1.saturating_sub(bar_w);
    let y0 = (h - bar_h) / 2;
    for y in 0..bar_h {
        let t = 1.0 - (y as f64 + 0.5) / bar_h as f64;
        let e = colour(t);
        for x in x0..x1 {
            put(img, x, y0 + y, e, scale);
        }
    }
    // Frame and ticks.
    let white = [1.0, 1.0, 1.0];
    for x in x0.saturating_sub(1)..=x1 {
        put(img, x, y0.saturating_sub(1), white, scale);
        put(img, x, y0 + bar_h, white, scale);
    }
    for y in y0.saturating_sub(1)..=y0 + bar_h {
        put(img, x0.saturating_sub(1), y, white, scale);
        put(img, x1, y, white, scale);
    }
    for (t, l) in ticks {
        let y = y0 + ((1.0 - t) * (bar_h - 1) as f64).round() as usize;
        for x in x1..x1 + 3 * px {
            put(img, x, y, white, scale);
        }
        text(img, x1 + 4 * px, y.saturating_sub(4 * px), l, px, white, scale);
    }
    // The title above the bar, right-aligned to the image.
    let tw = title.chars().count() * 8 * px;
    let tx = w.saturating_sub(tw + 2 * px).min(x0);
    text(img, tx, y0.saturating_sub(14 * px), title, px, white, scale);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_are_short() {
        assert_eq!(label(-2.5), "-2.5");
        assert_eq!(label(100.0), "100");
        assert_eq!(label(1.23456e7), "1.23e7");
        assert_eq!(label(0.0), "0");
    }
}
