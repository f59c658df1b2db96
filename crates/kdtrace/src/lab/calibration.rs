//! The model `kdtrace calibrate` fits, and how stable its answer is.
//!
//! One row per probe tree: the mean traversal steps, leaves visited and triangle tests of a
//! ray through it, and the nanoseconds a ray took. The SAH has to rank whole trees, so the fit
//! is of per-tree means, `ns = a + b·steps + l·leaves + c·tests`, not of batches of rays inside
//! one tree: within a tree the counts move together and the per-batch noise (a preemption, a
//! cache line) is far larger than what tells the terms apart, which made the fitted traversal
//! cost move between runs by more than its standard errors said.
//!
//! With few rows the standard errors are a weak guide, so [`bootstrap`] refits on probe trees
//! drawn with replacement and reports the spread of the traversal cost that follows.

use super::fit::{Fit, nnls};
use kdtrace_core::splitmix::SplitMix64;

/// The fitted terms, in column order.
pub const TERMS: [&str; 4] = ["ray", "step", "leaf", "test"];

/// What the rays did in one probe tree, per ray, and their time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TreeRow {
    /// Mean inner nodes visited.
    pub steps: f64,
    /// Mean leaves visited.
    pub leaves: f64,
    /// Mean triangle tests.
    pub tests: f64,
    /// Nanoseconds per ray.
    pub ns: f64,
}

impl TreeRow {
    /// The regressors, in [`TERMS`] order.
    pub fn terms(&self) -> [f64; 4] {
        [1.0, self.steps, self.leaves, self.tests]
    }

    /// The time per ray `coef` predicts for this tree.
    pub fn predict(&self, coef: &[f64]) -> f64 {
        self.terms().iter().zip(coef).map(|(x, c)| x * c).sum()
    }
}

/// Fits `ns = a + b·steps + l·leaves + c·tests` with every cost non-negative, each tree
/// weighted by the inverse of its time so that the fit minimises relative errors: a deep tree
/// and a shallow one count alike, and the SAH must rank both. The fit's `rms` is therefore a
/// fraction of a tree's time. `None` when the rows cannot tell the terms apart.
pub fn fit_trees(rows: &[TreeRow]) -> Option<Fit> {
    // A time of 0 (or NaN) cannot weight a row.
    if !rows.iter().all(|r| r.ns > 0.0) {
        return None;
    }
    let xs: Vec<Vec<f64>> = rows
        .iter()
        .map(|r| r.terms().iter().map(|x| x / r.ns).collect())
        .collect();
    let ys = vec![1.0; rows.len()];
    nnls(&xs, &ys)
}

/// The SAH traversal cost the fitted costs `coef` ([`TERMS`] order) give, in the builders'
/// unit where a triangle test costs `intersection`: `intersection · (b + f·l) / c`, where `f`
/// is the leaf visits a traversal step adds (the per-leaf cost is paid once per leaf a split
/// adds, so it acts as traversal cost). `None` when a test or the traversal comes out free.
pub fn traversal_cost(coef: &[f64], f: f64, intersection: f64) -> Option<f64> {
    let (step, leaf, test) = (coef[1], coef[2], coef[3]);
    let per_step = step + f * leaf;
    (test > 0.0 && per_step > 0.0).then(|| intersection * per_step / test)
}

/// The spread of the fitted traversal cost over refits on resampled probe trees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stability {
    /// Median over the resamples that gave a cost.
    pub median: f64,
    /// 10th percentile.
    pub lo: f64,
    /// 90th percentile.
    pub hi: f64,
    /// Resamples that gave a cost.
    pub fitted: usize,
    /// Resamples that did not (too few distinct trees, or a test or the traversal free).
    pub failed: usize,
}

/// Refits on `n` sets of probe trees drawn with replacement from `rows` (seeded, so a run
/// repeats) and returns the spread of the traversal cost ([`traversal_cost`] with `f` and
/// `intersection`). `None` when no resample gave a cost.
pub fn bootstrap(
    rows: &[TreeRow],
    f: f64,
    intersection: f64,
    n: usize,
    seed: u64,
) -> Option<Stability> {
    let mut rng = SplitMix64::new(seed);
    let mut costs = Vec::with_capacity(n);
    for _ in 0..n {
        let sample: Vec<TreeRow> = (0..rows.len())
            .map(|_| rows[(rng.next_u64() % rows.len() as u64) as usize])
            .collect();
        if let Some(t) =
            fit_trees(&sample).and_then(|fit| traversal_cost(&fit.coef, f, intersection))
        {
            costs.push(t);
        }
    }
    if costs.is_empty() {
        return None;
    }
    costs.sort_by(f64::total_cmp);
    let at = |q: f64| costs[((costs.len() - 1) as f64 * q).round() as usize];
    Some(Stability {
        median: at(0.5),
        lo: at(0.1),
        hi: at(0.9),
        fitted: costs.len(),
        failed: n - costs.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Probe trees whose counts vary independently, timed by a known law with a deterministic
    /// relative error of up to `noise`.
    fn rows(coef: [f64; 4], noise: f64) -> Vec<TreeRow> {
        (0..14)
            .map(|i| {
                let mut r = TreeRow {
                    steps: 6.0 + (i * 5 % 14) as f64 * 1.5,
                    leaves: 1.0 + (i * 3 % 7) as f64 * 0.6,
                    tests: 2.0 + (i * 11 % 13) as f64 * 2.5,
                    ns: 0.0,
                };
                let wobble = ((i * 7919 % 17) as f64 / 8.0 - 1.0) * noise;
                r.ns = r.predict(&coef) * (1.0 + wobble);
                r
            })
            .collect()
    }

    #[test]
    fn the_fit_recovers_the_costs_of_an_exact_law() {
        let truth = [20.0, 12.0, 40.0, 3.0];
        let data = rows(truth, 0.0);
        let fit = fit_trees(&data).unwrap();
        for (c, want) in fit.coef.iter().zip(truth) {
            assert!((c - want).abs() < 1e-6 * want, "{:?}", fit.coef);
        }
        assert!(fit.rms < 1e-9, "{fit:?}");
        // 20 · (12 + 0.5 · 40) / 3
        let t = traversal_cost(&fit.coef, 0.5, 20.0).unwrap();
        assert!((t - 20.0 * 32.0 / 3.0).abs() < 1e-4, "{t}");
        let s = bootstrap(&data, 0.5, 20.0, 200, 1).unwrap();
        assert!((s.lo - t).abs() < 1e-3 && (s.hi - t).abs() < 1e-3, "{s:?}");
    }

    #[test]
    fn noise_widens_the_bootstrap_spread_around_the_truth() {
        let truth = [20.0, 12.0, 40.0, 3.0];
        let t = traversal_cost(&truth, 0.5, 20.0).unwrap();
        let quiet = bootstrap(&rows(truth, 0.01), 0.5, 20.0, 300, 7).unwrap();
        let loud = bootstrap(&rows(truth, 0.08), 0.5, 20.0, 300, 7).unwrap();
        assert!(quiet.lo <= t && t <= quiet.hi, "{quiet:?} against {t}");
        assert!(quiet.hi - quiet.lo < 0.2 * t, "{quiet:?}");
        assert!(
            loud.hi - loud.lo > quiet.hi - quiet.lo,
            "{loud:?} {quiet:?}"
        );
        assert!(quiet.fitted + quiet.failed == 300);
    }

    #[test]
    fn a_free_test_or_traversal_gives_no_cost() {
        assert_eq!(traversal_cost(&[1.0, 5.0, 5.0, 0.0], 0.5, 20.0), None);
        assert_eq!(traversal_cost(&[1.0, 0.0, 0.0, 3.0], 0.5, 20.0), None);
        // Only the leaf term: it still prices a step through the leaves a step adds.
        assert_eq!(traversal_cost(&[1.0, 0.0, 6.0, 3.0], 0.5, 20.0), Some(20.0));
    }

    #[test]
    fn rows_that_cannot_tell_the_terms_apart_give_no_fit() {
        let same = rows([20.0, 12.0, 40.0, 3.0], 0.0);
        assert!(fit_trees(&same[..3]).is_none(), "fewer trees than terms");
        let zero = [TreeRow { ns: 0.0, ..same[0] }; 5];
        assert!(fit_trees(&zero).is_none());
    }
}
