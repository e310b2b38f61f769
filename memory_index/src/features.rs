//! The numeric scenario description S of a memory record, and the opponent it describes.
//!
//! The reference's vector is [instruction sign, AV distance to destination, delta TTCP clipped
//! to +-20 s, AV-HV difference of distance to destination, AV-HV speed difference] with
//! Manhattan weights [10, 1, 1, 1, 1]. Distances to the destination depend on the map, so here
//! every distance is measured to the conflict point the two vehicles share, which carries across
//! intersections, roundabouts and merges of any size:
//!
//! | index | feature | unit | clipped to |
//! |---|---|---|---|
//! | 0 | instruction sign: -1 yield, 0 none, +1 rush | - | - |
//! | 1 | AV distance to the conflict point | m | [-50, 150] |
//! | 2 | delta TTCP = TTCP_HV - TTCP_AV (positive: AV first) | s | [-20, 20] |
//! | 3 | AV minus HV distance to the conflict point | m | [-150, 150] |
//! | 4 | AV minus HV speed | m/s | [-30, 30] |

use ipc_schema::{ConflictKind, HvIntent, SceneFrame, SchemaError};
use serde::{Deserialize, Serialize};

pub const SCENARIO_DIM: usize = 5;
/// The reference's weights of the weighted Manhattan distance.
pub const REFERENCE_WEIGHTS: [f32; SCENARIO_DIM] = [10.0, 1.0, 1.0, 1.0, 1.0];
const CLIP: [(f32, f32); SCENARIO_DIM] = [
    (-1.0, 1.0),
    (-50.0, 150.0),
    (-20.0, 20.0),
    (-150.0, 150.0),
    (-30.0, 30.0),
];

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioFeatures(pub [f32; SCENARIO_DIM]);

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeatureError {
    #[error("scene: {0}")]
    Schema(#[from] SchemaError),
    #[error("scene has no vehicle at index {index} (it has {count})")]
    NoSuchVehicle { index: usize, count: usize },
    #[error("vehicle {vehicle_id} shares no conflict point with the AV")]
    NoConflict { vehicle_id: u32 },
    #[error("feature {feature} is not a number ({value})")]
    NotFinite { feature: &'static str, value: f64 },
}

/// -1 for yield, +1 for rush, 0 when the human said nothing understandable.
pub fn instruction_sign(intent: HvIntent) -> f32 {
    match intent {
        HvIntent::Yield => -1.0,
        HvIntent::Rush => 1.0,
        HvIntent::Unknown => 0.0,
    }
}

impl ScenarioFeatures {
    /// Features of the AV against `scene.others()[opponent]`.
    pub fn from_scene(
        scene: &SceneFrame,
        opponent: usize,
        intent: HvIntent,
    ) -> Result<Self, FeatureError> {
        let others = scene.others()?;
        let hv = others.get(opponent).ok_or(FeatureError::NoSuchVehicle {
            index: opponent,
            count: others.len(),
        })?;
        let conflict = scene.conflicts()?[opponent];
        if conflict.kind()? == ConflictKind::None {
            return Err(FeatureError::NoConflict {
                vehicle_id: hv.vehicle_id,
            });
        }
        let raw = [
            ("instruction_sign", instruction_sign(intent) as f64),
            (
                "av_distance_to_conflict_m",
                conflict.ego_distance_to_conflict_m,
            ),
            ("delta_ttcp_s", conflict.delta_ttcp_s),
            (
                "av_minus_hv_distance_to_conflict_m",
                conflict.ego_distance_to_conflict_m - conflict.other_distance_to_conflict_m,
            ),
            ("av_minus_hv_speed_mps", scene.ego.speed_mps - hv.speed_mps),
        ];
        let mut out = [0.0f32; SCENARIO_DIM];
        for (k, (name, value)) in raw.into_iter().enumerate() {
            if !value.is_finite() {
                return Err(FeatureError::NotFinite {
                    feature: name,
                    value,
                });
            }
            out[k] = (value as f32).clamp(CLIP[k].0, CLIP[k].1);
        }
        Ok(ScenarioFeatures(out))
    }

    /// Weighted Manhattan distance.
    pub fn distance(&self, other: &ScenarioFeatures, weights: &[f32; SCENARIO_DIM]) -> f32 {
        (0..SCENARIO_DIM)
            .map(|k| weights[k] * (self.0[k] - other.0[k]).abs())
            .sum()
    }

    pub fn weighted(&self, weights: &[f32; SCENARIO_DIM]) -> [f32; SCENARIO_DIM] {
        std::array::from_fn(|k| self.0[k] * weights[k])
    }

    pub fn is_finite(&self) -> bool {
        self.0.iter().all(|x| x.is_finite())
    }
}
