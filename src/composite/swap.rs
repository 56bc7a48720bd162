//! The binary-swap / radix-k executor: runs a [`Plan`] over a [`Comm`].
//! Each round every rank splits the piece it holds into its group's bands,
//! keeps its own band and sends the others, and blends the bands it
//! receives in visibility (digit) order. Pairs stream their exchange
//! ([`super::exchange`]) and blend in place; larger groups (odd factors)
//! send their bands raw.

use super::exchange::{exchange_blend, exchange_chunks};
use super::plan::{band, Plan};
use super::view::{blend_view, View};
use super::wire::{rect_bytes, rect_from};
use super::{clip, over, Stats, Wire, TAG_ROUND};
use crate::camera::PixelRect;
use crate::comm::Comm;
use crate::error::Result;
use crate::image::{PartialImage, Pixel};
use std::ops::Range;

/// Binary swap of `img` (already inside `full`) over more than one rank:
/// the rows this rank owns at the end, and its pixels of them.
pub(super) fn binary_swap(
    comm: &dyn Comm,
    mut img: PartialImage,
    full: PixelRect,
    order: &[usize],
    wire: Wire,
    stats: &mut Stats,
) -> Result<(Range<usize>, PartialImage)> {
    let me = comm.rank();
    let plan = Plan::new(order.to_vec(), full.h);
    let p = plan.position_of(me);
    for r in 0..plan.factors.len() {
        crate::fault::enter(&format!("composite.{r}"), me)?;
        let piece = offset(&plan.piece(p, r), full.y0);
        let group = plan.group(p, r);
        let k = group.len();
        let d = plan.digit(p, r);
        let keep = rows_rect(&full, &band(&piece, k, d));
        if k == 2 && img.rect.intersect(&keep) == keep && !keep.is_empty() {
            // A pair whose image holds the whole band it keeps: the
            // peer's version arrives in chunks into one small buffer
            // and is blended into this image's rows in place; then
            // the image shrinks to the band (one move, no allocation).
            let peer = order[group[1 - d]];
            let tag = TAG_ROUND + r as u32;
            // The two bands are disjoint rows of the image: split it.
            let (w, y0) = (img.rect.w, img.rect.y0);
            let held = img.pixels.len();
            let cut = if d == 0 { keep.y0 + keep.h } else { keep.y0 };
            let (a, b) = img.pixels.split_at_mut((cut - y0) * w);
            let (mine, theirs, mine_rect, theirs_rect) = if d == 0 {
                let (ra, rb) = (rows_span(&img.rect, y0, cut), rows_span(&img.rect, cut, img.rect.y0 + img.rect.h));
                (a, &*b, ra, rb)
            } else {
                let (ra, rb) = (rows_span(&img.rect, y0, cut), rows_span(&img.rect, cut, img.rect.y0 + img.rect.h));
                (b, &*a, rb, ra)
            };
            let src = PartialView { rect: theirs_rect, pixels: theirs };
            let v = src.view(&rows_rect(&full, &band(&piece, k, 1 - d)));
            let rect = rect_from(&comm.sendrecv_pair(peer, peer, tag, &rect_bytes(&v.rect))?)?;
            stats.bytes_sent += 32;
            exchange_blend(comm, peer, tag, wire, &v.to_rows(), rect, mine_rect, mine, d == 0, held, stats)?;
            img = img_shrunk(img, keep);
            continue;
        }
        // Exchange: the band each peer keeps goes straight from this
        // image's rows (no copy when they are whole rows), and each
        // incoming band is received into its own buffer, which then
        // serves as the blend's destination.
        let mut parts: Vec<Option<PartialImage>> = vec![None; k];
        for step in 1..k {
            let to = (d + step) % k;
            let from = (d + k - step) % k;
            let v = View::of(&img, &rows_rect(&full, &band(&piece, k, to)));
            let tag = TAG_ROUND + r as u32;
            let hdr = comm.sendrecv_pair(order[group[to]], order[group[from]], tag, &rect_bytes(&v.rect))?;
            let rect = rect_from(&hdr)?;
            let mut got = PartialImage { rect, pixels: bytemuck::zeroed_vec(rect.area()) };
            if k == 2 {
                // Pairs always speak the chunked protocol (the peer
                // may be blending in place, see above).
                let peer = order[group[to]];
                stats.bytes_sent += 32;
                let held = img.pixels.len() + got.pixels.len();
                let w = rect.w;
                exchange_chunks(comm, peer, tag, wire, &v.to_rows(), rect, held, stats, |rows, chunk| {
                    chunk.place(&mut got.pixels[rows.start * w..rows.end * w])
                })?;
                parts[from] = Some(got);
                continue;
            }
            let owned;
            let body: &[u8] = match v.contiguous() {
                Some(p) => bytemuck::cast_slice(p),
                None => {
                    owned = v.to_vec();
                    bytemuck::cast_slice(&owned)
                }
            };
            stats.bytes_sent += (body.len() + 32) as u64;
            comm.sendrecv_into(
                order[group[to]],
                order[group[from]],
                tag,
                body,
                bytemuck::cast_slice_mut(&mut got.pixels),
            )?;
            parts[from] = Some(got);
        }
        let held: usize = parts.iter().flatten().map(|x| x.pixels.len()).sum::<usize>() + img.pixels.len();
        stats.peak_pixels = stats.peak_pixels.max(held);
        img = blend_band(img, parts, d, &rows_rect(&full, &band(&piece, k, d)));
    }
    Ok((offset(&plan.final_rows(me), full.y0), img))
}

fn rows_rect(full: &PixelRect, rows: &Range<usize>) -> PixelRect {
    PixelRect { x0: full.x0, y0: rows.start, w: full.w, h: rows.end - rows.start }
}

/// Rows `y0..y1` of an image of rect `r`.
fn rows_span(r: &PixelRect, y0: usize, y1: usize) -> PixelRect {
    PixelRect { x0: r.x0, y0, w: r.w, h: y1 - y0 }
}

/// Whole rows of an image, borrowed.
struct PartialView<'a> {
    rect: PixelRect,
    pixels: &'a [Pixel],
}

impl<'a> PartialView<'a> {
    fn view(&self, clip: &PixelRect) -> View<'a> {
        View::clipped(&self.rect, self.pixels, clip)
    }
}

/// `img` cut down to `keep` (which it holds), moving the rows in place.
fn img_shrunk(mut img: PartialImage, keep: PixelRect) -> PartialImage {
    if img.rect == keep {
        return img;
    }
    let w = img.rect.w;
    for r in 0..keep.h {
        let src = (keep.y0 + r - img.rect.y0) * w + (keep.x0 - img.rect.x0);
        img.pixels.copy_within(src..src + keep.w, r * keep.w);
    }
    img.pixels.truncate(keep.area());
    img.pixels.shrink_to_fit();
    img.rect = keep;
    img
}

/// One round's blend of the band `keep`: this rank's image (digit `d`) and
/// the parts received (all other digits), front (digit 0) to back. When a
/// received part covers all the others it is the destination and nothing
/// is copied; otherwise the parts go onto their bounding rectangle.
fn blend_band(img: PartialImage, mut parts: Vec<Option<PartialImage>>, d: usize, keep: &PixelRect) -> PartialImage {
    let own = View::of(&img, keep);
    let rects: Vec<PixelRect> =
        (0..parts.len()).map(|e| if e == d { own.rect } else { parts[e].as_ref().unwrap().rect }).collect();
    let covers = |j: usize| rects.iter().all(|r| r.is_empty() || rects[j].intersect(r) == *r);
    let dest = (0..parts.len()).find(|&j| j != d && !rects[j].is_empty() && covers(j));
    let Some(j) = dest else {
        // The general case: own band first, the others over and under it.
        let mut acc = clip(&img, keep);
        drop(img);
        for e in (0..d).rev() {
            acc = over(parts[e].take().unwrap(), &acc);
        }
        for part in parts.into_iter().skip(d + 1).flatten() {
            acc = over(acc, &part);
        }
        return acc;
    };
    let mut acc = parts[j].take().unwrap();
    for (e, part) in parts.iter().enumerate().skip(j + 1) {
        let v = if e == d { View::of(&img, keep) } else { View::of(part.as_ref().unwrap(), &rects[e]) };
        blend_view(&mut acc, &v, true);
    }
    for e in (0..j).rev() {
        let v = if e == d { View::of(&img, keep) } else { View::of(parts[e].as_ref().unwrap(), &rects[e]) };
        blend_view(&mut acc, &v, false);
    }
    acc
}

fn offset(r: &Range<usize>, y0: usize) -> Range<usize> {
    r.start + y0..r.end + y0
}
