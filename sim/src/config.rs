//! The simulator's settings. Defaults are the reference's.

use crate::population::MixedPopulation;
use ipc_schema::HumanPopulation;
use serde::{Deserialize, Serialize};
use world_model::game::{DEFAULT_GAME_HORIZON_S, GameParams};
use world_model::kinematics::IdmParams;

/// Simulation settings. Defaults are the reference's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldConfig {
    pub dt_s: f64,
    pub max_steps: u32,
    pub av_speed_limit_mps: f64,
    pub av_max_accel_mps2: f64,
    pub av_max_decel_mps2: f64,
    pub hv_max_decel_mps2: f64,
    pub game: GameParams,
    /// Car following of human drivers behind a vehicle in their lane (an addition to the
    /// reference, whose humans would otherwise drive into a slower leader after a merge).
    pub hv_following: IdmParams,
    /// A mutual standstill of the AV and an HV over an unresolved conflict lasting this long
    /// is a deadlock.
    pub deadlock_standstill_s: f64,
    /// `None`: humans take their best action (the reference). `Some(beta)`: boundedly
    /// rational humans sample actions with probability proportional to exp(beta * reward),
    /// the maximum-entropy model that `actor-reasoner calibrate` fits.
    #[serde(default)]
    pub human_rationality: Option<f64>,
    /// What the humans say, phrased from this book instead of the reference's ten sentences
    /// (when and what they mean is still the reference's rule; see `speech`).
    #[serde(default)]
    pub phrase_book: Option<crate::speech::PhraseBook>,
    /// Keep, at every step, what each style would have done (a diagnostic: how soon a style
    /// can be told from the others at all; triples the humans' decision cost).
    #[serde(default)]
    pub keep_counterfactuals: bool,
    /// Who the humans are: the reference's (the default) or a mixed population.
    #[serde(default)]
    pub humans: HumanPopulation,
    /// The spreads `humans = mixed` draws each human from.
    #[serde(default)]
    pub mixed_population: MixedPopulation,
    /// A scripted encounter (`crate::script`) every episode of this world is, instead of a
    /// drawn one.
    #[serde(skip)]
    pub encounter: Option<std::sync::Arc<crate::world::EpisodeSpec>>,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            dt_s: 0.1,
            max_steps: 200,
            av_speed_limit_mps: 8.0,
            av_max_accel_mps2: 2.0,
            av_max_decel_mps2: 4.0,
            hv_max_decel_mps2: 4.0,
            game: GameParams::reference(DEFAULT_GAME_HORIZON_S),
            hv_following: IdmParams::HUMAN_FOLLOWING,
            deadlock_standstill_s: 5.0,
            human_rationality: None,
            phrase_book: None,
            keep_counterfactuals: false,
            humans: HumanPopulation::Reference,
            mixed_population: MixedPopulation::standard(),
            encounter: None,
        }
    }
}
