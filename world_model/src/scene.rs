//! Vehicles on their routes and the scene frame that describes them: what the simulator
//! publishes and what perception computes from its tracks, from the same code.

use crate::geometry::{OrientedRect, Pose};
use crate::kinematics::{self, CONFLICT_ZONE_HALF_M, VEHICLE_LENGTH_M, VEHICLE_WIDTH_M};
use crate::scenario::{ConflictPoint, Scenario};
use ipc_schema::{ConflictData, ConflictKind, DrivingStyle, SceneFrame, VehicleRole, VehicleState};

/// One vehicle on its route. In a scene the AV comes first.
#[derive(Clone, Debug)]
pub struct Vehicle {
    pub id: u32,
    pub role: VehicleRole,
    /// Ground truth for human drivers; `None` for the AV.
    pub style: Option<DrivingStyle>,
    pub route: usize,
    pub s_m: f64,
    pub speed_mps: f64,
    /// Acceleration realised in the last step.
    pub accel_mps2: f64,
    pub speed_limit_mps: f64,
    pub pose: Pose,
    /// False once the vehicle has left the map or was towed after a collision.
    pub active: bool,
}

impl Vehicle {
    pub fn footprint(&self) -> OrientedRect {
        OrientedRect {
            center: self.pose.position,
            heading_rad: self.pose.heading_rad,
            length_m: VEHICLE_LENGTH_M,
            width_m: VEHICLE_WIDTH_M,
        }
    }
}

/// A conflict between two vehicles that neither has cleared yet.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActiveConflict {
    /// Seen from the first vehicle of the query (`s_first` is on its route).
    pub point: ConflictPoint,
    pub index_in_pair: usize,
}

/// The first conflict between `va` and `vb` that neither has cleared, seen from `va`.
pub fn active_conflict_between(
    scenario: &Scenario,
    va: &Vehicle,
    vb: &Vehicle,
) -> Option<ActiveConflict> {
    if !va.active || !vb.active {
        return None;
    }
    scenario
        .pair(va.route, vb.route)
        .conflicts
        .iter()
        .enumerate()
        .find(|(_, c)| {
            va.s_m <= c.s_first + CONFLICT_ZONE_HALF_M
                && vb.s_m <= c.s_second + CONFLICT_ZONE_HALF_M
        })
        .map(|(index_in_pair, c)| ActiveConflict {
            point: *c,
            index_in_pair,
        })
}

/// Time for `veh` to reach arc length `s_target` at its current speed and acceleration.
pub fn time_to_reach(veh: &Vehicle, s_target: f64) -> f64 {
    kinematics::time_to_point(
        s_target - veh.s_m,
        veh.speed_mps,
        veh.accel_mps2,
        veh.speed_limit_mps,
    )
}

fn vehicle_state(scenario: &Scenario, veh: &Vehicle) -> VehicleState {
    let route = &scenario.routes[veh.route];
    let mut state = VehicleState::new(veh.id, veh.role, &route.name);
    state.arc_length_m = veh.s_m;
    state.distance_to_destination_m = route.path.length_m() - veh.s_m;
    state.position_x_m = veh.pose.position.x;
    state.position_y_m = veh.pose.position.y;
    state.heading_rad = veh.pose.heading_rad;
    state.speed_mps = veh.speed_mps;
    state.acceleration_mps2 = veh.accel_mps2;
    state.length_m = VEHICLE_LENGTH_M;
    state.width_m = VEHICLE_WIDTH_M;
    state
}

/// The scene frame of `vehicles` (the AV first) with the conflict data of each active human:
/// what the simulator publishes and what the perception service computes from its tracks.
pub fn scene_of(
    scenario: &Scenario,
    vehicles: &[Vehicle],
    sequence: u64,
    time_s: f64,
) -> SceneFrame {
    let Some((av, others)) = vehicles.split_first() else {
        return SceneFrame::new(scenario.kind, VehicleState::new(0, VehicleRole::Av, ""));
    };
    let mut scene = SceneFrame::new(scenario.kind, vehicle_state(scenario, av));
    scene.header.sequence = sequence;
    scene.header.stamp_ns = (time_s * 1e9).round() as u64;
    let mut candidates: Vec<(VehicleState, ConflictData)> = Vec::with_capacity(others.len());
    for other in others.iter().filter(|v| v.active) {
        let state = vehicle_state(scenario, other);
        let mut conflict = ConflictData::none(state.vehicle_id);
        if let Some(active) = active_conflict_between(scenario, av, other) {
            let cp = active.point;
            conflict.set_kind(cp.kind);
            conflict.conflict_x_m = cp.point.x;
            conflict.conflict_y_m = cp.point.y;
            conflict.ego_distance_to_conflict_m = cp.s_first - av.s_m;
            conflict.other_distance_to_conflict_m = cp.s_second - other.s_m;
            conflict.ego_ttcp_s = time_to_reach(av, cp.s_first);
            conflict.other_ttcp_s = time_to_reach(other, cp.s_second);
            conflict.delta_ttcp_s = conflict.other_ttcp_s - conflict.ego_ttcp_s;
        }
        candidates.push((state, conflict));
    }
    if candidates.len() > ipc_schema::MAX_OTHER_VEHICLES {
        // A full frame keeps the most relevant humans, not the first ones (the lowest station
        // ids, so 16 invented vehicles would hide every real one): those in conflict with the
        // ego first, the soonest at their conflict point first; then the nearest.
        let ego = (av.pose.position.x, av.pose.position.y);
        let relevance = |(state, conflict): &(VehicleState, ConflictData)| {
            if conflict.kind() != Ok(ConflictKind::None) {
                (0, conflict.other_ttcp_s)
            } else {
                let (dx, dy) = (state.position_x_m - ego.0, state.position_y_m - ego.1);
                (1, dx.hypot(dy))
            }
        };
        candidates.sort_by(|a, b| {
            let (ka, kb) = (relevance(a), relevance(b));
            ka.0.cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
        });
        candidates.truncate(ipc_schema::MAX_OTHER_VEHICLES);
    }
    for (state, conflict) in candidates {
        if scene.push_other(state, conflict).is_err() {
            break;
        }
    }
    scene
}
