//! The radix-k (binary-swap) schedule, pure: how P is factored into rounds,
//! which visibility positions form a group in each round, and which rows
//! each position holds before and after every round. No communication here;
//! [`super::swap`] runs a [`Plan`] over a `Comm`.

use std::ops::Range;

/// Factor P into rounds: 2s first (binary swap), then odd primes ascending.
pub fn factors(p: usize) -> Vec<usize> {
    let mut out = Vec::new();
    let mut n = p.max(1);
    let mut f = 2;
    while n > 1 {
        while n.is_multiple_of(f) {
            out.push(f);
            n /= f;
        }
        f += 1;
        if f * f > n && n > 1 {
            out.push(n);
            break;
        }
    }
    out
}

/// Band `d` of `k` of a row range.
pub fn band(r: &Range<usize>, k: usize, d: usize) -> Range<usize> {
    let len = r.end - r.start;
    r.start + len * d / k..r.start + len * (d + 1) / k
}

/// The radix-k schedule for P ranks over an image of `height` rows.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Rank at each visibility position (front first).
    pub order: Vec<usize>,
    pub factors: Vec<usize>,
    pub height: usize,
}

impl Plan {
    pub fn new(order: Vec<usize>, height: usize) -> Plan {
        let factors = factors(order.len());
        Plan { order, factors, height }
    }

    pub fn position_of(&self, rank: usize) -> usize {
        self.order.iter().position(|&r| r == rank).expect("rank in the order")
    }

    /// Mixed-radix digit `r` of position `p`.
    pub fn digit(&self, p: usize, r: usize) -> usize {
        let stride: usize = self.factors[..r].iter().product();
        (p / stride) % self.factors[r]
    }

    /// Positions of the group of position `p` in round `r`, by digit.
    pub fn group(&self, p: usize, r: usize) -> Vec<usize> {
        let stride: usize = self.factors[..r].iter().product();
        let base = p - self.digit(p, r) * stride;
        (0..self.factors[r]).map(|d| base + d * stride).collect()
    }

    /// Rows position `p` holds before round `r` (after `r` rounds).
    pub fn piece(&self, p: usize, r: usize) -> Range<usize> {
        let mut rows = 0..self.height;
        for i in 0..r {
            rows = band(&rows, self.factors[i], self.digit(p, i));
        }
        rows
    }

    /// Rows a rank owns at the end.
    pub fn final_rows(&self, rank: usize) -> Range<usize> {
        self.piece(self.position_of(rank), self.factors.len())
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    fn is_prime(n: usize) -> bool {
        n >= 2 && (2..n).take_while(|f| f * f <= n).all(|f| !n.is_multiple_of(f))
    }

    /// Orders of the ranks to try: front to back, back to front, and a
    /// shuffle (a stride through the ranks coprime with P).
    pub(in crate::composite) fn orders(p: usize) -> Vec<Vec<usize>> {
        let gcd = |mut a: usize, mut b: usize| {
            while b != 0 {
                (a, b) = (b, a % b);
            }
            a
        };
        let stride = (2..p).rev().find(|&s| gcd(s, p) == 1 && s <= p / 2 + 1).unwrap_or(1);
        let out: Vec<Vec<usize>> =
            vec![(0..p).collect(), (0..p).rev().collect(), (0..p).map(|i| (i * stride + 1) % p).collect()];
        for o in &out {
            let mut sorted: Vec<usize> = o.clone();
            sorted.sort();
            assert_eq!(sorted, (0..p).collect::<Vec<_>>(), "{o:?} is not an order of the ranks");
        }
        out
    }

    #[test]
    fn factors_are_primes_twos_first_with_product_p() {
        assert_eq!(factors(0), Vec::<usize>::new());
        assert_eq!(factors(1), Vec::<usize>::new());
        for p in 2..=200 {
            let f = factors(p);
            assert_eq!(f.iter().product::<usize>(), p, "P={p}");
            assert!(f.iter().all(|&k| is_prime(k)), "P={p}: {f:?}");
            assert!(f.windows(2).all(|w| w[0] <= w[1]), "P={p}: {f:?} not ascending (2s first)");
        }
        assert_eq!(factors(8), vec![2, 2, 2]);
        assert_eq!(factors(12), vec![2, 2, 3]);
        assert_eq!(factors(45), vec![3, 3, 5]);
        assert_eq!(factors(7), vec![7]);
    }

    #[test]
    fn bands_tile_a_range_in_order() {
        for (start, len) in [(0, 0), (0, 1), (3, 7), (10, 211), (5, 4)] {
            let r = start..start + len;
            for k in 1..=9 {
                let mut at = r.start;
                for d in 0..k {
                    let b = band(&r, k, d);
                    assert_eq!(b.start, at, "{r:?} k={k} d={d}");
                    assert!(b.end >= b.start);
                    // Bands differ in length by at most one row.
                    assert!(b.len() == len / k || b.len() == len.div_ceil(k), "{r:?} k={k} d={d}: {b:?}");
                    at = b.end;
                }
                assert_eq!(at, r.end, "{r:?} k={k}: the bands do not cover the range");
            }
        }
    }

    /// Every promise of the plan for one P, order and height.
    fn check(order: Vec<usize>, height: usize) {
        let p = order.len();
        let plan = Plan::new(order.clone(), height);
        assert_eq!(plan.factors, factors(p));
        for (q, &rank) in order.iter().enumerate() {
            assert_eq!(plan.position_of(rank), q);
        }
        let rounds = plan.factors.len();
        for r in 0..rounds {
            let mut seen = vec![0usize; p];
            for q in 0..p {
                let g = plan.group(q, r);
                let d = plan.digit(q, r);
                assert_eq!(g.len(), plan.factors[r]);
                assert_eq!(g[d], q, "P={p} round {r}: position {q} is its digit's member");
                for (e, &m) in g.iter().enumerate() {
                    // The members differ only in digit r, which is their index.
                    assert_eq!(plan.digit(m, r), e);
                    for o in (0..rounds).filter(|&o| o != r) {
                        assert_eq!(plan.digit(m, o), plan.digit(q, o), "P={p}: {m} and {q} differ in digit {o}");
                    }
                    assert_eq!(plan.group(m, r), g, "P={p} round {r}: groups are shared");
                    // They hold the same piece before the round.
                    assert_eq!(plan.piece(m, r), plan.piece(q, r), "P={p} round {r}");
                }
                if d == 0 {
                    for &m in &g {
                        seen[m] += 1;
                    }
                }
                // The round keeps band `d` of the piece.
                assert_eq!(plan.piece(q, r + 1), band(&plan.piece(q, r), g.len(), d));
            }
            assert!(seen.iter().all(|&s| s == 1), "P={p} round {r}: groups do not partition the positions");
        }
        // Every rank ends owning a disjoint band; the bands cover the image.
        let mut owner = vec![None; height];
        for &rank in &order {
            let rows = plan.final_rows(rank);
            assert!(rows.end <= height);
            assert_eq!(rows, plan.piece(plan.position_of(rank), rounds));
            for row in rows {
                assert_eq!(owner[row], None, "P={p} height {height}: row {row} owned twice");
                owner[row] = Some(rank);
            }
        }
        assert!(owner.iter().all(Option::is_some), "P={p} height {height}: a row has no owner");
        // 1/P of the rows each, rounded down or up (bands of bands round
        // as one division by P would).
        for &rank in &order {
            let n = plan.final_rows(rank).len();
            assert!(n == height / p || n == height.div_ceil(p), "P={p}: {n} of {height} rows");
        }
    }

    /// The plan simulated on symbolic images: every position starts with the
    /// sequence [its position] on every row and a round's blend concatenates
    /// the group's sequences in digit order, as "over" does front to back.
    /// Each row ends holding 0..P, the sequential front-to-back fold.
    fn simulate(order: Vec<usize>, height: usize) {
        let p = order.len();
        let plan = Plan::new(order, height);
        let mut rows: Vec<Vec<Vec<usize>>> = (0..p).map(|q| vec![vec![q]; height]).collect();
        for r in 0..plan.factors.len() {
            let mut next = rows.clone();
            for (q, out) in next.iter_mut().enumerate() {
                for row in plan.piece(q, r + 1) {
                    out[row] = plan.group(q, r).iter().flat_map(|&m| rows[m][row].clone()).collect();
                }
            }
            rows = next;
        }
        let fold: Vec<usize> = (0..p).collect();
        for (q, rows) in rows.iter().enumerate() {
            for row in plan.piece(q, plan.factors.len()) {
                assert_eq!(rows[row], fold, "P={p}: row {row} blended out of order");
            }
        }
    }

    #[test]
    fn plans_for_one_to_nine_ranks_keep_their_promises() {
        for p in 1..=9 {
            for order in orders(p) {
                for height in [0, 1, p.saturating_sub(1), p, 7, 64, 211] {
                    check(order.clone(), height);
                    simulate(order.clone(), height);
                }
            }
        }
        for p in [12, 16, 30, 64] {
            check((0..p).rev().collect(), 1013);
            simulate((0..p).rev().collect(), 97);
        }
    }
}
