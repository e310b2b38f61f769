//! Who the simulated humans are (the simulator draws them; the Reasoner's observer of a
//! population samples the same distributions).
//!
//! `reference` keeps the reference's humans: every human of a style has the same reward
//! parameters, takes its best action, acts in the step it decides and speaks by the reference's
//! rule. `mixed` ([`MixedPopulation`]) draws every human's own [`HumanTraits`] from overlapping
//! per-style distributions, so that styles differ in what they do early and no two humans are
//! alike. docs/SIMULATION.md states each assumption and where its numbers come from.

use crate::game::StyleParams;
use crate::rng::Rng;
use ipc_schema::DrivingStyle;
use serde::{Deserialize, Serialize};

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

impl HumanTraits {
    /// One of the game's four actions (+2, 0, -2, -4 m/s^2) carried out with this human's own
    /// strength: +2 becomes its acceleration, -2 and -4 half and all of its hardest braking.
    pub fn own_strength_mps2(&self, action_mps2: f64) -> f64 {
        if action_mps2 > 0.0 {
            self.accel_mps2 * action_mps2 / 2.0
        } else {
            self.max_brake_mps2 * action_mps2 / 4.0
        }
    }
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
                    target_speed_mps: normal(12.0, 0.8, 9.5, 14.5),
                    accel_mps2: normal(2.8, 0.3, 1.9, 3.7),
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
                    target_speed_mps: normal(9.5, 0.7, 7.5, 11.5),
                    accel_mps2: normal(1.9, 0.25, 1.2, 2.6),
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
                    target_speed_mps: normal(7.0, 0.6, 5.2, 8.8),
                    accel_mps2: normal(1.1, 0.2, 0.5, 1.7),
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
