//! The style of one human of a known population, inferred from its motion by sampling: for
//! each style, humans drawn from the population ([`crate::population`]) replay the observed
//! situation, and each is weighted by how likely it was to realise the accelerations observed.
//! With the true decision rule this is the Bayes-optimal observer of motion (the simulator's
//! ceiling); with a rule computed from scene frames it is the Reasoner's observer of a
//! population. Either way the filter only holds the particles: the caller says what each would
//! do.
//!
//! A human's traits never change during an encounter, so particles are weighted, never moved
//! or resampled. What each particle decides is a distribution over at most four accelerations
//! (the game's actions, sampled in proportion to their weights); it is carried out after the
//! particle's own reaction time, so the filter queues distributions, not accelerations.

use crate::game::StyleParams;
use crate::population::{HumanTraits, MixedPopulation};
use crate::rng::Rng;
use ipc_schema::DrivingStyle;
use std::collections::VecDeque;

/// What a human decides at one step: the accelerations it may choose and their unnormalised
/// weights (a choice is drawn with probability weight / total).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Choices {
    pub weights: [f64; 4],
    pub accels_mps2: [f64; 4],
}

impl Choices {
    /// A decision that is not a choice.
    pub fn certain(accel_mps2: f64) -> Choices {
        Choices {
            weights: [1.0, 0.0, 0.0, 0.0],
            accels_mps2: [accel_mps2; 4],
        }
    }

    /// The choice `draw` (uniform in [0, 1)) picks: the k-th whose cumulative weight passes
    /// `draw * total` (the last when rounding leaves none).
    pub fn pick(&self, draw: f64) -> f64 {
        let total: f64 = self.weights.iter().sum();
        let mut left = draw * total;
        for (weight, accel) in self.weights.iter().zip(self.accels_mps2) {
            if left < *weight {
                return accel;
            }
            left -= weight;
        }
        self.accels_mps2[3]
    }

    /// Each choice mapped through `f` (e.g. what the vehicle can realise of it).
    pub fn map(&self, f: impl Fn(f64) -> f64) -> Choices {
        Choices {
            weights: self.weights,
            accels_mps2: self.accels_mps2.map(f),
        }
    }
}

/// How the filter scores a particle against an observation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterSettings {
    /// Particles drawn per style.
    pub per_style: usize,
    /// Standard deviation of the kernel around what a particle would realise (m/s^2): a
    /// particle's traits are never exactly the human's, so exact matching would weight all zero.
    pub kernel_sd_mps2: f64,
    /// Probability that a step is explained by nothing in the model, per particle (keeps a
    /// particle alive through a step its rule does not foresee).
    pub outlier_probability: f64,
    pub dt_s: f64,
}

impl Default for FilterSettings {
    fn default() -> Self {
        FilterSettings {
            per_style: 200,
            kernel_sd_mps2: 0.1,
            outlier_probability: 0.01,
            dt_s: 0.1,
        }
    }
}

/// One sampled human: its traits, the caller's state of its mind, and what it decided and has
/// not yet carried out.
#[derive(Clone, Debug)]
pub struct Particle<M> {
    pub traits: HumanTraits,
    pub mind: M,
    pending: VecDeque<Choices>,
    /// What it carries out during the current step, realised (set by [`StyleFilter::predict`]).
    expected: Choices,
    log_weight: f64,
}

/// Sampled humans of every style for one observed human.
#[derive(Clone, Debug)]
pub struct StyleFilter<M> {
    settings: FilterSettings,
    particles: Vec<Particle<M>>,
    steps: u32,
}

impl<M: Clone> StyleFilter<M> {
    /// `settings.per_style` humans of each style drawn from `population` around the game's
    /// parameters `base` (in [`DrivingStyle::ALL`] order), each with the mind `mind` gives it.
    pub fn new(
        population: &MixedPopulation,
        base: [&StyleParams; 3],
        settings: FilterSettings,
        seed: u64,
        mind: impl Fn(&HumanTraits) -> M,
    ) -> StyleFilter<M> {
        let mut rng = Rng::seed_from_u64(seed);
        let mut particles = Vec::with_capacity(3 * settings.per_style);
        for (k, style) in DrivingStyle::ALL.iter().enumerate() {
            for _ in 0..settings.per_style {
                let traits = population.draw(*style, base[k], &mut rng);
                let reaction_steps = (traits.reaction_time_s / settings.dt_s).round() as usize;
                particles.push(Particle {
                    mind: mind(&traits),
                    traits,
                    // Until its first decision takes effect a human holds its speed.
                    pending: std::iter::repeat_n(Choices::certain(0.0), reaction_steps).collect(),
                    expected: Choices::certain(0.0),
                    log_weight: 0.0,
                });
            }
        }
        StyleFilter {
            settings,
            particles,
            steps: 0,
        }
    }

    pub fn steps(&self) -> u32 {
        self.steps
    }

    pub fn particles_mut(&mut self) -> impl Iterator<Item = &mut Particle<M>> {
        self.particles.iter_mut()
    }

    /// Before a step: each particle decides (`decide`, on the state at the start of the step)
    /// and what it carries out now is realised by `realise` (its speed limit, say).
    pub fn predict(
        &mut self,
        mut decide: impl FnMut(&HumanTraits, &mut M) -> Choices,
        realise: impl Fn(&HumanTraits, f64) -> f64,
    ) {
        for p in &mut self.particles {
            let decided = decide(&p.traits, &mut p.mind);
            p.pending.push_back(decided);
            let now = p.pending.pop_front().unwrap_or(decided);
            p.expected = now.map(|a| realise(&p.traits, a));
        }
    }

    /// After the step: weights every particle by the likelihood of the acceleration realised.
    pub fn weigh(&mut self, observed_accel_mps2: f64) {
        let sd = self.settings.kernel_sd_mps2;
        let outlier = self.settings.outlier_probability;
        // The outlier floor: a uniform density over the +-4 m/s^2 a car can do.
        let floor = outlier / 8.0;
        for p in &mut self.particles {
            let total: f64 = p.expected.weights.iter().sum();
            let density: f64 = p
                .expected
                .weights
                .iter()
                .zip(p.expected.accels_mps2)
                .map(|(w, a)| w / total * gaussian(observed_accel_mps2 - a, sd))
                .sum();
            p.log_weight += ((1.0 - outlier) * density + floor).ln();
        }
        self.steps += 1;
    }

    /// P(style | motion so far), in [`DrivingStyle::ALL`] order, for equally likely styles.
    pub fn posterior(&self) -> [f64; 3] {
        let per = self.settings.per_style.max(1);
        let max = self
            .particles
            .iter()
            .map(|p| p.log_weight)
            .fold(f64::NEG_INFINITY, f64::max);
        let mut mass = [0.0; 3];
        for (i, p) in self.particles.iter().enumerate() {
            mass[(i / per).min(2)] += (p.log_weight - max).exp();
        }
        let total: f64 = mass.iter().sum();
        if !(total > 0.0 && total.is_finite()) {
            return [1.0 / 3.0; 3];
        }
        mass.map(|m| m / total)
    }

    /// The share of each style's particles that `test` holds for, weighted: e.g. the
    /// probability that the human means to go first.
    pub fn weighted_share(&self, test: impl Fn(&Particle<M>) -> bool) -> f64 {
        let max = self
            .particles
            .iter()
            .map(|p| p.log_weight)
            .fold(f64::NEG_INFINITY, f64::max);
        let (mut yes, mut total) = (0.0, 0.0);
        for p in &self.particles {
            let w = (p.log_weight - max).exp();
            total += w;
            if test(p) {
                yes += w;
            }
        }
        if total > 0.0 { yes / total } else { 0.5 }
    }
}

fn gaussian(x: f64, sd: f64) -> f64 {
    (-(x * x) / (2.0 * sd * sd)).exp() / (sd * (2.0 * std::f64::consts::PI).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::game::GameParams;

    fn filter() -> StyleFilter<()> {
        let game = GameParams::reference(0.3);
        let base = [
            game.style(DrivingStyle::Aggressive),
            game.style(DrivingStyle::General),
            game.style(DrivingStyle::Conservative),
        ];
        StyleFilter::new(
            &MixedPopulation::standard(),
            base,
            FilterSettings::default(),
            3,
            |_| (),
        )
    }

    #[test]
    fn a_pick_follows_the_cumulative_weights() {
        let c = Choices {
            weights: [1.0, 3.0, 0.0, 4.0],
            accels_mps2: [0.0, 2.0, -2.0, -4.0],
        };
        assert_eq!(c.pick(0.0), 0.0);
        assert_eq!(c.pick(0.2), 2.0);
        assert_eq!(c.pick(0.49), 2.0);
        assert_eq!(c.pick(0.51), -4.0);
        assert_eq!(c.pick(0.999_999), -4.0);
    }

    #[test]
    fn a_human_speeding_up_hard_is_read_as_aggressive_and_one_creeping_as_conservative() {
        // Every particle speeds up at its own strength once its reaction time has passed.
        for (accel, expected) in [
            (2.7, DrivingStyle::Aggressive),
            (1.9, DrivingStyle::General),
            (1.2, DrivingStyle::Conservative),
        ] {
            let mut f = filter();
            for _ in 0..20 {
                f.predict(|traits, _| Choices::certain(traits.accel_mps2), |_, a| a);
                // The observed human reacted after 0.5 s.
                let observed = if f.steps() < 5 { 0.0 } else { accel };
                f.weigh(observed);
            }
            let posterior = f.posterior();
            let best = (0..3).max_by(|a, b| posterior[*a].total_cmp(&posterior[*b]));
            assert_eq!(
                best.map(|k| DrivingStyle::ALL[k]),
                Some(expected),
                "{accel}: {posterior:?}"
            );
        }
    }

    #[test]
    fn without_evidence_every_style_is_equally_likely() {
        let f = filter();
        for p in f.posterior() {
            assert!((p - 1.0 / 3.0).abs() < 1e-12);
        }
    }
}
