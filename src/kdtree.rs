//! The AMR kd-tree: a partition of a region of the domain into non-overlapping
//! bricks, each a box of cells of the finest grid available there.
//!
//! Built by inserting grids coarse to fine (as yt's AMRKDTree does): a leaf
//! that a finer grid overlaps is split along that grid's faces, so with
//! properly nested data no split plane ever cuts a cell of the grid that owns
//! a leaf. Leaves larger than `max_brick_cells` per axis are then halved on
//! their own level's lattice.
//!
//! All positions are integers on the finest level's lattice ("fine units");
//! a plane's coordinate is always computed as `domain_left + n * fine_width`,
//! so the ray caster and the tree agree bit for bit on where a plane is.
//!
//! The tree alone gives the visibility order of bricks (and of any subtree,
//! hence of MPI ranks) for any view direction: at each split the child on the
//! viewer's side comes first. Covered coarse cells never reach a brick.

use crate::amr::{Hierarchy, IBox};
use glam::DVec3;

/// A node of the tree.
#[derive(Clone, Debug)]
pub enum Node {
    /// Children: `left` holds fine coordinates `< pos` along `axis`.
    Split { axis: usize, pos: i64, left: usize, right: usize },
    /// A leaf: a brick, or empty space (no grid covers it).
    Leaf { brick: Option<usize> },
}

/// A brick: one box of cells of one grid.
#[derive(Clone, Debug)]
pub struct BrickInfo {
    pub id: usize,
    pub grid: usize,
    pub level: u32,
    /// Cells of the brick on its level's lattice.
    pub cells: IBox,
    /// The brick's region in fine units.
    pub fine: IBox,
}

impl BrickInfo {
    pub fn num_cells(&self) -> u64 {
        self.cells.volume() as u64
    }
}

/// Geometry of the fine lattice, shared by the tree and the ray caster.
#[derive(Clone, Copy, Debug)]
pub struct Lattice {
    pub domain_left: DVec3,
    /// Width of one fine unit per axis.
    pub fine_width: DVec3,
    /// Fine units of level 0 cells... per level via `fine_per_cell`.
    pub max_level: u32,
}

impl Lattice {
    /// The coordinate of plane `n` (fine units) along `axis`.
    #[inline(always)]
    pub fn plane(&self, axis: usize, n: i64) -> f64 {
        self.domain_left[axis] + n as f64 * self.fine_width[axis]
    }
}

/// The kd-tree over one region.
#[derive(Clone, Debug)]
pub struct KdTree {
    pub nodes: Vec<Node>,
    pub bricks: Vec<BrickInfo>,
    pub root: usize,
    /// The region the tree partitions, in fine units.
    pub region: IBox,
    pub lattice: Lattice,
    /// Fine units per cell of each level.
    pub fine_per_cell: Vec<i64>,
}

struct Builder<'a> {
    h: &'a Hierarchy,
    nodes: Vec<Node>,
    owner: Vec<Option<usize>>,
    fine_per_cell: Vec<i64>,
}

impl<'a> Builder<'a> {
    fn grid_fine(&self, g: usize) -> IBox {
        let gm = &self.h.grids[g];
        gm.cells.scaled(self.fine_per_cell[gm.level as usize])
    }

    fn new_leaf(&mut self, owner: Option<usize>) -> usize {
        self.nodes.push(Node::Leaf { brick: None });
        self.owner.push(owner);
        self.nodes.len() - 1
    }

    fn insert(&mut self, node: usize, bx: IBox, g: usize, gbox: &IBox) {
        if !bx.intersects(gbox) {
            return;
        }
        match self.nodes[node].clone() {
            Node::Split { axis, pos, left, right } => {
                let (mut lb, mut rb) = (bx, bx);
                lb.hi[axis] = pos;
                rb.lo[axis] = pos;
                self.insert(left, lb, g, gbox);
                self.insert(right, rb, g, gbox);
            }
            Node::Leaf { .. } => {
                if gbox.contains_box(&bx) {
                    self.owner[node] = Some(g);
                    return;
                }
                // A face of the grid strictly inside the leaf: the one that
                // halves the leaf most evenly keeps the tree shallow.
                let mut best: Option<(usize, i64, f64)> = None;
                for a in 0..3 {
                    for p in [gbox.lo[a], gbox.hi[a]] {
                        if p > bx.lo[a] && p < bx.hi[a] {
                            let f = (p - bx.lo[a]) as f64 / bx.extent(a) as f64;
                            let score = (f - 0.5).abs();
                            if best.is_none_or(|b| score < b.2) {
                                best = Some((a, p, score));
                            }
                        }
                    }
                }
                let (axis, pos, _) =
                    best.expect("a grid that overlaps a leaf without covering it has a face inside it");
                let owner = self.owner[node];
                let left = self.new_leaf(owner);
                let right = self.new_leaf(owner);
                self.nodes[node] = Node::Split { axis, pos, left, right };
                self.insert(node, bx, g, gbox);
            }
        }
    }
}

impl KdTree {
    /// Build the tree of `region` (fine units) from all grids of `h`.
    pub fn build(h: &Hierarchy, region: IBox, max_brick_cells: i64) -> KdTree {
        let max_level = h.max_level();
        let f_max = h.refinement(max_level);
        let fine_per_cell: Vec<i64> = (0..=max_level).map(|l| f_max / h.refinement(l)).collect();
        let mut b = Builder { h, nodes: Vec::new(), owner: Vec::new(), fine_per_cell: fine_per_cell.clone() };
        let root = b.new_leaf(None);
        let mut order: Vec<usize> = (0..h.grids.len()).collect();
        order.sort_by_key(|&g| (h.grids[g].level, g));
        for g in order {
            let gb = b.grid_fine(g);
            if gb.intersects(&region) {
                b.insert(root, region, g, &gb);
            }
        }
        let lattice = Lattice { domain_left: h.domain_left, fine_width: h.cell_width(max_level), max_level };
        let mut tree = KdTree { nodes: b.nodes, bricks: Vec::new(), root, region, lattice, fine_per_cell };
        // Turn owned leaves into bricks, halving the large ones on their lattice.
        let owners = b.owner;
        let mut stack = vec![(root, region)];
        while let Some((n, bx)) = stack.pop() {
            match tree.nodes[n].clone() {
                Node::Split { axis, pos, left, right } => {
                    let (mut lb, mut rb) = (bx, bx);
                    lb.hi[axis] = pos;
                    rb.lo[axis] = pos;
                    stack.push((left, lb));
                    stack.push((right, rb));
                }
                Node::Leaf { .. } => {
                    if let Some(g) = owners[n] {
                        tree.make_bricks(h, n, bx, g, max_brick_cells.max(1));
                    }
                }
            }
        }
        tree
    }

    fn make_bricks(&mut self, h: &Hierarchy, node: usize, fine: IBox, g: usize, max_cells: i64) {
        let level = h.grids[g].level;
        let f = self.fine_per_cell[level as usize];
        let cells = fine.coarsened(f);
        let (axis, ext) = (0..3).map(|a| (a, cells.extent(a))).max_by_key(|&(a, e)| (e, -(a as i64))).unwrap();
        if ext > max_cells {
            let pos = (cells.lo[axis] + ext / 2) * f;
            let (mut lb, mut rb) = (fine, fine);
            lb.hi[axis] = pos;
            rb.lo[axis] = pos;
            self.nodes.push(Node::Leaf { brick: None });
            let left = self.nodes.len() - 1;
            self.nodes.push(Node::Leaf { brick: None });
            let right = self.nodes.len() - 1;
            self.nodes[node] = Node::Split { axis, pos, left, right };
            self.make_bricks(h, left, lb, g, max_cells);
            self.make_bricks(h, right, rb, g, max_cells);
            return;
        }
        let id = self.bricks.len();
        self.bricks.push(BrickInfo { id, grid: g, level, cells, fine });
        self.nodes[node] = Node::Leaf { brick: Some(id) };
    }

    /// Brick ids front to back for rays travelling along `dir`.
    pub fn front_to_back(&self, dir: DVec3) -> Vec<usize> {
        let mut out = Vec::with_capacity(self.bricks.len());
        let mut stack = vec![self.root];
        while let Some(n) = stack.pop() {
            match &self.nodes[n] {
                Node::Leaf { brick } => out.extend(brick),
                Node::Split { axis, left, right, .. } => {
                    // The lower side is nearer when rays travel toward +axis.
                    if dir[*axis] >= 0.0 {
                        stack.push(*right);
                        stack.push(*left);
                    } else {
                        stack.push(*left);
                        stack.push(*right);
                    }
                }
            }
        }
        out
    }

    /// Visit the bricks a ray `o + t d` crosses for `t` in `[t0, t1]`, front to
    /// back, with the ray's parameter interval inside each brick.
    // Inlined into the caller, so the visit runs with the caller's
    // instruction set (the SIMD instances of the ray caster).
    #[inline(always)]
    pub fn traverse(&self, o: DVec3, d: DVec3, inv_d: DVec3, t0: f64, t1: f64, mut visit: impl FnMut(usize, f64, f64)) {
        self.traverse_while(o, d, inv_d, t0, t1, |b, a, c| {
            visit(b, a, c);
            true
        })
    }

    /// [`KdTree::traverse`] until `visit` returns false.
    #[inline(always)]
    pub fn traverse_while(
        &self,
        o: DVec3,
        d: DVec3,
        inv_d: DVec3,
        t0: f64,
        t1: f64,
        mut visit: impl FnMut(usize, f64, f64) -> bool,
    ) {
        for (b, ta, tb) in self.bricks_along(o, d, inv_d, t0, t1) {
            if !visit(b, ta, tb) {
                return;
            }
        }
    }

    /// The bricks a ray crosses for `t` in `[t0, t1]`, front to back, with
    /// the parameter interval in each: [`KdTree::traverse`] as an iterator,
    /// so a caller's per-brick work is its own code (compiled with its
    /// instruction set), not a closure's.
    #[inline(always)]
    pub fn bricks_along(&self, o: DVec3, d: DVec3, inv_d: DVec3, t0: f64, t1: f64) -> BricksAlong<'_> {
        let mut walk = BricksAlong { tree: self, o, d, inv_d, stack: smallvec::SmallVec::new() };
        let (mut t0, mut t1) = (t0, t1);
        // Clip to the region box.
        for a in 0..3 {
            let lo = self.lattice.plane(a, self.region.lo[a]);
            let hi = self.lattice.plane(a, self.region.hi[a]);
            if d[a] == 0.0 {
                if o[a] < lo || o[a] >= hi {
                    return walk;
                }
            } else {
                let (mut ta, mut tb) = ((lo - o[a]) * inv_d[a], (hi - o[a]) * inv_d[a]);
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                t0 = t0.max(ta);
                t1 = t1.min(tb);
            }
        }
        if t1 > t0 {
            walk.stack.push((self.root, t0, t1));
        }
        walk
    }

    /// Total cells over all bricks.
    pub fn num_cells(&self) -> u64 {
        self.bricks.iter().map(|b| b.num_cells()).sum()
    }

    /// The region of a brick in code-length coordinates.
    pub fn brick_bounds(&self, b: &BrickInfo) -> (DVec3, DVec3) {
        let lo = DVec3::new(
            self.lattice.plane(0, b.fine.lo[0]),
            self.lattice.plane(1, b.fine.lo[1]),
            self.lattice.plane(2, b.fine.lo[2]),
        );
        let hi = DVec3::new(
            self.lattice.plane(0, b.fine.hi[0]),
            self.lattice.plane(1, b.fine.hi[1]),
            self.lattice.plane(2, b.fine.hi[2]),
        );
        (lo, hi)
    }
}

/// The whole domain in fine units.
pub fn domain_fine(h: &Hierarchy) -> IBox {
    h.domain_cells(h.max_level())
}

/// The iterator of [`KdTree::bricks_along`]: `(brick, t0, t1)`.
pub struct BricksAlong<'a> {
    tree: &'a KdTree,
    o: DVec3,
    d: DVec3,
    inv_d: DVec3,
    /// Nodes still to visit with their parameter intervals, nearest on
    /// top; on the stack for trees up to 32 deep (no allocation per ray).
    stack: smallvec::SmallVec<[(usize, f64, f64); 32]>,
}

impl Iterator for BricksAlong<'_> {
    type Item = (usize, f64, f64);

    #[inline(always)]
    fn next(&mut self) -> Option<(usize, f64, f64)> {
        let (o, d, inv_d) = (self.o, self.d, self.inv_d);
        while let Some((n, a, b)) = self.stack.pop() {
            match &self.tree.nodes[n] {
                Node::Leaf { brick } => {
                    if let Some(id) = brick {
                        return Some((*id, a, b));
                    }
                }
                &Node::Split { axis, pos, left, right } => {
                    let x = self.tree.lattice.plane(axis, pos);
                    let (oa, da) = (o[axis], d[axis]);
                    if da == 0.0 {
                        self.stack.push((if oa < x { left } else { right }, a, b));
                        continue;
                    }
                    let near_left = oa < x || (oa == x && da > 0.0);
                    let (near, far) = if near_left { (left, right) } else { (right, left) };
                    let ts = (x - oa) * inv_d[axis];
                    if ts < 0.0 || ts >= b {
                        self.stack.push((near, a, b));
                    } else if ts <= a {
                        self.stack.push((far, a, b));
                    } else {
                        self.stack.push((far, ts, b));
                        self.stack.push((near, a, ts));
                    }
                }
            }
        }
        None
    }
}
