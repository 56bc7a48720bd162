//! The tree strategy (yt's reduction): visibility positions pair up in
//! ceil(log2 P) rounds, the back one of each pair streaming its whole image
//! to the front one, which puts its own image over it; the front-most rank
//! ends with everything. The schedule is pure ([`tree_schedule`]); the
//! executor ([`tree`]) runs it over a [`Comm`].

use super::exchange::{exchange_blend, exchange_chunks};
use super::view::{Rows, View};
use super::wire::{rect_bytes, rect_from};
use super::{over, Stats, Wire, TAG_TREE};
use crate::camera::PixelRect;
use crate::comm::Comm;
use crate::error::Result;
use crate::image::PartialImage;
use std::ops::Range;

/// One transfer of the tree: rank `back` sends its whole image (everything
/// it has gathered so far) to rank `front`, which puts its own image over
/// it. `front` comes before `back` in the visibility order, and their
/// images are adjacent blocks of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Merge {
    pub front: usize,
    pub back: usize,
}

/// The merges of one round, between disjoint pairs of ranks.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Round {
    pub merges: Vec<Merge>,
}

/// What a rank does in one round of the tree.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Receive rank `back`'s image and put this one over it.
    Front { back: usize },
    /// Send this image to rank `front`; the rank is then done.
    Back { front: usize },
    /// Nothing this round (it waits, or it is done).
    Idle,
}

impl Round {
    /// `rank`'s part in this round.
    pub fn role(&self, rank: usize) -> Role {
        for m in &self.merges {
            if m.front == rank {
                return Role::Front { back: m.back };
            }
            if m.back == rank {
                return Role::Back { front: m.front };
            }
        }
        Role::Idle
    }
}

/// The tree schedule for the ranks of `order` (their visibility order,
/// front first): in round `r`, with `s = 2^r`, the rank at each position
/// `p` that is a multiple of `2s` receives from the one at `p + s`, when
/// there is one. ceil(log2 P) rounds (none for one rank); `order[0]` ends
/// with every image, each put in once, in order.
pub fn tree_schedule(order: &[usize]) -> Vec<Round> {
    let n = order.len();
    let mut rounds = Vec::new();
    let mut step = 1;
    while step < n {
        let merges = (0..n)
            .step_by(2 * step)
            .filter(|&p| p + step < n)
            .map(|p| Merge { front: order[p], back: order[p + step] })
            .collect();
        rounds.push(Round { merges });
        step *= 2;
    }
    rounds
}

/// The tree over more than one rank, for `img` (already inside `full`):
/// the whole image on the front rank, an empty piece elsewhere.
pub(super) fn tree(
    comm: &dyn Comm,
    mut img: PartialImage,
    full: PixelRect,
    order: &[usize],
    wire: Wire,
    stats: &mut Stats,
) -> Result<(Range<usize>, PartialImage)> {
    let me = comm.rank();
    let rows_all = full.y0..full.y0 + full.h;
    // A rank missing from the order is a bug of the caller's (a panic, as
    // in binary swap's `Plan::position_of`).
    order.iter().position(|&r| r == me).unwrap();
    for (round, merges) in tree_schedule(order).iter().enumerate() {
        crate::fault::enter(&format!("composite.{round}"), me)?;
        // The back image streams to the front one in chunks (the
        // pairs' protocol, one way): blended in place when the front
        // image holds it, else received whole and put over it.
        let none = PixelRect::default();
        match merges.role(me) {
            Role::Front { back: peer } => {
                let rect = rect_from(&comm.sendrecv_pair(peer, peer, TAG_TREE, &rect_bytes(&none))?)?;
                stats.bytes_sent += 32;
                let empty = Rows { rect: none, view: View { rect: none, pixels: &[], stride: 0 } };
                let held = img.pixels.len();
                if img.rect.intersect(&rect) == rect {
                    let r = img.rect;
                    let px = &mut img.pixels;
                    exchange_blend(comm, peer, TAG_TREE, wire, &empty, rect, r, px, true, held, stats)?;
                } else {
                    let mut got = PartialImage { rect, pixels: bytemuck::zeroed_vec(rect.area()) };
                    let w = rect.w;
                    exchange_chunks(comm, peer, TAG_TREE, wire, &empty, rect, held + rect.area(), stats, |rows, c| {
                        c.place(&mut got.pixels[rows.start * w..rows.end * w])
                    })?;
                    img = over(img, &got);
                }
            }
            Role::Back { front: peer } => {
                let v = View::of(&img, &img.rect);
                comm.sendrecv_pair(peer, peer, TAG_TREE, &rect_bytes(&v.rect))?;
                stats.bytes_sent += 32;
                let held = img.pixels.len();
                exchange_chunks(comm, peer, TAG_TREE, wire, &v.to_rows(), none, held, stats, |_, _| Ok(()))?;
                return Ok((0..0, PartialImage { rect: PixelRect::default(), pixels: Vec::new() }));
            }
            Role::Idle => {}
        }
    }
    Ok((rows_all, img))
}
