//! Decomposition of the domain across ranks: the top of the kd-tree.
//!
//! The domain is split recursively into P boxes on level-0 cell planes (which
//! are cell planes of every level, so no brick ever cuts a cell), each split
//! placed so the two sides' estimated costs are in the ratio of the ranks
//! they get (`floor(n/2)` : `ceil(n/2)`). The cost of a region is the number
//! of finest cells in it (the samples a ray spends there scale with it),
//! refined levels included. Every rank computes the same decomposition from
//! the hierarchy alone, and the visibility order of the ranks for a view
//! direction from the split tree alone.

use crate::amr::{Hierarchy, IBox};
use crate::kdtree::{self, KdTree};
use glam::DVec3;

#[derive(Clone, Debug)]
enum RankNode {
    /// `pos`: the split plane's coordinate (code length) along `axis`.
    Split {
        axis: usize,
        pos: f64,
        left: Box<RankNode>,
        right: Box<RankNode>,
    },
    Leaf {
        rank: usize,
    },
}

/// P rank boxes (fine units) and the split tree that orders them.
#[derive(Clone, Debug)]
pub struct Decomposition {
    pub boxes: Vec<IBox>,
    /// Estimated cost (finest cells) per rank.
    pub costs: Vec<f64>,
    root: RankNode,
}

/// Finest cells per fine unit of volume: brick cells spread uniformly over the brick.
fn slab_costs(tree: &KdTree, bx: &IBox, axis: usize, step: i64) -> Vec<f64> {
    let n = ((bx.extent(axis) + step - 1) / step).max(0) as usize;
    let mut hist = vec![0.0; n];
    for b in &tree.bricks {
        let part = b.fine.intersect(bx);
        if part.is_empty() {
            continue;
        }
        let density = b.num_cells() as f64 / b.fine.volume() as f64;
        let cross = (part.volume() / part.extent(axis)) as f64 * density;
        let (mut x, end) = (part.lo[axis], part.hi[axis]);
        while x < end {
            let slab = ((x - bx.lo[axis]) / step) as usize;
            let slab_end = bx.lo[axis] + (slab as i64 + 1) * step;
            let y = slab_end.min(end);
            hist[slab] += cross * (y - x) as f64;
            x = y;
        }
    }
    hist
}

impl Decomposition {
    /// Split the domain of `h` for `ranks` ranks.
    pub fn new(h: &Hierarchy, ranks: usize) -> Decomposition {
        let domain = kdtree::domain_fine(h);
        let step = h.refinement(h.max_level());
        // Metadata-only tree of the whole domain: costs per brick.
        let tree = KdTree::build(h, domain, 64);
        let mut boxes = vec![IBox::new([0; 3], [0; 3]); ranks.max(1)];
        let root = split(&tree, domain, 0, ranks.max(1), step, &mut boxes);
        let costs = boxes
            .iter()
            .map(|bx| {
                tree.bricks
                    .iter()
                    .map(|b| {
                        let part = b.fine.intersect(bx);
                        if part.is_empty() {
                            0.0
                        } else {
                            b.num_cells() as f64 * part.volume() as f64 / b.fine.volume() as f64
                        }
                    })
                    .sum()
            })
            .collect();
        Decomposition { boxes, costs, root }
    }

    /// Ranks front to back for rays travelling along `dir`.
    pub fn visibility_order(&self, dir: DVec3) -> Vec<usize> {
        self.order(&|axis, _| dir[axis] >= 0.0)
    }

    /// Ranks front to back for rays that all start at `eye`: at each split,
    /// the side holding the eye first. Valid for every ray from that point,
    /// whatever its direction (the split tree is a BSP tree).
    pub fn visibility_order_from(&self, eye: DVec3) -> Vec<usize> {
        self.order(&|axis, pos| eye[axis] < pos)
    }

    /// The leaves in split-tree order, the left side first where
    /// `left_first(axis, plane)` says so.
    fn order(&self, left_first: &dyn Fn(usize, f64) -> bool) -> Vec<usize> {
        fn walk(n: &RankNode, left_first: &dyn Fn(usize, f64) -> bool, out: &mut Vec<usize>) {
            match n {
                RankNode::Leaf { rank } => out.push(*rank),
                RankNode::Split { axis, pos, left, right } => {
                    let (a, b) = if left_first(*axis, *pos) { (left, right) } else { (right, left) };
                    walk(a, left_first, out);
                    walk(b, left_first, out);
                }
            }
        }
        let mut out = Vec::with_capacity(self.boxes.len());
        walk(&self.root, left_first, &mut out);
        out
    }

    /// The smallest distance from `p` to a split plane between ranks
    /// (infinite for one rank).
    pub fn distance_to_splits(&self, p: DVec3) -> f64 {
        fn walk(n: &RankNode, p: DVec3) -> f64 {
            match n {
                RankNode::Leaf { .. } => f64::INFINITY,
                RankNode::Split { axis, pos, left, right } => {
                    (p[*axis] - pos).abs().min(walk(left, p)).min(walk(right, p))
                }
            }
        }
        walk(&self.root, p)
    }

    /// max / mean of the per-rank costs (1 is perfect balance).
    pub fn imbalance(&self) -> f64 {
        let mean = self.costs.iter().sum::<f64>() / self.costs.len() as f64;
        let max = self.costs.iter().cloned().fold(0.0, f64::max);
        if mean > 0.0 {
            max / mean
        } else {
            1.0
        }
    }
}

fn split(tree: &KdTree, bx: IBox, first: usize, n: usize, step: i64, boxes: &mut [IBox]) -> RankNode {
    if n == 1 {
        boxes[first] = bx;
        return RankNode::Leaf { rank: first };
    }
    let nl = n / 2;
    let target = nl as f64 / n as f64;
    // Axes by extent, longest first; pick the plane closest to the target share.
    let mut axes = [0usize, 1, 2];
    axes.sort_by_key(|&a| std::cmp::Reverse(bx.extent(a)));
    let mut best: Option<(usize, i64, f64)> = None;
    for &a in &axes {
        let slabs = bx.extent(a) / step;
        if slabs < 2 {
            continue;
        }
        let hist = slab_costs(tree, &bx, a, step);
        let total: f64 = hist.iter().sum();
        let mut acc = 0.0;
        for (i, c) in hist.iter().enumerate().take(hist.len() - 1) {
            acc += c;
            let frac = if total > 0.0 { acc / total } else { (i + 1) as f64 / hist.len() as f64 };
            let score = (frac - target).abs();
            if best.is_none_or(|b| score < b.2 - 1e-12) {
                best = Some((a, bx.lo[a] + (i as i64 + 1) * step, score));
            }
        }
        // Prefer the longest axis unless another is clearly better balanced.
        if best.is_some_and(|b| b.2 < 0.02) {
            break;
        }
    }
    match best {
        Some((axis, pos, _)) => {
            let (mut lb, mut rb) = (bx, bx);
            lb.hi[axis] = pos;
            rb.lo[axis] = pos;
            let left = split(tree, lb, first, nl, step, boxes);
            let right = split(tree, rb, first + nl, n - nl, step, boxes);
            RankNode::Split { axis, pos: tree.lattice.plane(axis, pos), left: Box::new(left), right: Box::new(right) }
        }
        None => {
            // A single root cell cannot be split: the other ranks get nothing.
            boxes[first] = bx;
            let mut node = RankNode::Leaf { rank: first };
            for (r, slot) in (first + 1..first + n).zip(&mut boxes[first + 1..first + n]) {
                *slot = IBox::new(bx.lo, bx.lo);
                node = RankNode::Split {
                    axis: 0,
                    pos: tree.lattice.plane(0, bx.lo[0]),
                    left: Box::new(node),
                    right: Box::new(RankNode::Leaf { rank: r }),
                };
            }
            node
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Unit cube; level 0 of `root^3` cells, and optionally level 1 on [0, 1/2]^3.
    fn cube(root: i64, refined: bool) -> Hierarchy {
        let n = root as usize;
        let mut grids = vec![("root".to_string(), 0, DVec3::ZERO, DVec3::ONE, [n; 3])];
        if refined {
            grids.push(("fine".to_string(), 1, DVec3::ZERO, DVec3::splat(0.5), [n; 3]));
        }
        Hierarchy::new("cube", DVec3::ZERO, DVec3::ONE, [root; 3], vec![2], grids, vec!["density".into()]).unwrap()
    }

    #[test]
    fn a_uniform_cube_is_halved_then_quartered() {
        let d = Decomposition::new(&cube(8, false), 2);
        assert_eq!(d.boxes, [IBox::new([0; 3], [4, 8, 8]), IBox::new([4, 0, 0], [8; 3])]);
        assert_eq!(d.costs, [256.0, 256.0]);
        assert_eq!(d.imbalance(), 1.0);
        assert_eq!(d.visibility_order(DVec3::X), [0, 1]);
        assert_eq!(d.visibility_order(-DVec3::X), [1, 0]);
        // Four ranks: x at the middle, then each half along y (its longest axis).
        let d = Decomposition::new(&cube(8, false), 4);
        assert_eq!(
            d.boxes,
            [
                IBox::new([0, 0, 0], [4, 4, 8]),
                IBox::new([0, 4, 0], [4, 8, 8]),
                IBox::new([4, 0, 0], [8, 4, 8]),
                IBox::new([4, 4, 0], [8, 8, 8]),
            ]
        );
        assert_eq!(d.visibility_order_from(DVec3::new(2.0, 0.9, 0.5)), [3, 2, 1, 0]);
        assert_eq!(d.visibility_order_from(DVec3::new(-1.0, 0.1, 0.5)), [0, 1, 2, 3]);
        assert_eq!(d.visibility_order_from(DVec3::new(0.1, 0.9, 0.5)), [1, 0, 3, 2]);
        assert!((d.distance_to_splits(DVec3::new(0.4, 0.7, 0.1)) - 0.1).abs() < 1e-12);
        assert_eq!(Decomposition::new(&cube(8, false), 1).distance_to_splits(DVec3::ZERO), f64::INFINITY);
    }

    #[test]
    fn splits_follow_the_cost_of_refined_cells() {
        // Level 1 (64 cells, density 1 per fine unit) on x < 4 of the 8^3
        // fine lattice, level 0's 56 uncovered cells (1/8) elsewhere: slabs
        // of 2 along x cost 44, 44, 16, 16, so the best cut is at x = 2
        // (a share of 44/120 against 88/120 at x = 4).
        let d = Decomposition::new(&cube(4, true), 2);
        assert_eq!(d.boxes, [IBox::new([0; 3], [2, 8, 8]), IBox::new([2, 0, 0], [8; 3])]);
        assert!((d.costs[0] - 44.0).abs() < 1e-9 && (d.costs[1] - 76.0).abs() < 1e-9, "{:?}", d.costs);
        assert!((d.imbalance() - 76.0 / 60.0).abs() < 1e-12);
    }

    #[test]
    fn a_single_root_cell_goes_to_the_first_rank() {
        let d = Decomposition::new(&cube(1, false), 3);
        let empty = IBox::new([0; 3], [0; 3]);
        assert_eq!(d.boxes, [IBox::new([0; 3], [1; 3]), empty, empty]);
        assert_eq!(d.costs, [1.0, 0.0, 0.0]);
        assert_eq!(d.visibility_order(DVec3::X), [0, 1, 2]);
        assert_eq!(d.visibility_order(-DVec3::X), [2, 1, 0]);
    }
}
