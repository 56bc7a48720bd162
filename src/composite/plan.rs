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
        while n % f == 0 {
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
