//! Least squares for `kdtrace calibrate`: time against per-ray counts, solved by the normal
//! equations (three unknowns at most, well scaled after normalising the columns).

/// The fit of `y ≈ Σ coef[j] · x[j]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    /// The coefficients, one per column.
    pub coef: Vec<f64>,
    /// Root mean square of the residuals.
    pub rms: f64,
    /// Coefficient of determination (1 = the counts explain every difference in time).
    pub r2: f64,
}

/// Fits `ys` by the columns of `xs` (one row per sample) in the least-squares sense. `None`
/// when there are fewer samples than columns or the columns are linearly dependent.
// The elimination reads two rows of the matrix at once, which index loops say most plainly.
#[allow(clippy::needless_range_loop)]
pub fn least_squares(xs: &[Vec<f64>], ys: &[f64]) -> Option<Fit> {
    let k = xs.first()?.len();
    if xs.len() < k || xs.len() != ys.len() || k == 0 {
        return None;
    }
    // Columns scaled to unit norm, so that counts in the thousands and a constant column of
    // ones give a well-conditioned system.
    let scale: Vec<f64> = (0..k)
        .map(|j| xs.iter().map(|r| r[j] * r[j]).sum::<f64>().sqrt())
        .collect();
    if scale.contains(&0.0) {
        return None;
    }
    // The normal equations, augmented with the right-hand side in column k.
    let mut a = vec![vec![0.0; k + 1]; k];
    for (r, &y) in xs.iter().zip(ys) {
        let z: Vec<f64> = r.iter().zip(&scale).map(|(x, s)| x / s).collect();
        for (row, &zi) in a.iter_mut().zip(&z) {
            for (cell, &zj) in row.iter_mut().zip(&z) {
                *cell += zi * zj;
            }
            row[k] += zi * y;
        }
    }
    // Gaussian elimination with partial pivoting.
    for c in 0..k {
        let p = (c..k).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-12 {
            return None;
        }
        a.swap(c, p);
        for r in 0..k {
            if r != c {
                let f = a[r][c] / a[c][c];
                for j in c..=k {
                    a[r][j] -= f * a[c][j];
                }
            }
        }
    }
    let coef: Vec<f64> = (0..k).map(|i| a[i][k] / a[i][i] / scale[i]).collect();
    let mean = ys.iter().sum::<f64>() / ys.len() as f64;
    let (mut ss_res, mut ss_tot) = (0.0, 0.0);
    for (r, &y) in xs.iter().zip(ys) {
        let f: f64 = r.iter().zip(&coef).map(|(x, c)| x * c).sum();
        ss_res += (y - f) * (y - f);
        ss_tot += (y - mean) * (y - mean);
    }
    Some(Fit {
        coef,
        rms: (ss_res / ys.len() as f64).sqrt(),
        r2: if ss_tot > 0.0 {
            1.0 - ss_res / ss_tot
        } else {
            1.0
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_an_exact_linear_law() {
        let xs: Vec<Vec<f64>> = (0..20)
            .map(|i| vec![1.0, i as f64 * 3.0, ((i * 7) % 11) as f64 * 100.0])
            .collect();
        let ys: Vec<f64> = xs.iter().map(|r| 5.0 + 2.0 * r[1] + 0.5 * r[2]).collect();
        let f = least_squares(&xs, &ys).unwrap();
        for (c, want) in f.coef.iter().zip([5.0, 2.0, 0.5]) {
            assert!((c - want).abs() < 1e-9, "{:?}", f.coef);
        }
        assert!(f.rms < 1e-9 && (f.r2 - 1.0).abs() < 1e-12);
        let dependent: Vec<Vec<f64>> = (0..5).map(|i| vec![i as f64, 2.0 * i as f64]).collect();
        assert!(least_squares(&dependent, &[0.0, 1.0, 2.0, 3.0, 4.0]).is_none());
    }
}
