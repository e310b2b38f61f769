//! The world model: what a road and the vehicles on it are, shared by perception on the
//! vehicle and by the simulator, so the two cannot drift apart.
//!
//! - [`scenario`]: the three maps (intersection, roundabout, merge) with routes as arc-length
//!   paths and conflict points computed from the geometry; [`geometry`] under it; [`map_file`]:
//!   the routes of another network (a SUMO one) as a file.
//! - [`kinematics`]: 10 Hz longitudinal motion, time to a point, IDM, vehicle dimensions.
//! - [`scene`]: vehicles on routes and the scene frame (with per-human conflict data) they make.
//! - [`opponent`]: which human the AV interacts with when several are about; [`guard`]: the
//!   kinematic envelope around an AV's proposed action.
//! - [`game`]: how a human decides (the Bayesian non-cooperative game): the simulator's humans
//!   play it, and the Reasoner's style observer inverts it.
//! - [`population`]: who the humans are (their traits drawn from per-style distributions), with
//!   the seeded generator [`rng`] they are drawn with; [`style_filter`]: a human's style inferred
//!   from its motion by sampling that population.
//!
//! The meta-action to acceleration law is [`ipc_schema::MetaAction::acceleration_mps2`], beside the
//! payload that carries the action.
//!
//! Everything is deterministic: no clocks, no hash maps, randomness only from a seed.

#![forbid(unsafe_code)]

pub mod game;
pub mod geometry;
pub mod guard;
pub mod kinematics;
pub mod map_file;
pub mod opponent;
pub mod population;
pub mod rng;
pub mod scenario;
pub mod scene;
pub mod style_filter;

pub use opponent::{CRITICAL_DELTA_TTCP_S, opponent_of, select_opponent};
pub use scene::{Vehicle, scene_of};
