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

#[cfg(test)]
mod tests {
    use super::*;

    fn close(got: &[f64], want: &[f64], tol: f64) {
        assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() <= tol * w.abs().max(1.0), "{got:?} vs {want:?}");
        }
    }

    #[test]
    fn exact_points_on_a_line_give_its_coefficients() {
        // y = 3 + 2 x, unit and uneven weights alike.
        let xs = [0.5, 1.0, 2.0, 7.0, 11.0];
        let x: Vec<Vec<f64>> = xs.iter().map(|&v| vec![1.0, v]).collect();
        let y: Vec<f64> = xs.iter().map(|&v| 3.0 + 2.0 * v).collect();
        close(&least_squares(&x, &y, &[1.0; 5]).unwrap(), &[3.0, 2.0], 1e-12);
        close(&least_squares(&x, &y, &rel_weights(&y)).unwrap(), &[3.0, 2.0], 1e-12);
    }

    #[test]
    fn exact_data_of_the_composite_model_gives_its_constants() {
        // The composite's three columns (rounds, swap bytes, gather bytes)
        // over columns of very different scales, as Model::calibrate fits them.
        let (alpha, beta, gamma) = (2e-3, 1.5e-9, 4e-9);
        let runs = [(2, 1 << 18, 1), (4, 1 << 20, 1), (8, 1 << 24, 4), (16, 1 << 22, 1), (4, 1 << 24, 4)];
        let rows: Vec<Vec<f64>> = runs
            .iter()
            .map(|&(p, n, tiles)| {
                let (p, n) = (p as f64, n as f64);
                let swap = 24.0 * n * (1.0 - 1.0 / p);
                vec![p.log2() * tiles as f64, swap, if tiles > 1 { 0.0 } else { swap }]
            })
            .collect();
        let y: Vec<f64> = rows.iter().map(|r| alpha * r[0] + beta * r[1] + gamma * r[2]).collect();
        close(&least_squares(&rows, &y, &rel_weights(&y)).unwrap(), &[alpha, beta, gamma], 1e-9);
        close(&least_squares_nonneg(&rows, &y, &rel_weights(&y)).unwrap(), &[alpha, beta, gamma], 1e-9);
    }

    #[test]
    fn inconsistent_data_gives_the_least_squares_answer() {
        // (0, 0), (1, 1), (2, 1): the line 1/6 + x/2 (worked by hand).
        let x = vec![vec![1.0, 0.0], vec![1.0, 1.0], vec![1.0, 2.0]];
        close(&least_squares(&x, &[0.0, 1.0, 1.0], &[1.0; 3]).unwrap(), &[1.0 / 6.0, 0.5], 1e-12);
        // A constant with weights 1 and 2 on 1 and 3: the weights count
        // squared, (1 + 4 x 3) / (1 + 4) = 2.6.
        let c = vec![vec![1.0], vec![1.0]];
        close(&least_squares(&c, &[1.0, 3.0], &[1.0, 2.0]).unwrap(), &[2.6], 1e-12);
    }

    #[test]
    fn dependent_columns_or_too_few_rows_give_none() {
        let dep = vec![vec![1.0, 2.0], vec![2.0, 4.0], vec![3.0, 6.0]];
        assert!(least_squares(&dep, &[1.0, 2.0, 3.0], &[1.0; 3]).is_none());
        let short = vec![vec![1.0, 2.0, 3.0], vec![1.0, 0.0, 1.0]];
        assert!(least_squares(&short, &[1.0, 2.0], &[1.0; 2]).is_none());
        let zero = vec![vec![1.0, 0.0], vec![2.0, 0.0], vec![3.0, 0.0]];
        assert!(least_squares(&zero, &[1.0, 2.0, 3.0], &[1.0; 3]).is_none());
        assert!(least_squares(&[], &[], &[]).is_none());
    }

    #[test]
    fn a_negative_coefficient_is_fixed_at_zero_and_the_rest_refitted() {
        // y = 2 x - 1 at x = 1, 2, 3: unconstrained (-1, 2); with the
        // intercept at 0, y = c x with c = sum x y / sum x^2 = 22 / 14.
        let x: Vec<Vec<f64>> = [1.0, 2.0, 3.0].iter().map(|&v| vec![1.0, v]).collect();
        let y = [1.0, 3.0, 5.0];
        close(&least_squares(&x, &y, &[1.0; 3]).unwrap(), &[-1.0, 2.0], 1e-12);
        close(&least_squares_nonneg(&x, &y, &[1.0; 3]).unwrap(), &[0.0, 22.0 / 14.0], 1e-12);
        // Every coefficient negative: all fixed at 0.
        let neg: Vec<Vec<f64>> = [1.0, 2.0, 3.0].iter().map(|&v| vec![v]).collect();
        close(&least_squares_nonneg(&neg, &[-1.0, -2.0, -3.0], &[1.0; 3]).unwrap(), &[0.0], 0.0);
    }

    #[test]
    fn the_proportional_fit_is_relative() {
        close(&[fit_proportional(&[1.0, 10.0, 1000.0], &[0.5, 5.0, 500.0]).unwrap()], &[0.5], 1e-12);
        // Relative errors: y = 1.1 x at x = 1 and 0.9 x at x = 100 weigh
        // alike. With r = x / y, sum (c r - 1)^2 is least at sum r / sum r^2
        // (0.980...; an absolute fit gives about 0.9).
        let c = fit_proportional(&[1.0, 100.0], &[1.1, 90.0]).unwrap();
        let r = [1.0 / 1.1, 1.0 / 0.9];
        close(&[c], &[(r[0] + r[1]) / (r[0] * r[0] + r[1] * r[1])], 1e-12);
    }
}
