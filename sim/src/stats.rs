//! Statistics a reader can trust on rates measured over episodes: the Wilson score interval of
//! a proportion, McNemar's exact test for two policies run on the same episodes, and for a
//! paired quantity (time to exit) the mean difference with its interval and the Wilcoxon
//! signed-rank test.

/// The 0.975 quantile of the standard normal distribution (two-sided 95 %).
pub const Z_95: f64 = 1.959_963_984_540_054;

/// The 95 % Wilson score interval of `successes` out of `trials`; `None` for no trials.
/// Unlike the normal approximation it stays inside [0, 1] and is honest near 0 % and 100 %,
/// where the rates of interest lie (Wilson 1927; Brown, Cai and DasGupta 2001).
pub fn wilson_interval(successes: usize, trials: usize) -> Option<[f64; 2]> {
    if trials == 0 {
        return None;
    }
    let n = trials as f64;
    let p = successes.min(trials) as f64 / n;
    let z2 = Z_95 * Z_95;
    let denominator = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denominator;
    let half = Z_95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denominator;
    Some([(centre - half).max(0.0), (centre + half).min(1.0)])
}

/// A rate with its interval, as the tables print it: `97.0% [95.7, 97.9]`.
pub fn rate_with_interval(successes: usize, trials: usize) -> String {
    match wilson_interval(successes, trials) {
        None => "-".into(),
        Some([low, high]) => format!(
            "{:.1}% [{:.1}, {:.1}]",
            100.0 * successes as f64 / trials as f64,
            100.0 * low,
            100.0 * high
        ),
    }
}

/// Two-sided p-value of McNemar's exact test: of the paired episodes where exactly one of two
/// policies succeeded, `only_first` favour the first and `only_second` the second. Under the
/// null hypothesis (the policies are equally good on these episodes) the split of the
/// discordant pairs is Binomial(n, 1/2). Computed in log space, so thousands of pairs are fine.
pub fn mcnemar_exact_p(only_first: usize, only_second: usize) -> f64 {
    let n = only_first + only_second;
    if n == 0 {
        return 1.0;
    }
    let k = only_first.min(only_second);
    // ln C(n, i) - n ln 2, summed over i <= k by log-sum-exp.
    let mut ln_choose = 0.0f64;
    let mut terms = Vec::with_capacity(k + 1);
    for i in 0..=k {
        if i > 0 {
            ln_choose += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        terms.push(ln_choose - n as f64 * std::f64::consts::LN_2);
    }
    let max = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let tail = max.exp() * terms.iter().map(|t| (t - max).exp()).sum::<f64>();
    (2.0 * tail).min(1.0)
}

/// Two policies' outcomes on the same episodes, paired by episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PairedOutcomes {
    pub pairs: usize,
    pub only_first: usize,
    pub only_second: usize,
}

impl PairedOutcomes {
    /// `None` when the two lists differ in length (not the same episodes).
    pub fn of(first: &[bool], second: &[bool]) -> Option<PairedOutcomes> {
        (first.len() == second.len()).then(|| PairedOutcomes {
            pairs: first.len(),
            only_first: first
                .iter()
                .zip(second)
                .filter(|(a, b)| **a && !**b)
                .count(),
            only_second: first
                .iter()
                .zip(second)
                .filter(|(a, b)| !**a && **b)
                .count(),
        })
    }

    pub fn p_value(&self) -> f64 {
        mcnemar_exact_p(self.only_first, self.only_second)
    }
}

/// Two-sided tail of the standard normal distribution beyond |z|: erfc(|z| / sqrt 2), from
/// the Chebyshev fit of erfc in Numerical Recipes (2nd ed., section 6.2; relative error below
/// 1.2e-7 everywhere).
pub fn normal_two_sided_p(z: f64) -> f64 {
    let x = z.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.5 * x);
    let poly = -x * x - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    (t * poly.exp()).min(1.0)
}

/// A quantity measured for two policies on the same episodes: the mean of first minus second,
/// its 95 % interval (normal approximation, fine for the hundreds of pairs the tables hold) and
/// the two-sided p-value of the Wilcoxon signed-rank test (normal approximation with the tie
/// correction; zero differences dropped), which does not assume the differences are normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairedDifference {
    pub pairs: usize,
    pub mean: f64,
    pub ci95: [f64; 2],
    pub p_value: f64,
}

impl PairedDifference {
    /// `None` for fewer than two pairs.
    pub fn of(pairs: &[(f64, f64)]) -> Option<PairedDifference> {
        let differences: Vec<f64> = pairs
            .iter()
            .map(|(a, b)| a - b)
            .filter(|d| d.is_finite())
            .collect();
        let n = differences.len();
        if n < 2 {
            return None;
        }
        let mean = differences.iter().sum::<f64>() / n as f64;
        let variance = differences.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let half = Z_95 * (variance / n as f64).sqrt();
        Some(PairedDifference {
            pairs: n,
            mean,
            ci95: [mean - half, mean + half],
            p_value: wilcoxon_signed_rank_p(&differences),
        })
    }
}

/// Two-sided p-value of the Wilcoxon signed-rank test of paired differences about 0.
pub fn wilcoxon_signed_rank_p(differences: &[f64]) -> f64 {
    // Differences within rounding of zero are ties with no sign.
    let mut nonzero: Vec<f64> = differences
        .iter()
        .copied()
        .filter(|d| d.abs() > 1e-9)
        .collect();
    nonzero.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
    let n = nonzero.len();
    if n == 0 {
        return 1.0;
    }
    let (mut w_plus, mut tie_term) = (0.0, 0.0);
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j + 1 < n && (nonzero[j + 1].abs() - nonzero[i].abs()).abs() <= 1e-9 {
            j += 1;
        }
        // Ranks i+1 ..= j+1 share their average.
        let rank = (i + j + 2) as f64 / 2.0;
        let size = (j - i + 1) as f64;
        tie_term += size * size * size - size;
        w_plus += rank * nonzero[i..=j].iter().filter(|d| **d > 0.0).count() as f64;
        i = j + 1;
    }
    let n = n as f64;
    let expected = n * (n + 1.0) / 4.0;
    let variance = n * (n + 1.0) * (2.0 * n + 1.0) / 24.0 - tie_term / 48.0;
    if variance <= 0.0 {
        return 1.0;
    }
    normal_two_sided_p((w_plus - expected) / variance.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn wilson_matches_known_values() {
        // Reference values computed from the closed form (Newcombe 1998, method 3).
        let cases = [
            (0, 10, [0.0, 0.277_532_799_862_889_2]),
            (5, 10, [0.236_593_090_512_564, 0.763_406_909_487_436_1]),
            (81, 263, [0.255_288_519_878_274_2, 0.366_209_576_982_800_04]),
            (
                997,
                1000,
                [0.991_216_985_946_496_9, 0.998_979_216_118_861_4],
            ),
            (1000, 1000, [0.996_173_241_514_445, 1.0]),
        ];
        for (k, n, [low, high]) in cases {
            let [l, h] = wilson_interval(k, n).expect("trials");
            assert!(close(l, low) && close(h, high), "{k}/{n}: [{l}, {h}]");
        }
        assert_eq!(wilson_interval(0, 0), None);
        assert_eq!(rate_with_interval(5, 10), "50.0% [23.7, 76.3]");
    }

    #[test]
    fn mcnemar_matches_the_binomial_tail() {
        assert!(close(mcnemar_exact_p(1, 9), 0.021_484_375));
        assert!(close(mcnemar_exact_p(9, 1), 0.021_484_375));
        assert!(close(mcnemar_exact_p(10, 30), 0.002_221_433_773_229_364_3));
        assert!(close(mcnemar_exact_p(40, 60), 0.056_887_933_640_980_79));
        assert!(close(mcnemar_exact_p(0, 12), 0.000_488_281_25));
        assert_eq!(mcnemar_exact_p(3, 3), 1.0);
        assert_eq!(mcnemar_exact_p(0, 0), 1.0);
        // Thousands of pairs neither overflow nor underflow.
        let p = mcnemar_exact_p(2000, 2200);
        assert!(p > 0.0 && p < 0.01, "{p}");
    }

    #[test]
    fn pairs_count_the_discordant_episodes() {
        let first = [true, true, false, false, true];
        let second = [true, false, true, false, false];
        let paired = PairedOutcomes::of(&first, &second).expect("same length");
        assert_eq!(
            (paired.pairs, paired.only_first, paired.only_second),
            (5, 2, 1)
        );
        assert!(PairedOutcomes::of(&first, &second[..4]).is_none());
    }

    #[test]
    fn the_normal_tail_matches_known_values() {
        assert!((normal_two_sided_p(0.0) - 1.0).abs() < 1e-6);
        assert!((normal_two_sided_p(Z_95) - 0.05).abs() < 1e-7);
        assert!((normal_two_sided_p(-2.575_829_3) - 0.01).abs() < 1e-7);
        assert!((normal_two_sided_p(3.290_526_7) - 0.001).abs() < 1e-8);
    }

    #[test]
    fn wilcoxon_matches_hand_computed_values() {
        // 1..5 all positive: W+ = 15 against 7.5 expected, variance 13.75, z = 2.0226.
        let p = wilcoxon_signed_rank_p(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert!((p - 0.043_114_3).abs() < 1e-6, "{p}");
        // Symmetric differences: nothing to see.
        assert!((wilcoxon_signed_rank_p(&[-2.0, -1.0, 1.0, 2.0]) - 1.0).abs() < 1e-9);
        // Ties and zeros: |d| = 1, 1, 2 (ranks 1.5, 1.5, 3), W+ = 4.5 of expected 3, variance
        // 3.5 - 6/48 = 3.375, z = 0.8165; the zero is dropped.
        let p = wilcoxon_signed_rank_p(&[0.0, 1.0, -1.0, 2.0]);
        assert!((p - 0.414_216).abs() < 1e-5, "{p}");
        assert_eq!(wilcoxon_signed_rank_p(&[0.0, 0.0]), 1.0);
    }

    #[test]
    fn paired_differences_give_the_mean_and_its_interval() {
        let pairs = [(10.0, 12.0), (11.0, 12.0), (9.0, 12.0), (10.0, 12.0)];
        let d = PairedDifference::of(&pairs).expect("pairs");
        assert_eq!(d.pairs, 4);
        assert!(close(d.mean, -2.0));
        // Differences -2, -1, -3, -2: sample sd sqrt(2/3), half-width 1.96 * sd / 2.
        let half = Z_95 * (2.0f64 / 3.0).sqrt() / 2.0;
        assert!(close(d.ci95[0], -2.0 - half) && close(d.ci95[1], -2.0 + half));
        assert!(d.p_value < 0.1);
        assert_eq!(PairedDifference::of(&[(1.0, 2.0)]), None);
    }
}
