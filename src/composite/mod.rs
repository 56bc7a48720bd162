//! Compositing of the ranks' partial images in visibility order.
//!
//! Pure schedules ([`Plan`], [`tree_schedule`]) are separate from the
//! executors ([`composite`]), which run a schedule over any [`Comm`].
//! Strategies:
//!
//! * **Binary swap** (default), generalised to any rank count as radix-k:
//!   P is factored into rounds `k_0 k_1 ...` (all 2s when P is a power of two:
//!   classic binary swap; a prime P is a single direct-send round). In round r
//!   the ranks whose visibility positions differ only in mixed-radix digit r
//!   form a group; each holds the same piece of the image for adjacent blocks
//!   of the visibility order, splits it into `k_r` row bands, and keeps band d
//!   (its digit), receiving that band from the others and blending them in
//!   digit order. After the last round every rank owns a disjoint band of
//!   about 1/P of the image rows (image-plane decomposition).
//! * **Tree** (yt's scheme): positions pair up in log2 P rounds, the front
//!   one receiving the back one's whole image; the front-most rank ends with
//!   everything.
//!
//! Both are exact: the same "over" operations as a sequential front-to-back
//! blend, grouped differently (float rounding only).
//!
//! One file per concept, as IceT keeps one per strategy: `plan` (the
//! radix-k schedule), `swap` (its executor), `tree` (the tree's schedule and
//! executor), `exchange` (the pairs' streamed exchange both use), `wire`
//! (the forms pixels travel in), `view` (borrowed pixel rectangles and
//! their blends), `gather` (the final gather to rank 0). This file has the
//! entry points and the image-level "over".

mod exchange;
mod gather;
mod plan;
mod swap;
mod tree;
mod view;
mod wire;

pub use gather::gather_to_root;
pub use plan::{band, factors, Plan};
pub use tree::{tree_schedule, Merge, Role, Round};
pub use wire::{decode_runs, encode_runs};

use crate::camera::PixelRect;
use crate::comm::Comm;
use crate::error::Result;
use crate::image::PartialImage;
use std::ops::Range;

/// Compositing strategy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Strategy {
    BinarySwap,
    Tree,
}

/// Message tags: binary swap's rounds (plus the round), the final gather,
/// the tree. Kept together so the tag space is seen in one place.
const TAG_ROUND: u32 = 0x200;
const TAG_FINAL: u32 = 0x300;
const TAG_TREE: u32 = 0x400;

/// The part of `img` inside `clip` (its rect shrunk to the overlap).
pub fn clip(img: &PartialImage, clip: &PixelRect) -> PartialImage {
    let r = img.rect.intersect(clip);
    if r.is_empty() {
        return PartialImage { rect: PixelRect::default(), pixels: Vec::new() };
    }
    img.crop(r)
}

/// `front` over `back`, on the bounding rectangle of both.
pub fn over(front: PartialImage, back: &PartialImage) -> PartialImage {
    if back.rect.is_empty() {
        return front;
    }
    if front.rect.is_empty() {
        return back.clone();
    }
    if front.rect.intersect(&back.rect) == back.rect {
        // The back image lies inside the front one: blend in place.
        let mut out = front;
        out.blend_from(back, true);
        return out;
    }
    let x0 = front.rect.x0.min(back.rect.x0);
    let y0 = front.rect.y0.min(back.rect.y0);
    let x1 = (front.rect.x0 + front.rect.w).max(back.rect.x0 + back.rect.w);
    let y1 = (front.rect.y0 + front.rect.h).max(back.rect.y0 + back.rect.h);
    let rect = PixelRect { x0, y0, w: x1 - x0, h: y1 - y0 };
    let mut out = front.crop(rect);
    out.blend_from(back, true);
    out
}

/// Statistics of one rank's compositing.
#[derive(Clone, Debug, Default)]
pub struct Stats {
    pub bytes_sent: u64,
    pub peak_pixels: usize,
}

/// Composite the ranks' partial images; returns each rank's final piece
/// (rows it owns, and its pixels) — the whole image on the front rank for
/// [`Strategy::Tree`], an empty piece elsewhere.
pub fn composite(
    comm: &dyn Comm,
    local: PartialImage,
    full: PixelRect,
    order: &[usize],
    strategy: Strategy,
    stats: &mut Stats,
) -> Result<(Range<usize>, PartialImage)> {
    composite_with(comm, local, full, order, strategy, Wire::default(), stats)
}

/// How the streamed chunks travel. Every choice gives the same image, bit
/// for bit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Wire {
    /// Run-length encode clear pixels where that is shorter (default on).
    pub rle: bool,
    /// Grey opacity: 16 bytes a pixel (colour and one transmittance) for
    /// each chunk whose pixels all have three equal transmittances, as
    /// grey-opacity renders make them (default off; the renders set it).
    pub grey: bool,
}

impl Default for Wire {
    fn default() -> Wire {
        Wire { rle: true, grey: false }
    }
}

/// [`composite`], with the chunks sent as `wire` says.
pub fn composite_with(
    comm: &dyn Comm,
    local: PartialImage,
    full: PixelRect,
    order: &[usize],
    strategy: Strategy,
    wire: Wire,
    stats: &mut Stats,
) -> Result<(Range<usize>, PartialImage)> {
    let img = if full.intersect(&local.rect) == local.rect { local } else { clip(&local, &full) };
    stats.peak_pixels = stats.peak_pixels.max(img.pixels.len());
    let rows_all = full.y0..full.y0 + full.h;
    if comm.size() == 1 {
        return Ok((rows_all, img));
    }
    match strategy {
        Strategy::BinarySwap => swap::binary_swap(comm, img, full, order, wire, stats),
        Strategy::Tree => tree::tree(comm, img, full, order, wire, stats),
    }
}
