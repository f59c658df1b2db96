//! The numeric build options a sweep can vary, and the values it gives them.

use kdtrace_core::{BuildOptions, SplitMethod};

/// A numeric build option.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Param {
    /// `--sample-rate` of `sah-sampled`.
    SampleRate,
    /// `--exhaustive-below` of `sah-sampled`.
    ExhaustiveBelow,
    /// `--cost-traversal` of the SAH rules.
    CostTraversal,
    /// `--cost-intersection` of the SAH rules.
    CostIntersection,
    /// `--empty-bonus` of `sah-full` and `sah-binned`.
    EmptyBonus,
    /// `--leaf-size` of the median rules.
    LeafSize,
}

impl Param {
    /// Every option, in the order of `kdtrace help sweep`.
    pub const ALL: [Param; 6] = [
        Param::SampleRate,
        Param::ExhaustiveBelow,
        Param::CostTraversal,
        Param::CostIntersection,
        Param::EmptyBonus,
        Param::LeafSize,
    ];

    /// The command-line flag.
    pub fn flag(self) -> &'static str {
        match self {
            Param::SampleRate => "--sample-rate",
            Param::ExhaustiveBelow => "--exhaustive-below",
            Param::CostTraversal => "--cost-traversal",
            Param::CostIntersection => "--cost-intersection",
            Param::EmptyBonus => "--empty-bonus",
            Param::LeafSize => "--leaf-size",
        }
    }

    /// Whether the option takes whole numbers only.
    pub fn is_integer(self) -> bool {
        matches!(self, Param::ExhaustiveBelow | Param::LeafSize)
    }

    /// Whether the option changes what `split` builds; sweeping one that does not would
    /// measure the same tree over and over.
    pub fn applies_to(self, split: SplitMethod) -> bool {
        use SplitMethod::*;
        match self {
            Param::SampleRate | Param::ExhaustiveBelow => split == SahSampled,
            Param::CostTraversal | Param::CostIntersection => {
                !matches!(split, SpatialMedian | ObjectMedian)
            }
            Param::EmptyBonus => matches!(split, SahFull | SahBinned),
            Param::LeafSize => matches!(split, SpatialMedian | ObjectMedian),
        }
    }

    /// Why `v` is not a valid value, if it is not.
    fn check(self, v: f64) -> Result<(), String> {
        let ok = match self {
            Param::SampleRate => v > 0.0 && v <= 1.0,
            Param::ExhaustiveBelow => v >= 0.0 && v <= u32::MAX as f64 && v.fract() == 0.0,
            Param::CostTraversal | Param::CostIntersection => v > 0.0 && v.is_finite(),
            Param::EmptyBonus => (0.0..1.0).contains(&v),
            Param::LeafSize => v >= 1.0 && v <= u32::MAX as f64 && v.fract() == 0.0,
        };
        if ok {
            return Ok(());
        }
        let want = match self {
            Param::SampleRate => "in (0, 1]",
            Param::ExhaustiveBelow => "a whole number ≥ 0",
            Param::CostTraversal | Param::CostIntersection => "positive",
            Param::EmptyBonus => "in [0, 1)",
            Param::LeafSize => "a whole number ≥ 1",
        };
        Err(format!("{v} is not {want}"))
    }

    /// Sets the option to `v` in `opts`.
    pub fn apply(self, opts: &mut BuildOptions, v: f64) {
        match self {
            Param::SampleRate => opts.sample_rate = v as f32,
            Param::ExhaustiveBelow => opts.exhaustive_below = v as u32,
            Param::CostTraversal => opts.costs.traversal = v as f32,
            Param::CostIntersection => opts.costs.intersection = v as f32,
            Param::EmptyBonus => opts.costs.empty_bonus = v as f32,
            Param::LeafSize => opts.leaf_size = v as u32,
        }
    }
}

/// One value (`0.1`) or a closed range of them (`0.005..1`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Span {
    /// The least value.
    pub lo: f64,
    /// The greatest value (`lo` for a single value).
    pub hi: f64,
}

impl Span {
    /// Parses `V` or `MIN..MAX` for `param`, checking both ends and their order.
    pub fn parse(param: Param, s: &str) -> Result<Span, String> {
        let num = |t: &str| -> Result<f64, String> {
            let v: f64 = t
                .trim()
                .parse()
                .map_err(|_| format!("{t:?} is not a number (give V or MIN..MAX)"))?;
            param.check(v)?;
            Ok(v)
        };
        let (lo, hi) = match s.split_once("..") {
            Some((a, b)) => (num(a)?, num(b)?),
            None => {
                let v = num(s)?;
                (v, v)
            }
        };
        if lo > hi {
            return Err(format!(
                "the range {s} runs backwards: its minimum {lo} is above its maximum {hi}"
            ));
        }
        Ok(Span { lo, hi })
    }

    /// Whether this is a range rather than one value.
    pub fn is_range(&self) -> bool {
        self.hi > self.lo
    }

    /// Whether the values are spaced evenly on a log scale: ranges that start above zero,
    /// where a dial like the sample rate acts by factors rather than by steps.
    pub fn is_log(&self) -> bool {
        self.lo > 0.0
    }

    /// `steps` values from `lo` to `hi` (log-spaced when [`Span::is_log`]), rounded to whole
    /// numbers for an integer option, without repeats, lowest first.
    pub fn values(&self, steps: usize, integer: bool) -> Vec<f64> {
        if !self.is_range() || steps <= 1 {
            return vec![self.lo];
        }
        let mut out: Vec<f64> = (0..steps)
            .map(|i| {
                let f = i as f64 / (steps - 1) as f64;
                let v = if self.is_log() {
                    (self.lo.ln() + f * (self.hi.ln() - self.lo.ln())).exp()
                } else {
                    self.lo + f * (self.hi - self.lo)
                };
                // Exact ends: exp(ln(1)) must be the rate 1, not 0.99999.
                let v = if i == 0 {
                    self.lo
                } else if i == steps - 1 {
                    self.hi
                } else {
                    v
                };
                if integer { v.round() } else { v }
            })
            .collect();
        out.dedup();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_parse_and_space() {
        let s = Span::parse(Param::SampleRate, "0.01..1").unwrap();
        let v = s.values(3, false);
        assert_eq!(v.len(), 3);
        assert_eq!((v[0], v[2]), (0.01, 1.0));
        assert!((v[1] - 0.1).abs() < 1e-12, "{v:?}");
        let e = Span::parse(Param::EmptyBonus, "0..0.5").unwrap();
        assert_eq!(e.values(3, false), vec![0.0, 0.25, 0.5]);
        let i = Span::parse(Param::ExhaustiveBelow, "1..4").unwrap();
        assert_eq!(i.values(8, true), vec![1.0, 2.0, 3.0, 4.0]);
        assert!(
            Span::parse(Param::SampleRate, "1..0.5")
                .unwrap_err()
                .contains("backwards")
        );
        assert!(Span::parse(Param::SampleRate, "0..1").is_err());
        assert!(Span::parse(Param::ExhaustiveBelow, "1.5").is_err());
        assert!(Span::parse(Param::CostTraversal, "x..3").is_err());
    }
}
