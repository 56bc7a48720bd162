//! Weighted linear least squares, as the cost model is fitted: the plain
//! fit (modified Gram-Schmidt), the fit with non-negative coefficients, and
//! the one-coefficient proportional fit in relative terms.

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Weighted least squares: the `c` minimising sum_i w_i^2 (X_i c - y_i)^2
/// (columns scaled to unit norm, modified Gram-Schmidt with
/// re-orthogonalisation); `None` when the columns are (nearly) dependent or
/// there are fewer rows than columns.
pub fn least_squares(x: &[Vec<f64>], y: &[f64], w: &[f64]) -> Option<Vec<f64>> {
    let m = y.len();
    let n = x.first()?.len();
    if m < n || n == 0 {
        return None;
    }
    let mut q: Vec<Vec<f64>> = (0..n).map(|j| (0..m).map(|i| w[i] * x[i][j]).collect()).collect();
    let mut b: Vec<f64> = (0..m).map(|i| w[i] * y[i]).collect();
    let scale: Vec<f64> = q.iter().map(|c| dot(c, c).sqrt()).collect();
    if scale.iter().any(|&s| !(s > 0.0 && s.is_finite())) {
        return None;
    }
    for (c, s) in q.iter_mut().zip(&scale) {
        c.iter_mut().for_each(|v| *v /= s);
    }
    let mut r = vec![vec![0.0; n]; n];
    for j in 0..n {
        for _ in 0..2 {
            for k in 0..j {
                let d = dot(&q[k], &q[j]);
                r[k][j] += d;
                let qk = q[k].clone();
                q[j].iter_mut().zip(&qk).for_each(|(v, u)| *v -= d * u);
            }
        }
        let nj = dot(&q[j], &q[j]).sqrt();
        if nj < 1e-9 {
            return None;
        }
        r[j][j] = nj;
        q[j].iter_mut().for_each(|v| *v /= nj);
    }
    let mut qb = vec![0.0; n];
    for j in 0..n {
        let d = dot(&q[j], &b);
        qb[j] = d;
        b.iter_mut().zip(&q[j]).for_each(|(v, u)| *v -= d * u);
    }
    let mut c = vec![0.0; n];
    for j in (0..n).rev() {
        let s: f64 = ((j + 1)..n).map(|k| r[j][k] * c[k]).sum();
        c[j] = (qb[j] - s) / r[j][j];
    }
    Some(c.iter().zip(&scale).map(|(v, s)| v / s).collect())
}

/// [`least_squares`] with non-negative coefficients: a column whose
/// coefficient comes out negative is fixed at 0 and the rest refitted.
/// `None` when the columns left are dependent.
pub(super) fn least_squares_nonneg(x: &[Vec<f64>], y: &[f64], w: &[f64]) -> Option<Vec<f64>> {
    let n = x.first()?.len();
    let mut active: Vec<usize> = (0..n).collect();
    loop {
        if active.is_empty() {
            return Some(vec![0.0; n]);
        }
        let xa: Vec<Vec<f64>> = x.iter().map(|row| active.iter().map(|&j| row[j]).collect()).collect();
        let c = least_squares(&xa, y, w)?;
        match c.iter().enumerate().filter(|(_, v)| **v < 0.0).min_by(|a, b| a.1.total_cmp(b.1)) {
            Some((k, _)) => {
                active.remove(k);
            }
            None => {
                let mut full = vec![0.0; n];
                for (k, &j) in active.iter().enumerate() {
                    full[j] = c[k];
                }
                return Some(full);
            }
        }
    }
}

/// Relative weights: 1/y (each run's error counts as a fraction of itself).
pub(super) fn rel_weights(y: &[f64]) -> Vec<f64> {
    y.iter().map(|&v| 1.0 / v.max(1e-12)).collect()
}

/// The one-coefficient fit y = c x in relative terms.
pub(super) fn fit_proportional(x: &[f64], y: &[f64]) -> Option<f64> {
    let rows: Vec<Vec<f64>> = x.iter().map(|&v| vec![v]).collect();
    least_squares(&rows, y, &rel_weights(y)).map(|c| c[0])
}
