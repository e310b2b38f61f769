//! The world the Actor-Reasoner is trained and evaluated in.
//!
//! Three scenarios (intersection, roundabout, merge) with routes as arc-length paths and
//! conflict points computed from the geometry ([`scenario`]); 10 Hz longitudinal kinematics
//! and oriented-rectangle collisions ([`kinematics`], [`geometry`]); human drivers of three
//! styles deciding by a Bayesian non-cooperative game ([`driver`]) and speaking their
//! intention ([`speech`]); the world that steps them ([`world`]); the paper's metrics
//! ([`metrics`]); baseline AV policies ([`policy`]); seeded episodes ([`episode`]).
//!
//! Everything is deterministic for a seed: no clocks, no hash maps, one spelled-out RNG.

#![forbid(unsafe_code)]

pub mod driver;
pub mod episode;
pub mod geometry;
pub mod kinematics;
pub mod metrics;
pub mod policy;
pub mod rng;
pub mod scenario;
pub mod speech;
pub mod world;

pub use episode::{
    EpisodeError, EpisodeKind, EpisodeRun, RunOptions, episode_seed, run_baseline_episode,
    run_baseline_episode_observed, run_episode,
};
pub use metrics::{EpisodeMetrics, EpisodeRecord, Summary};
pub use policy::{BaselineKind, Policy};
pub use world::{AvCommand, EpisodeSpec, World, WorldConfig};
