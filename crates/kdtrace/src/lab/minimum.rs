//! Where a sweep's least total lies, and whether the noise could have put it elsewhere.
//!
//! A setting is told apart from the best one only when every round of it was slower than
//! the best one's slowest round; the rest are "within its spread". The margin on each side of
//! the best setting is the least such gap among the settings clear of it there.

use super::measure::Row;

/// The least total of a sweep and what it is clear of.
#[derive(Clone, Debug, PartialEq)]
pub struct Minimum {
    /// Index of the row with the least median total.
    pub best: usize,
    /// Indices of the other rows one of whose rounds was as fast as the best row's slowest.
    pub close: Vec<usize>,
    /// The rows before the best one (lower settings) clear of it, and the least gap of their
    /// fastest round over its slowest, in ms; `None` when none is clear.
    pub below: Option<Side>,
    /// As `below`, for the rows after the best one.
    pub above: Option<Side>,
}

/// The rows on one side of the minimum that it is clear of.
#[derive(Clone, Debug, PartialEq)]
pub struct Side {
    /// Their indices, in row order.
    pub rows: Vec<usize>,
    /// The least of their fastest rounds minus the best row's slowest round, in ms (> 0).
    pub margin_ms: f64,
}

/// The minimum of `rows` (in the sweep's order), or `None` for no rows.
pub fn minimum(rows: &[Row]) -> Option<Minimum> {
    let best = (0..rows.len()).min_by(|&a, &b| rows[a].total_ms.total_cmp(&rows[b].total_ms))?;
    let worst_of_best = rows[best].spread.total.1;
    let gap = |i: usize| rows[i].spread.total.0 - worst_of_best;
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
    use crate::lab::measure::Spread;

    fn row(name: &str, total: f64, lo: f64, hi: f64) -> Row {
        Row {
            param: name.into(),
            value: 0.0,
            build_ms: total / 2.0,
            render_ms: total / 2.0,
            total_ms: total,
            sah_cost: 0.0,
            nodes: 0,
            bytes: 0,
            steps_per_ray: 0.0,
            tests_per_ray: 0.0,
            spread: Spread {
                build: (0.0, 0.0),
                render: (0.0, 0.0),
                total: (lo, hi),
            },
            clock: Clock::Cpu,
        }
    }

    #[test]
    fn a_clear_minimum_has_margins_on_both_sides() {
        let rows = [
            row("a", 300.0, 290.0, 310.0),
            row("b", 210.0, 200.0, 230.0),
            row("c", 200.0, 195.0, 205.0),
            row("d", 240.0, 220.0, 260.0),
            row("e", 400.0, 390.0, 420.0),
        ];
        let m = minimum(&rows).unwrap();
        assert_eq!(m.best, 2);
        assert_eq!(m.close, vec![1]);
        let below = m.below.unwrap();
        assert_eq!(below.rows, vec![0]);
        assert!((below.margin_ms - 85.0).abs() < 1e-9);
        let above = m.above.unwrap();
        assert_eq!(above.rows, vec![3, 4]);
        assert!((above.margin_ms - 15.0).abs() < 1e-9);
    }

    #[test]
    fn a_minimum_at_the_end_or_inside_the_noise_has_no_clear_side() {
        let rows = [
            row("a", 100.0, 90.0, 130.0),
            row("b", 110.0, 95.0, 125.0),
            row("c", 120.0, 100.0, 140.0),
        ];
        let m = minimum(&rows).unwrap();
        assert_eq!((m.best, m.close.clone()), (0, vec![1, 2]));
        assert_eq!((m.below, m.above), (None, None));
        assert_eq!(minimum(&[]), None);
    }
}
