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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::composite::plan::tests::orders;

    /// An image, symbolically: the ranks it holds, front to back. "Over"
    /// of two is their concatenation (front first).
    type Symbolic = Vec<usize>;

    /// The schedule run on symbolic images: each rank starts with itself;
    /// checks every merge on the way and returns what each rank holds at
    /// the end (`None` once it has sent).
    fn simulate(order: &[usize]) -> Vec<Option<Symbolic>> {
        let p = order.len();
        let pos = |rank: usize| order.iter().position(|&r| r == rank).unwrap();
        let mut held: Vec<Option<Symbolic>> = (0..p).map(|r| Some(vec![r])).collect();
        let mut sent = vec![0usize; p];
        for (i, round) in tree_schedule(order).iter().enumerate() {
            let mut busy = vec![false; p];
            for m in &round.merges {
                for r in [m.front, m.back] {
                    assert!(!busy[r], "P={p} round {i}: rank {r} in two merges");
                    busy[r] = true;
                }
                assert!(pos(m.front) < pos(m.back), "P={p} round {i}: {m:?} has the back rank in front");
                assert_eq!(round.role(m.front), Role::Front { back: m.back });
                assert_eq!(round.role(m.back), Role::Back { front: m.front });
                let back = held[m.back].take().unwrap_or_else(|| panic!("P={p} round {i}: rank {} sent twice", m.back));
                sent[m.back] += 1;
                let front =
                    held[m.front].as_mut().unwrap_or_else(|| panic!("P={p}: {} receives after sending", m.front));
                // The two images are adjacent blocks of the order, the
                // front one first: then over(front, back) is their
                // concatenation's blend.
                let (last, first) = (*front.last().unwrap(), back[0]);
                assert_eq!(pos(last) + 1, pos(first), "P={p} round {i}: {m:?} merges blocks that are not adjacent");
                front.extend(back);
            }
            for (r, _) in busy.iter().enumerate().filter(|(_, &b)| !b) {
                assert_eq!(round.role(r), Role::Idle, "P={p} round {i}: rank {r} is in no merge");
            }
        }
        // No rank sends twice, every rank but the front-most sends once.
        for (r, &n) in sent.iter().enumerate() {
            assert_eq!(n, usize::from(r != order[0]), "P={p}: rank {r} sent {n} times");
        }
        held
    }

    #[test]
    fn tree_schedules_for_one_to_nine_ranks_blend_everything_once_in_order() {
        for p in 1..=9 {
            for order in orders(p) {
                let rounds = tree_schedule(&order);
                // ceil(log2 P) rounds, none for one rank.
                assert_eq!(rounds.len(), p.next_power_of_two().trailing_zeros() as usize, "P={p}");
                let held = simulate(&order);
                // The front-most rank ends with every image, each once,
                // in the order of a sequential front-to-back fold; the
                // others with nothing.
                let fold = order.iter().fold(Symbolic::new(), |mut acc, &r| {
                    acc.push(r);
                    acc
                });
                for (r, h) in held.iter().enumerate() {
                    if r == order[0] {
                        assert_eq!(h.as_ref(), Some(&fold), "P={p} order {order:?}");
                    } else {
                        assert_eq!(*h, None, "P={p}: rank {r} kept an image");
                    }
                }
            }
        }
        for p in [16, 17, 31, 64, 100] {
            simulate(&(0..p).rev().collect::<Vec<_>>());
        }
    }

    #[test]
    fn tree_schedule_is_yts_pairing() {
        let m = |front, back| Merge { front, back };
        let r = |merges: Vec<Merge>| Round { merges };
        assert_eq!(tree_schedule(&[3]), vec![]);
        assert_eq!(tree_schedule(&[1, 0]), vec![r(vec![m(1, 0)])]);
        // Five ranks, order 4 2 0 1 3: pairs at distance 1, 2, then 4.
        assert_eq!(
            tree_schedule(&[4, 2, 0, 1, 3]),
            vec![r(vec![m(4, 2), m(0, 1)]), r(vec![m(4, 0)]), r(vec![m(4, 3)])]
        );
        let last = &tree_schedule(&[4, 2, 0, 1, 3])[2];
        assert_eq!(last.role(3), Role::Back { front: 4 });
        assert_eq!(last.role(2), Role::Idle);
    }
}
