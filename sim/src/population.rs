//! Who the simulated humans are.
//!
//! `reference` keeps the reference's humans: every human of a style has the same reward
//! parameters, takes its best action, acts in the step it decides and speaks by the reference's
//! rule. `mixed` ([`MixedPopulation`]) draws every human's own [`HumanTraits`] from overlapping
//! per-style distributions, so that styles differ in what they do early and no two humans are
//! alike. docs/SIMULATION.md states each assumption and where its numbers come from.

use crate::rng::Rng;
use ipc_schema::DrivingStyle;
use serde::{Deserialize, Serialize};
use world_model::game::StyleParams;

/// A trait's spread over the humans of one style: a normal or a log-normal draw, clipped to a
/// plausible range (the clipping keeps rare draws physical; it moves well under 1 % of them).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Spread {
    Normal {
        mean: f64,
        sd: f64,
        min: f64,
        max: f64,
    },
    LogNormal {
        median: f64,
        log_sd: f64,
        min: f64,
        max: f64,
    },
}

impl Spread {
    pub fn draw(&self, rng: &mut Rng) -> f64 {
        match *self {
            Spread::Normal { mean, sd, min, max } => (mean + sd * rng.normal()).clamp(min, max),
            Spread::LogNormal {
                median,
                log_sd,
                min,
                max,
            } => (median * (log_sd * rng.normal()).exp()).clamp(min, max),
        }
    }

    /// The range every draw falls in.
    pub fn range(&self) -> (f64, f64) {
        match *self {
            Spread::Normal { min, max, .. } | Spread::LogNormal { min, max, .. } => (min, max),
        }
    }

    /// The centre of the distribution before clipping (mean or median).
    pub fn centre(&self) -> f64 {
        match *self {
            Spread::Normal { mean, .. } => mean,
            Spread::LogNormal { median, .. } => median,
        }
    }
}

/// How the humans of one style vary.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StyleSpreads {
    /// Desired (free-flow) speed, also the human's speed limit.
    pub target_speed_mps: Spread,
    /// The acceleration the human means by "speed up".
    pub accel_mps2: Spread,
    /// Its hardest braking (the game's -4 m/s^2 scaled to it, -2 to half of it).
    pub max_brake_mps2: Spread,
    /// Multiplies the style's TTC threshold (how close it lets the other come).
    pub ttc_threshold_factor: Spread,
    /// Multiplies the style's destination and TTC weights, independently.
    pub weight_factor: Spread,
    /// Perception-reaction delay: it carries out a decision this long after taking it.
    pub reaction_time_s: Spread,
    /// Boltzmann rationality: choices sampled with probability proportional to
    /// exp(beta * reward).
    pub rationality: Spread,
    /// It forms its intention (go first or yield) when its time to the conflict point at its
    /// current speed drops below this.
    pub intention_lead_s: Spread,
    /// It means to go first when it could reach the conflict point (speeding up) at least
    /// this long before the AV would at the AV's current speed; negative: it forces its way
    /// even when it would arrive after the AV (the accepted gap of gap-acceptance models).
    pub accepted_gap_s: Spread,
    /// How long it waits at its line, having meant to yield, before it reconsiders.
    pub patience_s: Spread,
    /// Probability that it says its intention at all (the others never speak).
    pub speaks: f64,
    /// Probability that it reconsiders its intention once, 1 to 3 s after forming it.
    pub changes_mind: f64,
}

/// One human's own parameters, drawn once per episode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HumanTraits {
    pub style: DrivingStyle,
    /// Reward parameters of its game, its target speed included.
    pub params: StyleParams,
    pub accel_mps2: f64,
    pub max_brake_mps2: f64,
    pub reaction_time_s: f64,
    pub rationality: f64,
    pub intention_lead_s: f64,
    pub accepted_gap_s: f64,
    pub patience_s: f64,
    pub speaks: bool,
    /// When it reconsiders, seconds after forming its intention.
    pub reconsiders_after_s: Option<f64>,
}

/// The `mixed` population: per-style spreads, in [`DrivingStyle::ALL`] order.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MixedPopulation {
    pub styles: [StyleSpreads; 3],
}

impl Default for MixedPopulation {
    fn default() -> Self {
        Self::standard()
    }
}

impl MixedPopulation {
    /// The population docs/SIMULATION.md documents, trait by trait.
    pub const fn standard() -> MixedPopulation {
        const fn normal(mean: f64, sd: f64, min: f64, max: f64) -> Spread {
            Spread::Normal { mean, sd, min, max }
        }
        const fn log_normal(median: f64, log_sd: f64, min: f64, max: f64) -> Spread {
            Spread::LogNormal {
                median,
                log_sd,
                min,
                max,
            }
        }
        MixedPopulation {
            styles: [
                // Aggressive.
                StyleSpreads {
                    target_speed_mps: normal(11.0, 1.0, 8.0, 14.0),
                    accel_mps2: normal(2.6, 0.35, 1.5, 3.5),
                    max_brake_mps2: normal(4.5, 0.5, 3.0, 6.0),
                    ttc_threshold_factor: log_normal(1.0, 0.25, 0.5, 2.0),
                    weight_factor: log_normal(1.0, 0.1, 0.7, 1.4),
                    reaction_time_s: log_normal(0.5, 0.3, 0.2, 1.2),
                    rationality: log_normal(6.0, 0.4, 1.5, 20.0),
                    intention_lead_s: normal(5.5, 1.2, 3.0, 8.0),
                    accepted_gap_s: normal(-0.8, 0.6, -2.5, 1.5),
                    patience_s: log_normal(2.0, 0.3, 1.0, 4.0),
                    speaks: 0.7,
                    changes_mind: 0.1,
                },
                // General.
                StyleSpreads {
                    target_speed_mps: normal(9.5, 0.9, 7.0, 12.5),
                    accel_mps2: normal(1.9, 0.3, 1.0, 3.0),
                    max_brake_mps2: normal(4.0, 0.4, 3.0, 5.5),
                    ttc_threshold_factor: log_normal(1.0, 0.25, 0.5, 2.0),
                    weight_factor: log_normal(1.0, 0.1, 0.7, 1.4),
                    reaction_time_s: log_normal(0.6, 0.3, 0.2, 1.4),
                    rationality: log_normal(6.0, 0.4, 1.5, 20.0),
                    intention_lead_s: normal(5.5, 1.2, 3.0, 8.0),
                    accepted_gap_s: normal(0.5, 0.6, -1.0, 2.5),
                    patience_s: log_normal(3.0, 0.3, 1.5, 6.0),
                    speaks: 0.75,
                    changes_mind: 0.15,
                },
                // Conservative.
                StyleSpreads {
                    target_speed_mps: normal(8.0, 0.8, 6.0, 10.5),
                    accel_mps2: normal(1.3, 0.25, 0.7, 2.2),
                    max_brake_mps2: normal(3.5, 0.4, 2.5, 5.0),
                    ttc_threshold_factor: log_normal(1.0, 0.25, 0.5, 2.0),
                    weight_factor: log_normal(1.0, 0.1, 0.7, 1.4),
                    reaction_time_s: log_normal(0.7, 0.3, 0.3, 1.6),
                    rationality: log_normal(6.0, 0.4, 1.5, 20.0),
                    intention_lead_s: normal(5.5, 1.2, 3.0, 8.0),
                    accepted_gap_s: normal(1.8, 0.6, 0.3, 3.5),
                    patience_s: log_normal(4.0, 0.3, 2.0, 8.0),
                    speaks: 0.8,
                    changes_mind: 0.1,
                },
            ],
        }
    }

    pub fn spreads(&self, style: DrivingStyle) -> &StyleSpreads {
        &self.styles[style.code() as usize]
    }

    /// One human of `style`, its reward parameters spread around `base` (the world's game
    /// parameters for the style, so a caution scale applied to them carries over).
    pub fn draw(&self, style: DrivingStyle, base: &StyleParams, rng: &mut Rng) -> HumanTraits {
        let s = self.spreads(style);
        let mut params = *base;
        params.target_speed_mps = s.target_speed_mps.draw(rng);
        params.ttc_threshold_s *= s.ttc_threshold_factor.draw(rng);
        params.weights.destination_distance *= s.weight_factor.draw(rng);
        params.weights.ttc *= s.weight_factor.draw(rng);
        let accel_mps2 = s.accel_mps2.draw(rng);
        let max_brake_mps2 = s.max_brake_mps2.draw(rng);
        let reaction_time_s = s.reaction_time_s.draw(rng);
        let rationality = s.rationality.draw(rng);
        let intention_lead_s = s.intention_lead_s.draw(rng);
        let accepted_gap_s = s.accepted_gap_s.draw(rng);
        let patience_s = s.patience_s.draw(rng);
        let speaks = rng.chance(s.speaks);
        let reconsiders = rng.chance(s.changes_mind);
        let reconsider_at = rng.uniform(1.0, 3.0);
        HumanTraits {
            style,
            params,
            accel_mps2,
            max_brake_mps2,
            reaction_time_s,
            rationality,
            intention_lead_s,
            accepted_gap_s,
            patience_s,
            speaks,
            reconsiders_after_s: reconsiders.then_some(reconsider_at),
        }
    }
}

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
        // Overlapping: some general humans accelerate harder than some aggressive ones.
        assert!(ge.p95 > ag.p5 && co.p95 > ge.p5);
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
