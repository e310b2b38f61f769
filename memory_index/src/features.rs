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
//! | 2 | delta TTCP = TTCP_HV - the AV's earliest arrival (positive: AV first) | s | [-20, 20] |
//! | 3 | AV minus HV distance to the conflict point | m | [-150, 150] |
//! | 4 | AV minus HV speed | m/s | [-30, 30] |
//!
//! The reference times both vehicles at their current acceleration, so an AV that brakes "never
//! arrives" and one at standstill the same: the query of a braking AV reads "the human goes
//! first", the memory answers SLOWER again, and the AV stays stopped after the human has waved it
//! through. Here the AV's time is its earliest arrival (FASTER's acceleration up to its speed
//! limit), which depends on where the AV is and how fast it goes, not on what it just chose; the
//! human's stays the reference's ([`FEATURES_VERSION`] 2).

use ipc_schema::{ConflictKind, HvIntent, MetaAction, SceneFrame, SchemaError};
use serde::{Deserialize, Serialize};

pub const SCENARIO_DIM: usize = 5;
/// The definition of the features a memory's records hold: 1 the reference's delta TTCP (each
/// vehicle at its current acceleration), 2 the AV's earliest arrival. Records of another
/// version describe other states and are not retrieved against.
pub const FEATURES_VERSION: u32 = 2;
/// The speed the AV's earliest arrival accelerates up to: the simulator's AV speed limit
/// (`sim::WorldConfig::av_speed_limit_mps` by default); an AV already faster keeps its speed.
pub const EARLIEST_ARRIVAL_SPEED_CAP_MPS: f64 = 8.0;
/// The reference's weights of the weighted Manhattan distance.
pub const REFERENCE_WEIGHTS: [f32; SCENARIO_DIM] = [10.0, 1.0, 1.0, 1.0, 1.0];
const CLIP: [(f32, f32); SCENARIO_DIM] = [
    (-1.0, 1.0),
    (-50.0, 150.0),
    (-20.0, 20.0),
    (-150.0, 150.0),
    (-30.0, 30.0),
];

/// How far apart layer 1 puts a state with the AV inside the conflict zone and one with the AV
/// before it, beyond any radius: a few metres of distance to the conflict point separate
/// waiting at the line from standing in the human's path, and with the distance weighted like
/// the other features records of an AV waiting 4 m back answered for an AV in the zone, which
/// then stopped there (every collision of 3,000 mixed episodes traced on 2026-12-21 ended with
/// the AV stopped or braking inside the zone). A memory's records are kept as they are; only
/// where they are measured from changes.
pub const ZONE_SIDE_SEPARATION: f32 = 1000.0;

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

/// When the AV can reach a point `distance_m` ahead at the earliest: accelerating at FASTER's
/// rate from `speed_mps` up to [`EARLIEST_ARRIVAL_SPEED_CAP_MPS`] (0 once past it).
pub fn earliest_arrival_s(distance_m: f64, speed_mps: f64) -> f64 {
    world_model::kinematics::time_to_point(
        distance_m,
        speed_mps,
        MetaAction::Faster.acceleration_mps2(),
        EARLIEST_ARRIVAL_SPEED_CAP_MPS,
    )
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
        // A record with any field corrupt is not read from at all: its distances alone would
        // say where the AV stands, and inside the zone a silent memory drives on.
        let recorded = [
            ("conflict_x_m", conflict.conflict_x_m),
            ("conflict_y_m", conflict.conflict_y_m),
            ("ego_ttcp_s", conflict.ego_ttcp_s),
            ("other_ttcp_s", conflict.other_ttcp_s),
            ("delta_ttcp_s", conflict.delta_ttcp_s),
        ];
        if let Some((feature, value)) = recorded.into_iter().find(|(_, v)| !v.is_finite()) {
            return Err(FeatureError::NotFinite { feature, value });
        }
        let raw = [
            ("instruction_sign", instruction_sign(intent) as f64),
            (
                "av_distance_to_conflict_m",
                conflict.ego_distance_to_conflict_m,
            ),
            (
                "delta_ttcp_s",
                conflict.other_ttcp_s
                    - earliest_arrival_s(conflict.ego_distance_to_conflict_m, scene.ego.speed_mps),
            ),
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

    /// Weighted Manhattan distance, plus [`ZONE_SIDE_SEPARATION`] between a state inside the
    /// conflict zone and one before it.
    pub fn distance(&self, other: &ScenarioFeatures, weights: &[f32; SCENARIO_DIM]) -> f32 {
        let (a, b) = (self.weighted(weights), other.weighted(weights));
        (0..SCENARIO_DIM).map(|k| (a[k] - b[k]).abs()).sum()
    }

    /// Each feature times its weight (the concatenated ablation's scenario part).
    pub fn scaled(&self, weights: &[f32; SCENARIO_DIM]) -> [f32; SCENARIO_DIM] {
        std::array::from_fn(|k| self.0[k] * weights[k])
    }

    /// Whether the AV is inside (or past) the conflict zone it shares with its opponent.
    pub fn av_in_zone(&self) -> bool {
        f64::from(self.0[1]) <= world_model::kinematics::CONFLICT_ZONE_HALF_M
    }

    /// The point layer 1 measures Manhattan distances between: each feature times its weight,
    /// the AV's distance shifted by [`ZONE_SIDE_SEPARATION`] inside the conflict zone.
    pub fn weighted(&self, weights: &[f32; SCENARIO_DIM]) -> [f32; SCENARIO_DIM] {
        let mut point = self.scaled(weights);
        if self.av_in_zone() {
            point[1] -= ZONE_SIDE_SEPARATION;
        }
        point
    }

    pub fn is_finite(&self) -> bool {
        self.0.iter().all(|x| x.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_earliest_arrival_accelerates_at_faster_up_to_the_cap() {
        // From standstill: 16 m at 2 m/s^2 is 4 s (reached at 8 m/s, the cap).
        assert!((earliest_arrival_s(16.0, 0.0) - 4.0).abs() < 1e-9);
        // At the cap: distance over speed.
        assert!((earliest_arrival_s(80.0, 8.0) - 10.0).abs() < 1e-9);
        // 4 m/s, 40 m: 2 s to reach 8 m/s over 12 m, then 28 m at 8 m/s.
        assert!((earliest_arrival_s(40.0, 4.0) - 5.5).abs() < 1e-9);
        // Faster than the cap: keeps its speed.
        assert!((earliest_arrival_s(50.0, 10.0) - 5.0).abs() < 1e-9);
        assert_eq!(earliest_arrival_s(-3.0, 5.0), 0.0);
        assert!(earliest_arrival_s(1e6, 0.0).is_finite());
    }

    /// The AV standing in the zone and the AV waiting 4 m back at its edge are never within a
    /// radius of each other; on one side of the edge distances are the weighted Manhattan ones.
    #[test]
    fn states_inside_the_zone_and_before_it_are_far_apart() {
        let at = |d: f32, speed_diff: f32| ScenarioFeatures([-1.0, d, 1.0, -20.0, speed_diff]);
        let w = &REFERENCE_WEIGHTS;
        let edge = world_model::kinematics::CONFLICT_ZONE_HALF_M as f32;
        assert!(at(edge, 0.0).av_in_zone() && !at(edge + 0.01, 0.0).av_in_zone());
        let across = at(1.0, -8.0).distance(&at(5.0, -8.0), w);
        assert!(
            (across - (4.0 + ZONE_SIDE_SEPARATION)).abs() < 1e-3,
            "{across}"
        );
        assert!((at(5.0, -8.0).distance(&at(9.0, -6.0), w) - 6.0).abs() < 1e-4);
        assert!((at(1.0, -8.0).distance(&at(-2.0, -8.0), w) - 3.0).abs() < 1e-4);
        // The tree's points give the same distances.
        let (a, b) = (at(1.0, -8.0).weighted(w), at(5.0, -8.0).weighted(w));
        let l1: f32 = (0..SCENARIO_DIM).map(|k| (a[k] - b[k]).abs()).sum();
        assert!((l1 - across).abs() < 1e-3);
    }
}
