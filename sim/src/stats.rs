//! Statistics a reader can trust on rates measured over episodes: the Wilson score interval of
//! a proportion, and McNemar's exact test for two policies run on the same episodes.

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
}
