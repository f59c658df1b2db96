//! Where a sweep's least total lies, and whether the noise could have put it elsewhere.
//!
//! Settings are told apart by the middle half of their rounds: a setting is clear of the best
//! one when its lower quartile of the rounds' totals lies above the best one's upper quartile;
//! the rest are "within its spread". Quartiles rather than the fastest and slowest rounds,
//! because on a shared machine one round in five is often slowed by something else, and the
//! extremes then decide everything (every setting overlapped the best one's slowest round).
//! Quartiles rather than a bootstrap of the medians, because with the three to seven rounds a
//! sweep can afford a resampled median takes only the rounds' own values: the bootstrap
//! would end in the same comparison of order statistics, with a random seed and a resample
//! count added, and would not give the same verdict twice from one CSV. The margin on each
//! side of the best setting is the least such gap among the settings clear of it there.

use super::measure::Row;

/// The least total of a sweep and what it is clear of.
#[derive(Clone, Debug, PartialEq)]
pub struct Minimum {
    /// Index of the row with the least median total.
    pub best: usize,
    /// Indices of the other rows whose lower quartile is at or below the best row's upper one.
    pub close: Vec<usize>,
    /// The rows before the best one (lower settings) clear of it, and the least gap of their
    /// lower quartile over its upper one, in ms; `None` when none is clear.
    pub below: Option<Side>,
    /// As `below`, for the rows after the best one.
    pub above: Option<Side>,
}

/// The rows on one side of the minimum that it is clear of.
#[derive(Clone, Debug, PartialEq)]
pub struct Side {
    /// Their indices, in row order.
    pub rows: Vec<usize>,
    /// The least of their lower quartiles minus the best row's upper quartile, in ms (> 0).
    pub margin_ms: f64,
}

/// The minimum of `rows` (in the sweep's order), or `None` for no rows.
pub fn minimum(rows: &[Row]) -> Option<Minimum> {
    let best = (0..rows.len()).min_by(|&a, &b| rows[a].total_ms.total_cmp(&rows[b].total_ms))?;
    let upper_of_best = rows[best].spread.total_quartiles.1;
    let gap = |i: usize| rows[i].spread.total_quartiles.0 - upper_of_best;
    let close = (0..rows.len())
        .filter(|&i| i != best && gap(i) <= 0.0)
        .collect();
    let side = |range: std::ops::Range<usize>| {
        let clear: Vec<usize> = range.filter(|&i| gap(i) > 0.0).collect();
        let margin_ms = clear.iter().map(|&i| gap(i)).fold(f64::INFINITY, f64::min);
        (!clear.is_empty()).then_some(Side {
            rows: clear,
            margin_ms,
        })
    };
    Some(Minimum {
        best,
        close,
        below: side(0..best),
        above: side(best + 1..rows.len()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lab::clock::Clock;
    use crate::lab::measure::{Samples, Shape};

    /// A row from the totals of its rounds (build and render each half of the total).
    fn row(name: &str, rounds: &[f64]) -> Row {
        let samples = Samples {
            times: rounds.iter().map(|&t| (t / 2.0, t / 2.0)).collect(),
            shape: Some(Shape {
                sah_cost: 0.0,
                nodes: 1,
                bytes: 1,
                steps_per_ray: 0.0,
                tests_per_ray: 0.0,
            }),
        };
        samples.row(name.into(), 0.0, Clock::Cpu).unwrap()
    }

    #[test]
    fn a_clear_minimum_has_margins_on_both_sides_whatever_one_slow_round_did() {
        // Five rounds each; the best setting and both neighbours have one round slowed by
        // something else, which by the extremes would tie every setting with the best.
        let rows = [
            row("a", &[300.0, 305.0, 310.0, 295.0, 290.0]),
            row("b", &[240.0, 250.0, 245.0, 170.0, 255.0]),
            row("c", &[200.0, 205.0, 195.0, 320.0, 198.0]),
            row("d", &[230.0, 260.0, 240.0, 250.0, 400.0]),
            row("e", &[400.0, 390.0, 420.0, 410.0, 405.0]),
        ];
        let m = minimum(&rows).unwrap();
        assert_eq!(m.best, 2);
        assert!(m.close.is_empty(), "{m:?}");
        // c's upper quartile is 205; b's lower is 240, a's 295; d's 240, e's 400.
        let below = m.below.unwrap();
        assert_eq!(below.rows, vec![0, 1]);
        assert!((below.margin_ms - 35.0).abs() < 1e-9, "{below:?}");
        let above = m.above.unwrap();
        assert_eq!(above.rows, vec![3, 4]);
        assert!((above.margin_ms - 35.0).abs() < 1e-9, "{above:?}");
    }

    #[test]
    fn a_flat_curve_has_nothing_clear_of_its_minimum() {
        let rows = [
            row("a", &[102.0, 99.0, 104.0, 97.0, 101.0]),
            row("b", &[100.0, 98.0, 103.0, 99.0, 96.0]),
            row("c", &[101.0, 100.0, 97.0, 104.0, 99.0]),
            row("d", &[98.0, 103.0, 100.0, 102.0, 99.0]),
        ];
        let m = minimum(&rows).unwrap();
        assert_eq!(m.best, 1);
        assert_eq!(m.close, vec![0, 2, 3]);
        assert_eq!((m.below, m.above), (None, None));
    }

    #[test]
    fn a_minimum_at_an_end_has_one_side_only() {
        let rows = [
            row("a", &[100.0, 104.0, 98.0]),
            row("b", &[103.0, 101.0, 106.0]),
            row("c", &[120.0, 118.0, 125.0]),
            row("d", &[150.0, 140.0, 145.0]),
        ];
        let m = minimum(&rows).unwrap();
        // a's quartiles 99 and 102; b's 102 and 104.5: b touches a, c and d are clear.
        assert_eq!((m.best, m.close.clone()), (0, vec![1]));
        assert_eq!(m.below, None);
        let above = m.above.unwrap();
        assert_eq!(above.rows, vec![2, 3]);
        assert!((above.margin_ms - 17.0).abs() < 1e-9, "{above:?}");
        assert_eq!(minimum(&[]), None);
    }
}
