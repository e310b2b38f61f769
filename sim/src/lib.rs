//! The simulator the Actor-Reasoner is trained and evaluated in, on the map, kinematics and
//! human decision model of the `world_model` crate.
//!
//! Human drivers of three styles playing the game of `world_model::game` and speaking their
//! intention ([`speech`]); the world that steps them ([`world`]); the paper's metrics
//! ([`metrics`]) with their intervals and paired tests ([`stats`]); baseline AV policies
//! ([`policy`]) and the learned one ([`learned`]); seeded episodes ([`episode`]); scripted encounters ([`script`]).
//!
//! Everything is deterministic for a seed: no clocks, no hash maps, one spelled-out RNG.

#![forbid(unsafe_code)]

pub mod config;
pub mod episode;
pub mod learned;
pub mod metrics;
pub mod policy;
pub mod population;
pub use world_model::rng;
pub mod script;
pub mod speech;
pub mod stats;
pub mod world;

pub use config::WorldConfig;
pub use episode::{
    EpisodeError, EpisodeKind, EpisodeRun, RunOptions, episode_seed, episode_spec,
    run_baseline_episode, run_baseline_episode_observed, run_episode, training_mixture,
};
pub use metrics::{EpisodeMetrics, EpisodeRecord, Summary};
pub use policy::{BaselineKind, Policy};
pub use world::{AvCommand, EpisodeSpec, World};
