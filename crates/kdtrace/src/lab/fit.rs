//! Least squares for `kdtrace calibrate`: time against per-ray counts, unconstrained
//! ([`least_squares`]) or with every coefficient kept non-negative ([`nnls`], Lawson & Hanson
//! 1974, chapter 23), with the standard errors and the conditioning that say how far the
//! coefficients can be trusted.
//!
//! Both solve by Householder QR on columns scaled to unit norm, not by the normal equations:
//! counts that move together make the system ill-conditioned, and the normal equations would
//! square that.

/// The fit of `y ≈ Σ coef[j] · x[j]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    /// The coefficients, one per column.
    pub coef: Vec<f64>,
    /// Standard error of each coefficient, from the residual variance; `NaN` for a coefficient
    /// that [`nnls`] held at zero (it has no error of its own: the bound decided it).
    pub se: Vec<f64>,
    /// Root mean square of the residuals.
    pub rms: f64,
    /// Coefficient of determination (1 = the counts explain every difference in time).
    pub r2: f64,
    /// Condition number of the regressors (columns scaled to unit norm, all of them): near 1
    /// when they vary independently; in the thousands when some combination of them hardly
    /// varies, so that the data cannot tell those coefficients apart.
    pub cond: f64,
}

/// Fits `ys` by the columns of `xs` (one row per sample) in the least-squares sense. `None`
/// when there are fewer samples than columns, a column is all zero, or the columns are
/// linearly dependent.
pub fn least_squares(xs: &[Vec<f64>], ys: &[f64]) -> Option<Fit> {
    let k = check(xs, ys)?;
    let cols: Vec<usize> = (0..k).collect();
    let coef = solve(xs, ys, &cols)?;
    Some(finish(xs, ys, coef, &cols))
}

/// Fits `ys` by the columns of `xs` with every coefficient `≥ 0` (Lawson & Hanson's active-set
/// method): the least-squares fit among non-negative coefficients. `None` as for
/// [`least_squares`].
pub fn nnls(xs: &[Vec<f64>], ys: &[f64]) -> Option<Fit> {
    let k = check(xs, ys)?;
    let scale = col_norms(xs, k);
    // Work on unit-norm columns, so that one tolerance fits counts of every magnitude.
    let z: Vec<Vec<f64>> = xs
        .iter()
        .map(|r| r.iter().zip(&scale).map(|(x, s)| x / s).collect())
        .collect();
    let tol = 1e-10 * ys.iter().map(|y| y * y).sum::<f64>().sqrt().max(1e-300);
    let mut x = vec![0.0; k];
    let mut passive = vec![false; k];
    for _ in 0..3 * k + 3 {
        // The gradient of −½‖y − Zx‖²: where it is positive, raising that coefficient helps.
        let w = gradient(&z, ys, &x);
        let Some(t) = (0..k)
            .filter(|&j| !passive[j] && w[j] > tol)
            .max_by(|&i, &j| w[i].total_cmp(&w[j]))
        else {
            break;
        };
        passive[t] = true;
        loop {
            let cols: Vec<usize> = (0..k).filter(|&j| passive[j]).collect();
            let s_p = solve(&z, ys, &cols)?;
            let mut s = vec![0.0; k];
            for (&j, v) in cols.iter().zip(&s_p) {
                s[j] = *v;
            }
            if cols.iter().all(|&j| s[j] > 0.0) {
                x = s;
                break;
            }
            // Step from x towards s as far as keeps every coefficient ≥ 0, and drop the ones
            // that reach zero.
            let (alpha, first) = cols
                .iter()
                .filter(|&&j| s[j] <= 0.0)
                .map(|&j| (x[j] / (x[j] - s[j]), j))
                .min_by(|a, b| a.0.total_cmp(&b.0))?;
            let eps = 1e-12 * x.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
            for j in 0..k {
                x[j] += alpha * (s[j] - x[j]);
                // The one that set the step reaches zero exactly, whatever the rounding, so
                // every pass of this loop frees at least one coefficient and it ends.
                if passive[j] && (j == first || x[j] <= eps) {
                    passive[j] = false;
                    x[j] = 0.0;
                }
            }
        }
    }
    let cols: Vec<usize> = (0..k).filter(|&j| passive[j]).collect();
    let coef: Vec<f64> = x.iter().zip(&scale).map(|(c, s)| c / s).collect();
    Some(finish(xs, ys, coef, &cols))
}

/// The number of columns, if the shapes allow a fit.
fn check(xs: &[Vec<f64>], ys: &[f64]) -> Option<usize> {
    let k = xs.first()?.len();
    if k == 0 || xs.len() < k || xs.len() != ys.len() || xs.iter().any(|r| r.len() != k) {
        return None;
    }
    if col_norms(xs, k).contains(&0.0) {
        return None;
    }
    Some(k)
}

fn col_norms(xs: &[Vec<f64>], k: usize) -> Vec<f64> {
    (0..k)
        .map(|j| xs.iter().map(|r| r[j] * r[j]).sum::<f64>().sqrt())
        .collect()
}

fn gradient(z: &[Vec<f64>], ys: &[f64], x: &[f64]) -> Vec<f64> {
    let mut w = vec![0.0; x.len()];
    for (r, &y) in z.iter().zip(ys) {
        let res = y - r.iter().zip(x).map(|(a, b)| a * b).sum::<f64>();
        for (wj, a) in w.iter_mut().zip(r) {
            *wj += a * res;
        }
    }
    w
}

/// The Householder QR of the scaled columns `cols` of `xs`, with `ys` carried along: the
/// triangular factor `r` (row-major, `m × m`), `Qᵀy`'s first `m` entries, and the column
/// scales. `None` when a column is (numerically) a combination of the others.
struct Qr {
    r: Vec<Vec<f64>>,
    qty: Vec<f64>,
    scale: Vec<f64>,
}

// Householder reflections read and write two indices of one column at a time, which index
// loops say most plainly.
#[allow(clippy::needless_range_loop)]
fn qr(xs: &[Vec<f64>], ys: &[f64], cols: &[usize]) -> Option<Qr> {
    let m = cols.len();
    let scale: Vec<f64> = cols
        .iter()
        .map(|&j| xs.iter().map(|r| r[j] * r[j]).sum::<f64>().sqrt())
        .collect();
    // Column-major copy: a reflection works down one column at a time.
    let mut a: Vec<Vec<f64>> = cols
        .iter()
        .zip(&scale)
        .map(|(&j, s)| xs.iter().map(|r| r[j] / s).collect())
        .collect();
    let mut y = ys.to_vec();
    for c in 0..m {
        let norm = a[c][c..].iter().map(|v| v * v).sum::<f64>().sqrt();
        // Unit columns: a pivot this small means the column lies in the others' span.
        if norm < 1e-10 {
            return None;
        }
        let alpha = if a[c][c] > 0.0 { -norm } else { norm };
        let mut v: Vec<f64> = a[c][c..].to_vec();
        v[0] -= alpha;
        let vv = v.iter().map(|x| x * x).sum::<f64>();
        if vv > 0.0 {
            let reflect = |col: &mut [f64]| {
                let d = v.iter().zip(&col[c..]).map(|(p, q)| p * q).sum::<f64>() * 2.0 / vv;
                for (x, p) in col[c..].iter_mut().zip(&v) {
                    *x -= d * p;
                }
            };
            for j in c..m {
                reflect(&mut a[j]);
            }
            reflect(&mut y);
        }
    }
    let r = (0..m)
        .map(|i| (0..m).map(|j| if j >= i { a[j][i] } else { 0.0 }).collect())
        .collect();
    Some(Qr {
        r,
        qty: y[..m].to_vec(),
        scale,
    })
}

/// Solves the upper-triangular `r · x = b`.
fn back_substitute(r: &[Vec<f64>], b: &[f64]) -> Vec<f64> {
    let m = b.len();
    let mut x = vec![0.0; m];
    for i in (0..m).rev() {
        let s: f64 = (i + 1..m).map(|j| r[i][j] * x[j]).sum();
        x[i] = (b[i] - s) / r[i][i];
    }
    x
}

/// The least-squares coefficients of the columns `cols` (unscaled), in `cols`' order.
fn solve(xs: &[Vec<f64>], ys: &[f64], cols: &[usize]) -> Option<Vec<f64>> {
    let q = qr(xs, ys, cols)?;
    let beta = back_substitute(&q.r, &q.qty);
    Some(beta.iter().zip(&q.scale).map(|(b, s)| b / s).collect())
}

/// Residuals, R², and the standard errors of the free coefficients `cols`.
fn finish(xs: &[Vec<f64>], ys: &[f64], coef: Vec<f64>, cols: &[usize]) -> Fit {
    let n = ys.len();
    let mean = ys.iter().sum::<f64>() / n as f64;
    let (mut ss_res, mut ss_tot) = (0.0, 0.0);
    for (r, &y) in xs.iter().zip(ys) {
        let f: f64 = r.iter().zip(&coef).map(|(x, c)| x * c).sum();
        ss_res += (y - f) * (y - f);
        ss_tot += (y - mean) * (y - mean);
    }
    let mut se = vec![f64::NAN; coef.len()];
    if let Some(q) = qr(xs, ys, cols) {
        // cov(β) = σ² (RᵀR)⁻¹ = σ² R⁻¹ R⁻ᵀ: the variance of β_i is σ² times row i of R⁻¹
        // squared and summed.
        let dof = n.saturating_sub(cols.len()).max(1);
        let sigma2 = ss_res / dof as f64;
        let m = cols.len();
        let inv_cols: Vec<Vec<f64>> = (0..m)
            .map(|j| {
                let e: Vec<f64> = (0..m).map(|i| if i == j { 1.0 } else { 0.0 }).collect();
                back_substitute(&q.r, &e)
            })
            .collect();
        for (i, &j) in cols.iter().enumerate() {
            let row_sq: f64 = inv_cols.iter().map(|c| c[i] * c[i]).sum();
            se[j] = (sigma2 * row_sq).sqrt() / q.scale[i];
        }
    }
    let k = xs.first().map_or(0, Vec::len);
    Fit {
        coef,
        se,
        rms: (ss_res / n as f64).sqrt(),
        r2: if ss_tot > 0.0 {
            1.0 - ss_res / ss_tot
        } else {
            1.0
        },
        cond: condition(xs, k),
    }
}

/// The 2-norm condition number of the unit-scaled columns: the square root of the ratio of
/// the extreme eigenvalues of their Gram matrix, found by cyclic Jacobi rotations (exact
/// enough for the handful of columns a fit has). Infinite for dependent columns.
// Jacobi rotations update rows and columns p and q together, which index loops say most plainly.
#[allow(clippy::needless_range_loop)]
fn condition(xs: &[Vec<f64>], k: usize) -> f64 {
    if k == 0 {
        return f64::NAN;
    }
    let scale = col_norms(xs, k);
    let mut g = vec![vec![0.0; k]; k];
    for r in xs {
        for i in 0..k {
            for j in 0..k {
                g[i][j] += r[i] / scale[i] * r[j] / scale[j];
            }
        }
    }
    for _ in 0..100 {
        let off: f64 = (0..k)
            .flat_map(|i| (0..k).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| g[i][j] * g[i][j])
            .sum();
        if off < 1e-30 {
            break;
        }
        for p in 0..k {
            for q in p + 1..k {
                if g[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (g[q][q] - g[p][p]) / (2.0 * g[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for i in 0..k {
                    let (gp, gq) = (g[i][p], g[i][q]);
                    g[i][p] = c * gp - s * gq;
                    g[i][q] = s * gp + c * gq;
                }
                for i in 0..k {
                    let (gp, gq) = (g[p][i], g[q][i]);
                    g[p][i] = c * gp - s * gq;
                    g[q][i] = s * gp + c * gq;
                }
            }
        }
    }
    let eig: Vec<f64> = (0..k).map(|i| g[i][i]).collect();
    let hi = eig.iter().copied().fold(f64::MIN, f64::max);
    let lo = eig.iter().copied().fold(f64::MAX, f64::min);
    if lo <= hi * 1e-16 {
        f64::INFINITY
    } else {
        (hi / lo).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts that vary independently: a constant, and three columns of unrelated cycles.
    fn samples(n: usize) -> Vec<Vec<f64>> {
        (0..n)
            .map(|i| {
                vec![
                    64.0,
                    (i * 37 % 101) as f64 * 9.0 + 400.0,
                    (i * 11 % 23) as f64 * 3.0 + 50.0,
                    (i * 53 % 89) as f64 * 20.0 + 100.0,
                ]
            })
            .collect()
    }

    fn predict(x: &[Vec<f64>], c: &[f64]) -> Vec<f64> {
        x.iter()
            .map(|r| r.iter().zip(c).map(|(a, b)| a * b).sum())
            .collect()
    }

    #[test]
    fn both_recover_an_exact_law_with_zero_error() {
        let xs = samples(200);
        let truth = [5.0, 2.5, 7.0, 0.75];
        let ys = predict(&xs, &truth);
        for f in [least_squares(&xs, &ys).unwrap(), nnls(&xs, &ys).unwrap()] {
            for ((c, want), se) in f.coef.iter().zip(truth).zip(&f.se) {
                assert!((c - want).abs() < 1e-9 * want, "{:?}", f.coef);
                assert!(*se < 1e-9, "exact data, yet an error: {:?}", f.se);
            }
            assert!(f.rms < 1e-8 && (f.r2 - 1.0).abs() < 1e-12, "{f:?}");
            assert!(f.cond.is_finite() && f.cond > 1.0 && f.cond < 1e3, "{f:?}");
        }
    }

    #[test]
    fn nnls_keeps_every_coefficient_non_negative_and_is_optimal() {
        let xs = samples(150);
        // A law with a negative term: the unconstrained fit finds it, NNLS may not use it.
        let ys = predict(&xs, &[5.0, 2.5, -4.0, 0.75]);
        let free = least_squares(&xs, &ys).unwrap();
        assert!(free.coef[2] < -3.99, "{:?}", free.coef);
        let f = nnls(&xs, &ys).unwrap();
        assert!(f.coef.iter().all(|&c| c >= 0.0), "{:?}", f.coef);
        assert_eq!(f.coef[2], 0.0, "{:?}", f.coef);
        assert!(f.se[2].is_nan(), "a coefficient at its bound has no error");
        // Optimal among non-negative coefficients (Karush–Kuhn–Tucker): the free ones are the
        // unconstrained fit of their columns alone, and raising any held at zero would not
        // lower the error.
        let free_cols: Vec<usize> = (0..4).filter(|&j| f.coef[j] > 0.0).collect();
        let sub_xs: Vec<Vec<f64>> = xs
            .iter()
            .map(|r| free_cols.iter().map(|&j| r[j]).collect())
            .collect();
        let sub = least_squares(&sub_xs, &ys).unwrap();
        for (&j, b) in free_cols.iter().zip(&sub.coef) {
            assert!(
                (f.coef[j] - b).abs() < 1e-9 * b.abs().max(1.0),
                "{f:?} {sub:?}"
            );
        }
        let res: Vec<f64> = ys
            .iter()
            .zip(predict(&xs, &f.coef))
            .map(|(y, p)| y - p)
            .collect();
        for j in (0..4).filter(|&j| f.coef[j] == 0.0) {
            let grad: f64 = xs.iter().zip(&res).map(|(r, e)| r[j] * e).sum();
            let norm: f64 = xs.iter().map(|r| r[j] * r[j]).sum::<f64>().sqrt();
            assert!(grad / norm <= 1e-6, "column {j} at zero would help: {grad}");
        }
        assert!(f.r2 < 1.0 && f.rms > 0.0);
    }

    #[test]
    fn nnls_meets_the_optimality_conditions_on_random_problems() {
        let mut rng = kdtrace_core::splitmix::SplitMix64::new(74);
        let mut u = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        for _ in 0..200 {
            let xs: Vec<Vec<f64>> = (0..30)
                .map(|_| (0..5).map(|_| 1.0 + 100.0 * u()).collect())
                .collect();
            let truth: Vec<f64> = (0..5).map(|_| 2.0 * u() - 1.0).collect();
            let ys: Vec<f64> = predict(&xs, &truth).iter().map(|y| y + u()).collect();
            let f = nnls(&xs, &ys).unwrap();
            let res: Vec<f64> = ys
                .iter()
                .zip(predict(&xs, &f.coef))
                .map(|(y, p)| y - p)
                .collect();
            for j in 0..5 {
                assert!(f.coef[j] >= 0.0, "{:?}", f.coef);
                let norm: f64 = xs.iter().map(|r| r[j] * r[j]).sum::<f64>().sqrt();
                let g = xs.iter().zip(&res).map(|(r, e)| r[j] * e).sum::<f64>() / norm;
                // Zero gradient where free, and none pointing up where held at zero.
                if f.coef[j] > 0.0 {
                    assert!(g.abs() < 1e-6, "{j}: {g} {:?}", f.coef);
                } else {
                    assert!(g < 1e-6, "{j}: {g} {:?}", f.coef);
                }
            }
        }
    }

    #[test]
    fn noise_gives_errors_that_cover_the_truth_and_collinearity_shows() {
        let xs = samples(400);
        let truth = [5.0, 2.5, 7.0, 0.75];
        // Deterministic noise of ±50 around the law.
        let ys: Vec<f64> = predict(&xs, &truth)
            .iter()
            .enumerate()
            .map(|(i, y)| y + ((i * 7919 % 101) as f64 - 50.0))
            .collect();
        let f = nnls(&xs, &ys).unwrap();
        for ((c, want), se) in f.coef.iter().zip(truth).zip(&f.se) {
            assert!(
                *se > 0.0 && (c - want).abs() < 5.0 * se,
                "{:?} ± {:?}",
                f.coef,
                f.se
            );
        }
        // A column almost twice another: the fit still runs, the condition number says why
        // its coefficients are loose.
        let near: Vec<Vec<f64>> = xs
            .iter()
            .enumerate()
            .map(|(i, r)| vec![r[0], r[1], 2.0 * r[1] + (i % 3) as f64 * 0.01])
            .collect();
        let ys2 = predict(&near, &[1.0, 1.0, 1.0]);
        let g = least_squares(&near, &ys2).unwrap();
        assert!(g.cond > 1e4, "{}", g.cond);
        let dependent: Vec<Vec<f64>> = (0..5).map(|i| vec![i as f64, 2.0 * i as f64]).collect();
        let y5 = [0.0, 1.0, 2.0, 3.0, 4.0];
        assert!(least_squares(&dependent, &y5).is_none());
        assert!(
            least_squares(&[vec![1.0, 2.0]], &[1.0]).is_none(),
            "too few samples"
        );
    }
}
