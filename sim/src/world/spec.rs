//! What a world is made from and what it reports: the episode's specification (replayed
//! exactly from it), its errors, and the events of a step.

use ipc_schema::{DrivingStyle, HvIntent, ScenarioKind};
use serde::{Deserialize, Serialize};

/// Initial state of one vehicle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VehicleSpec {
    pub route: String,
    pub start_s_m: f64,
    pub start_speed_mps: f64,
    /// It enters the world this long after the episode starts (absent from older files: at
    /// once); until then it is nowhere.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub enter_after_s: f64,
    /// A human driven by a script instead of a model (`crate::script`); absent from drawn
    /// episodes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub script: Option<crate::script::HumanScript>,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// Everything needed to replay an episode exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSpec {
    pub scenario: ScenarioKind,
    /// Seed of the episode's own random streams (speech phrasing).
    pub seed: u64,
    pub av: VehicleSpec,
    pub hvs: Vec<(VehicleSpec, DrivingStyle)>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("scenario {scenario} has no route named {route:?}")]
    UnknownRoute {
        scenario: ScenarioKind,
        route: String,
    },
    #[error("vehicle {vehicle}: {what} must be finite and non-negative, got {value}")]
    BadInitialState {
        vehicle: usize,
        what: &'static str,
        value: f64,
    },
    #[error("too many human drivers: {count} (at most {max})")]
    TooManyVehicles { count: usize, max: usize },
    #[error("world config: {0}")]
    BadConfig(String),
}

/// Something a human driver said.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InstructionEvent {
    pub step: u32,
    pub time_s: f64,
    pub vehicle_id: u32,
    /// What the rule that made the human speak meant (ground truth).
    pub intent: HvIntent,
    pub text: String,
}

/// A collision seen in the last step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CollisionEvent {
    pub time_s: f64,
    pub first_id: u32,
    pub second_id: u32,
}
