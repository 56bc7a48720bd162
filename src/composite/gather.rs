//! The final gather: every rank's piece to rank 0, assembled into the whole
//! image.

use super::view::row_pieces;
use super::wire::{chunk_of, encode_chunk, rect_bytes, rect_from, Span};
use super::{Stats, Wire, TAG_FINAL};
use crate::camera::PixelRect;
use crate::comm::Comm;
use crate::error::Result;
use crate::image::{PartialImage, Pixel};

/// Assemble the final pieces on rank 0 (the whole image, CLEAR where no rank
/// drew). Each piece travels as one message: its rect (32 bytes), then its
/// pixels in a form of `wire` ([`encode_chunk`]).
pub fn gather_to_root(
    comm: &dyn Comm,
    piece: &PartialImage,
    full: PixelRect,
    wire: Wire,
    stats: &mut Stats,
) -> Result<Option<PartialImage>> {
    if comm.size() == 1 {
        return Ok(Some(piece.crop(full)));
    }
    if comm.rank() == 0 {
        let mut out = PartialImage::try_clear(full)?;
        let place = |out: &mut PartialImage, rect: PixelRect, at: usize, pixels: Span| {
            row_pieces(rect.w, at, pixels.len(), |row, col, done, k| {
                let a = (rect.y0 + row - full.y0) * full.w + (rect.x0 + col - full.x0);
                pixels.slice(done, done + k).copy_to(&mut out.pixels[a..a + k]);
            })
        };
        if !piece.rect.is_empty() {
            place(&mut out, piece.rect, 0, Span::Px(&piece.pixels));
        }
        for r in 1..comm.size() {
            let b = comm.recv(r, TAG_FINAL)?;
            let rect = rect_from(b.get(..32).unwrap_or(&b))?;
            if !rect.is_empty() && full.intersect(&rect) != rect {
                return Err(crate::error::Error::invalid(format!(
                    "compositing: rank {r}'s piece {rect:?} is outside the image {full:?}"
                )));
            }
            let body = &b[32..];
            // In place when the buffer is aligned for pixels, else copied
            // into an aligned one.
            let copy: Vec<Pixel>;
            let body: &[u8] = if (body.as_ptr() as usize).is_multiple_of(std::mem::align_of::<Pixel>()) {
                body
            } else {
                let mut c: Vec<Pixel> = bytemuck::zeroed_vec(body.len().div_ceil(std::mem::size_of::<Pixel>()));
                bytemuck::cast_slice_mut::<Pixel, u8>(&mut c)[..body.len()].copy_from_slice(body);
                copy = c;
                &bytemuck::cast_slice(&copy)[..body.len()]
            };
            if !rect.is_empty() {
                chunk_of(body, rect.area(), wire)?.runs(|at, px| place(&mut out, rect, at, px))?;
            }
        }
        Ok(Some(out))
    } else {
        let (mut enc, mut grey) = (Vec::new(), Vec::new());
        let body = encode_chunk(&piece.pixels, wire, &mut enc, &mut grey);
        let mut msg = Vec::with_capacity(32 + body.len());
        msg.extend_from_slice(&rect_bytes(&piece.rect));
        msg.extend_from_slice(body);
        stats.bytes_sent += msg.len() as u64;
        comm.send(0, TAG_FINAL, &msg)?;
        Ok(None)
    }
}
