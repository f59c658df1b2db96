//! What a build is asked to do: the split rule, its constants and the termination limits.

/// Which rule picks each node's split plane.
///
/// Every rule is deterministic: the same triangles and options give the same tree, whatever
/// the thread count.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum SplitMethod {
    /// The middle of the node's longest axis. Ends at [`BuildOptions::leaf_size`] or the depth
    /// limit.
    SpatialMedian,
    /// The median of the triangles' key points (each triangle's box minimum and maximum) along
    /// the longest axis, so the plane lies on a triangle boundary. Ends like the spatial
    /// median.
    ObjectMedian,
    /// MacDonald & Booth's surface area heuristic on the longest axis: every key point a
    /// candidate, the cheapest taken; a leaf where no split beats not splitting.
    Sah,
    /// [`SplitMethod::Sah`] with candidates only between the spatial median and the object
    /// median (MacDonald & Booth's reduction of the search).
    SahInterval,
    /// The paper's sampled SAH: the candidates of [`SplitMethod::SahInterval`], each tested
    /// with probability [`BuildOptions::sample_rate`] (all of them below
    /// [`BuildOptions::exhaustive_below`] triangles), drawn from [`BuildOptions::seed`].
    SahSampled,
    /// Wald & Havran (2006): SAH over all three axes in O(N log N) by event sorting, with
    /// perfect splits (triangles clipped to the node) and the empty-space bonus; ends by cost.
    SahFull,
    /// Binned SAH over all three axes (Popov et al. 2006, Shevtsov et al. 2007), the top
    /// levels built in parallel: fast and close to [`SplitMethod::SahFull`]. The default: the
    /// least build + render time for a frame of the bunny and of Sibenik's interior (measured
    /// in the README); take [`SplitMethod::SahFull`] when many rays amortise a slower build.
    #[default]
    SahBinned,
}

impl SplitMethod {
    /// Every split rule, for loops in tests and benchmarks.
    pub const ALL: &'static [SplitMethod] = &[
        SplitMethod::SpatialMedian,
        SplitMethod::ObjectMedian,
        SplitMethod::Sah,
        SplitMethod::SahInterval,
        SplitMethod::SahSampled,
        SplitMethod::SahFull,
        SplitMethod::SahBinned,
    ];

    /// The rule's command-line name.
    pub fn name(self) -> &'static str {
        match self {
            SplitMethod::SpatialMedian => "spatial-median",
            SplitMethod::ObjectMedian => "object-median",
            SplitMethod::Sah => "sah",
            SplitMethod::SahInterval => "sah-interval",
            SplitMethod::SahSampled => "sah-sampled",
            SplitMethod::SahFull => "sah-full",
            SplitMethod::SahBinned => "sah-binned",
        }
    }

    /// The rule with command-line name `name`.
    pub fn from_name(name: &str) -> Option<SplitMethod> {
        SplitMethod::ALL.iter().copied().find(|m| m.name() == name)
    }
}

/// Constants of the surface area heuristic (MacDonald & Booth 1990).
///
/// A split's expected cost is `traversal + intersection · (SA_l/SA · N_l + SA_r/SA · N_r)`,
/// times `1 - empty_bonus` when one side holds no triangle; a leaf costs `intersection · N`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SahCosts {
    /// Cost of one traversal step. Default 135, against 20 for a triangle test.
    ///
    /// Wald & Havran (2006) use 15; here a leaf tests four (AVX2: eight) triangles in one
    /// SIMD step and is priced in blocks ([`SahCosts::block`]), and a step is a dependent node
    /// load behind a hard-to-predict branch, so a step is worth several tests. Measured with
    /// the trees of both values in one process, their passes alternated (thread CPU time,
    /// medians of 10 passes each), 135 traces 11 of the 12 shared close-up ray files faster
    /// than 90 with `sah-full` (median 1.02–1.03× in three runs, bunny diffuse 1.03–1.04×,
    /// Sibenik camera 0.99×), 11 of 12 with `sah-binned` (median 1.02×), and camera, shadow
    /// and diffuse rays on generated terrain and blobs meshes (200,000 triangles) 1.03–1.19×
    /// faster, with 34–43 % fewer nodes and 13–19 % fewer bytes; 60 was slower on 11 files,
    /// 150 and 180 no better than 135 and slower on Sibenik's camera rays. `kdtrace
    /// calibrate` fits 43–100 on camera rays and 159–252 on incoherent ones.
    /// `docs/traversal-experiments.md` has the figures.
    pub traversal: f32,
    /// Cost of one ray/triangle test. Default 20, as in Wald & Havran (2006).
    pub intersection: f32,
    /// Fraction of the cost taken off a split with an empty side, which cuts off empty space.
    /// Default 0.2, as in Wald & Havran (2006).
    pub empty_bonus: f32,
    /// Triangles a leaf tests in one step: a side or leaf of `n` triangles is priced as
    /// `⌈n / block⌉ · block` tests, as Embree's `sahBlockSize` does, since the traversal
    /// tests a leaf four (AVX2: eight) triangles at a time and a leaf of 5 costs what one of 8
    /// does. 1 prices every triangle on its own, as the papers do. Default 8: against 1 it
    /// traces the 12 shared close-up ray sets as fast (per-file time ratio, median 1.01–1.02,
    /// within the run-to-run noise) and takes the bunny's `sah-full` tree from 179 to 136
    /// bytes per triangle (fewer, fuller leaves).
    pub block: u32,
}

impl SahCosts {
    /// Wald & Havran's (2006) constants: traversal 15, intersection 20, empty bonus 0.2.
    pub const WALD_HAVRAN: SahCosts = SahCosts {
        traversal: 15.0,
        intersection: 20.0,
        empty_bonus: 0.2,
        block: 1,
    };

    /// The triangle tests a leaf of `n` triangles is priced at: `n` rounded up to a multiple
    /// of [`SahCosts::block`] (0 counts as 1).
    ///
    /// ```
    /// use kdtrace_core::SahCosts;
    /// let c = SahCosts { block: 4, ..SahCosts::default() };
    /// assert_eq!((c.tests(0), c.tests(1), c.tests(4), c.tests(5)), (0.0, 4.0, 4.0, 8.0));
    /// assert_eq!(SahCosts::default().tests(5), 8.0);
    /// assert_eq!(SahCosts::WALD_HAVRAN.tests(5), 5.0);
    /// assert_eq!(SahCosts { block: 3, ..SahCosts::default() }.tests(4), 6.0);
    /// ```
    #[inline]
    pub fn tests(&self, n: usize) -> f64 {
        // Called per candidate plane: a mask for the usual powers of two, no division.
        let b = self.block.max(1) as usize;
        if b.is_power_of_two() {
            ((n + b - 1) & !(b - 1)) as f64
        } else {
            n.next_multiple_of(b) as f64
        }
    }

    /// The costs that `kdtrace stats` reports every tree's SAH with, whatever built it.
    pub const REPORT: SahCosts = SahCosts {
        traversal: 15.0,
        intersection: 20.0,
        empty_bonus: 0.0,
        block: 1,
    };
}

impl Default for SahCosts {
    fn default() -> Self {
        SahCosts {
            traversal: 135.0,
            intersection: 20.0,
            empty_bonus: 0.2,
            block: 8,
        }
    }
}

/// How to build a tree. Start from [`BuildOptions::default`] and change what you need.
///
/// ```
/// use kdtrace_core::{BuildOptions, SplitMethod};
/// let opts = BuildOptions { leaf_size: 2, ..BuildOptions::new(SplitMethod::SpatialMedian) };
/// assert_eq!(opts.split, SplitMethod::SpatialMedian);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BuildOptions {
    /// The split rule.
    pub split: SplitMethod,
    /// SAH constants, for the rules that use them.
    pub costs: SahCosts,
    /// Depth limit. `None`: `8 + 1.3·log2(N)`, pbrt's rule, for the median rules; the SAH
    /// rules end by cost and only use [`MAX_DEPTH`](crate::kdtree::MAX_DEPTH) as a safety cap.
    pub max_depth: Option<u32>,
    /// The median rules make a leaf at this many triangles or fewer. Default 2.
    pub leaf_size: u32,
    /// [`SplitMethod::SahSampled`]: the probability that a candidate is tested, in (0, 1].
    /// Default 0.1.
    pub sample_rate: f32,
    /// [`SplitMethod::SahSampled`]: nodes with fewer triangles test every candidate.
    /// Default 64.
    pub exhaustive_below: u32,
    /// [`SplitMethod::SahSampled`]: seed of the candidate sampling. Default 1.
    pub seed: u64,
}

impl BuildOptions {
    /// The defaults with split rule `split`.
    pub fn new(split: SplitMethod) -> Self {
        BuildOptions {
            split,
            ..Default::default()
        }
    }

    /// The depth limit in force for `n` triangles: [`BuildOptions::max_depth`] if set, else
    /// pbrt's `8 + 1.3·log2(N)` for the median rules and the safety cap for the SAH rules,
    /// which end by cost; never more than [`MAX_DEPTH`](crate::kdtree::MAX_DEPTH).
    pub fn depth_limit(&self, n: usize) -> u32 {
        let auto = match self.split {
            SplitMethod::SpatialMedian | SplitMethod::ObjectMedian => {
                (8.0 + 1.3 * (n.max(1) as f64).log2()).round() as u32
            }
            _ => crate::kdtree::MAX_DEPTH,
        };
        self.max_depth.unwrap_or(auto).min(crate::kdtree::MAX_DEPTH)
    }
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            split: SplitMethod::default(),
            costs: SahCosts::default(),
            max_depth: None,
            leaf_size: 2,
            sample_rate: 0.1,
            exhaustive_below: 64,
            seed: 1,
        }
    }
}
