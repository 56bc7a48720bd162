//! Compositing of partial images across ranks in visibility order.
//!
//! `gather_over`: every rank sends its partial image to rank 0, which blends
//! them front to back with the "over" operator. Correct for any rank count;
//! the distributed schedules (binary swap, tree) build on the same operator.

use crate::camera::PixelRect;
use crate::comm::Comm;
use crate::error::Result;
use crate::image::{PartialImage, Pixel};

const TAG_GATHER_IMG: u32 = 0x100;

/// Serialise a partial image: rect as 4 u64, then pixels.
pub fn encode(img: &PartialImage) -> Vec<u8> {
    let mut out = Vec::with_capacity(32 + img.pixels.len() * std::mem::size_of::<Pixel>());
    for v in [img.rect.x0, img.rect.y0, img.rect.w, img.rect.h] {
        out.extend_from_slice(&(v as u64).to_le_bytes());
    }
    out.extend_from_slice(bytemuck::cast_slice(&img.pixels));
    out
}

pub fn decode(b: &[u8]) -> PartialImage {
    let u = |i: usize| u64::from_le_bytes(b[i * 8..i * 8 + 8].try_into().unwrap()) as usize;
    let rect = PixelRect { x0: u(0), y0: u(1), w: u(2), h: u(3) };
    let pixels: Vec<Pixel> = bytemuck::pod_collect_to_vec(&b[32..]);
    PartialImage { rect, pixels }
}

/// Blend all ranks' partial images on rank 0; `order` lists ranks front to back.
pub fn gather_over(comm: &dyn Comm, local: PartialImage, full: PixelRect, order: &[usize]) -> Result<Option<PartialImage>> {
    if comm.size() == 1 {
        return Ok(Some(local.crop(full)));
    }
    let parts = comm.gather(&encode(&local))?;
    Ok(parts.map(|parts| {
        let imgs: Vec<PartialImage> = parts.iter().map(|p| decode(p)).collect();
        let mut acc = PartialImage::clear(full);
        // Back to front: each nearer image goes over the accumulated one.
        for &r in order.iter().rev() {
            let mut front = imgs[r].crop(full);
            front.blend_from(&acc, true);
            acc = front;
        }
        acc
    }))
}
