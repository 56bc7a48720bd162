//! The pairs' streamed exchange: two ranks send each other a part of their
//! images in chunks of about 4 MiB, each chunk in a wire form
//! ([`super::wire`]), the incoming one handed to a sink or blended in place.
//! Binary swap's pairs use it both ways, the tree one way.

use super::view::{blend_into, blend_slices, row_pieces, Rows, View};
use super::wire::{chunk_of, encode_chunk, Chunk};
use super::{Stats, Wire};
use crate::camera::PixelRect;
use crate::comm::Comm;
use crate::error::Result;
use crate::image::Pixel;
use std::ops::Range;

/// Pixels per chunk of a streamed exchange (4 MiB of 24-byte pixels).
const CHUNK_PIXELS: usize = (4 << 20) / std::mem::size_of::<Pixel>();

/// Rows per chunk of a `w`-pixel-wide part.
fn chunk_rows(w: usize) -> usize {
    (CHUNK_PIXELS / w.max(1)).max(1)
}

/// Send `out` (rows of a part, in chunks of [`chunk_rows`]) to `peer` while
/// receiving its part `rect` the same way into one chunk-sized buffer,
/// handing each incoming chunk (rows of `rect`, relative) to `sink`. Both
/// sides of a pair always use this protocol. Chunks go as `wire` says
/// ([`encode_chunk`]); the receiver tells the forms apart by length.
#[allow(clippy::too_many_arguments)]
pub(super) fn exchange_chunks(
    comm: &dyn Comm,
    peer: usize,
    tag: u32,
    wire: Wire,
    out: &Rows,
    rect: PixelRect,
    held: usize,
    stats: &mut Stats,
    mut sink: impl FnMut(Range<usize>, Chunk<'_>) -> Result<()>,
) -> Result<()> {
    let (cs, cr) = (chunk_rows(out.rect.w), chunk_rows(rect.w));
    let ns = if out.rect.is_empty() { 0 } else { out.rect.h.div_ceil(cs) };
    let nr = if rect.is_empty() { 0 } else { rect.h.div_ceil(cr) };
    let mut buf: Vec<Pixel> = bytemuck::zeroed_vec(if nr > 0 { cr.min(rect.h) * rect.w } else { 0 });
    stats.peak_pixels = stats.peak_pixels.max(held + buf.len());
    let mut scratch = Vec::new();
    let mut enc = Vec::new();
    let mut grey = Vec::new();
    for i in 0..ns.max(nr) {
        let send: &[Pixel] = if i < ns { out.chunk(i * cs, ((i + 1) * cs).min(out.rect.h), &mut scratch) } else { &[] };
        let bytes: &[u8] = encode_chunk(send, wire, &mut enc, &mut grey);
        let rows = if i < nr { (i * cr)..((i + 1) * cr).min(rect.h) } else { 0..0 };
        let got = &mut buf[..rows.len() * rect.w];
        stats.bytes_sent += bytes.len() as u64;
        let n = comm.sendrecv_upto(peer, peer, tag, bytes, bytemuck::cast_slice_mut(got))?;
        if !rows.is_empty() {
            // Told apart by length: 24 bytes a pixel is raw; in grey,
            // 16 bytes a pixel is raw grey and anything shorter grey runs;
            // else anything shorter is runs.
            let k = got.len();
            sink(rows, chunk_of(&bytemuck::cast_slice(got)[..n], k, wire)?)?;
        }
    }
    let extra = enc.capacity() + std::mem::size_of_val(grey.as_slice());
    stats.peak_pixels = stats.peak_pixels.max(held + buf.len() + extra.div_ceil(std::mem::size_of::<Pixel>()));
    Ok(())
}

/// [`exchange_chunks`], blending each incoming chunk into `dst` (whole rows
/// of `dst_rect`, which holds `rect`): `dst` over it when `dst_in_front`.
/// Clear pixels between runs are blended with CLEAR (see `is_clear`).
#[allow(clippy::too_many_arguments)]
pub(super) fn exchange_blend(
    comm: &dyn Comm,
    peer: usize,
    tag: u32,
    wire: Wire,
    out: &Rows,
    rect: PixelRect,
    dst_rect: PixelRect,
    dst: &mut [Pixel],
    dst_in_front: bool,
    held: usize,
    stats: &mut Stats,
) -> Result<()> {
    let w = rect.w;
    if !rect.is_empty() && dst_rect.intersect(&rect) != rect {
        return Err(crate::error::Error::invalid(format!(
            "compositing: rank {peer}'s part {rect:?} is not inside this rank's rows {dst_rect:?}"
        )));
    }
    exchange_chunks(comm, peer, tag, wire, out, rect, held, stats, |rows, got| {
        if let Chunk::Raw(px) = got {
            let part = View {
                rect: PixelRect { x0: rect.x0, y0: rect.y0 + rows.start, w, h: rows.len() },
                pixels: px,
                stride: w,
            };
            blend_into(dst_rect, dst, &part, dst_in_front);
            return Ok(());
        }
        // Run by run; the clear pixels between runs are blended with CLEAR
        // (see `is_clear`). `dst_rect` holds `rect` (checked above).
        let at_dst =
            |r: usize, c: usize| (rect.y0 + rows.start + r - dst_rect.y0) * dst_rect.w + (rect.x0 + c - dst_rect.x0);
        let gap = |dst: &mut [Pixel], from: usize, to: usize| {
            row_pieces(w, from, to - from, |r, c, _, k| {
                let a = at_dst(r, c);
                blend_slices(&mut dst[a..a + k], std::iter::repeat(Pixel::CLEAR), dst_in_front)
            })
        };
        let mut next = 0;
        got.runs(|at, px| {
            gap(dst, next, at);
            row_pieces(w, at, px.len(), |r, c, done, k| {
                let a = at_dst(r, c);
                px.slice(done, done + k).blend_to(&mut dst[a..a + k], dst_in_front)
            });
            next = at + px.len();
        })?;
        gap(dst, next, rows.len() * w);
        Ok(())
    })
}
