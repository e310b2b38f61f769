//! Who the simulated humans are: the populations of `world_model::population`, and summaries
//! of what they draw for the docs and the tests.

use ipc_schema::DrivingStyle;
use world_model::game::StyleParams;
pub use world_model::population::*;
use world_model::rng::Rng;

/// Summary of one trait over many drawn humans of a style.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TraitSummary {
    pub name: &'static str,
    pub mean: f64,
    pub p5: f64,
    pub p95: f64,
    pub min: f64,
    pub max: f64,
}

/// Every numeric trait of `n` humans of `style` drawn from `population` (seeded), for the docs
/// and the tests that hold the population to its stated ranges.
pub fn summarise(
    population: &MixedPopulation,
    style: DrivingStyle,
    base: &StyleParams,
    n: usize,
    seed: u64,
) -> Vec<TraitSummary> {
    let mut rng = Rng::seed_from_u64(seed);
    let humans: Vec<HumanTraits> = (0..n)
        .map(|_| population.draw(style, base, &mut rng))
        .collect();
    type Field = (&'static str, fn(&HumanTraits) -> f64);
    let fields: [Field; 12] = [
        ("target speed (m/s)", |h| h.params.target_speed_mps),
        ("acceleration (m/s^2)", |h| h.accel_mps2),
        ("hardest braking (m/s^2)", |h| h.max_brake_mps2),
        ("TTC threshold (s)", |h| h.params.ttc_threshold_s),
        ("destination weight", |h| {
            h.params.weights.destination_distance
        }),
        ("TTC weight", |h| h.params.weights.ttc),
        ("reaction time (s)", |h| h.reaction_time_s),
        ("rationality beta", |h| h.rationality),
        ("intention lead (s)", |h| h.intention_lead_s),
        ("accepted gap (s)", |h| h.accepted_gap_s),
        ("patience (s)", |h| h.patience_s),
        ("speaks (share)", |h| f64::from(u8::from(h.speaks))),
    ];
    fields
        .iter()
        .map(|(name, get)| {
            let mut values: Vec<f64> = humans.iter().map(get).collect();
            values.sort_by(f64::total_cmp);
            TraitSummary {
                name,
                mean: values.iter().sum::<f64>() / values.len().max(1) as f64,
                p5: crate::metrics::quantile(&values, 0.05),
                p95: crate::metrics::quantile(&values, 0.95),
                min: values.first().copied().unwrap_or(f64::NAN),
                max: values.last().copied().unwrap_or(f64::NAN),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use world_model::game::GameParams;

    fn summary(style: DrivingStyle) -> Vec<TraitSummary> {
        let base = *GameParams::reference(0.3).style(style);
        summarise(&MixedPopulation::standard(), style, &base, 4000, 9)
    }

    fn field(summary: &[TraitSummary], name: &str) -> TraitSummary {
        *summary
            .iter()
            .find(|t| t.name == name)
            .expect("trait summarised")
    }

    #[test]
    fn every_trait_stays_in_its_stated_range_and_near_its_centre() {
        let population = MixedPopulation::standard();
        for style in DrivingStyle::ALL {
            let s = population.spreads(*style);
            let got = summary(*style);
            for (name, spread) in [
                ("target speed (m/s)", s.target_speed_mps),
                ("acceleration (m/s^2)", s.accel_mps2),
                ("hardest braking (m/s^2)", s.max_brake_mps2),
                ("reaction time (s)", s.reaction_time_s),
                ("rationality beta", s.rationality),
                ("intention lead (s)", s.intention_lead_s),
                ("accepted gap (s)", s.accepted_gap_s),
                ("patience (s)", s.patience_s),
            ] {
                let t = field(&got, name);
                let (low, high) = spread.range();
                assert!(t.min >= low && t.max <= high, "{style} {name}: {t:?}");
                // The mean of a normal (and of a log-normal with log_sd <= 0.4, within 9 %)
                // sits at its centre.
                let tolerance = 0.1 * spread.centre().abs().max(1.0);
                assert!(
                    (t.mean - spread.centre()).abs() < tolerance,
                    "{style} {name}: {t:?}"
                );
                assert!(t.p95 > t.p5, "{style} {name} does not vary: {t:?}");
            }
            let speaks = field(&got, "speaks (share)").mean;
            assert!((speaks - s.speaks).abs() < 0.03, "{style}: {speaks}");
        }
    }

    #[test]
    fn styles_overlap_but_differ_early() {
        let ag = field(&summary(DrivingStyle::Aggressive), "acceleration (m/s^2)");
        let ge = field(&summary(DrivingStyle::General), "acceleration (m/s^2)");
        let co = field(&summary(DrivingStyle::Conservative), "acceleration (m/s^2)");
        assert!(ag.mean > ge.mean && ge.mean > co.mean);
        // Overlapping, in the tails: some general humans accelerate harder than some aggressive
        // ones (the ranges meet around the 5 % points, so that the style still shows early).
        assert!(ge.max > ag.min && co.max > ge.min);
        assert!(ge.p95 > ag.p5 - 0.1 && co.p95 > ge.p5 - 0.1);
        let ag_speed = field(&summary(DrivingStyle::Aggressive), "target speed (m/s)");
        let co_speed = field(&summary(DrivingStyle::Conservative), "target speed (m/s)");
        assert!(ag_speed.mean > co_speed.mean + 2.0);
    }

    #[test]
    fn draws_are_seeded() {
        let base = *GameParams::reference(0.3).style(DrivingStyle::General);
        let population = MixedPopulation::standard();
        let draw =
            |seed| population.draw(DrivingStyle::General, &base, &mut Rng::seed_from_u64(seed));
        assert_eq!(draw(4), draw(4));
        assert_ne!(draw(4), draw(5));
    }
}
