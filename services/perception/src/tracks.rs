//! Perception: CAM reports become tracks on the scenario's routes, tracks become scene frames
//! with conflict data (the same [`world_model::scene_of`] the simulator uses).
//!
//! A CAM carries position, heading, speed and turn signal but not the route, so each vehicle
//! is matched to the route whose lane it is in, whose direction it drives, and whose turn its
//! signal announces (no signal: straight on). Between CAMs the tracks are dead-reckoned along
//! their routes, so scenes can be published faster than CAMs arrive.

use ipc_schema::{ScenarioKind, SceneFrame, VehicleRole};
use std::collections::BTreeMap;
use std::sync::Arc;
use v2v::cam::{CamReport, TurnSignal};
use v2v::geo::{LocalFrame, map_heading_rad};
use world_model::Vehicle;
use world_model::geometry::Vec2;
use world_model::scenario::{Scenario, Turn};

/// A vehicle further than this from every lane centre is off the map.
const MAX_LANE_OFFSET_M: f64 = 2.0;
/// A vehicle whose heading differs more than this from the lane's drives another way.
const MAX_HEADING_ERROR_RAD: f64 = 0.8;
/// Score of a route whose turn is not the one the signal announces (metres-equivalent).
const TURN_MISMATCH_PENALTY: f64 = 5.0;
/// Bonus of the route a track is already on, so matching does not flicker.
const CURRENT_ROUTE_BONUS: f64 = 0.5;
/// A CAM further than this from where its station's last CAM, driven on, puts it (plus what
/// an unannounced [`PLAUSIBLE_ACCEL_MPS2`] could add since) is implausible: a forged CAM of a
/// tracked station, or a recording replayed one 65.5 s wrap of generationDeltaTime later.
const PLAUSIBLE_POSITION_ERROR_M: f64 = 3.0;
/// More than any car brakes or accelerates.
const PLAUSIBLE_ACCEL_MPS2: f64 = 10.0;
/// No road vehicle is faster (250 km/h).
const MAX_PLAUSIBLE_SPEED_MPS: f64 = 70.0;
/// A station implausible this many CAMs in a row is tracked anew from them: its track was the
/// wrong one (a GNSS jump, or a forged first CAM), and the real vehicle keeps sending.
const RETRACK_AFTER: u32 = 5;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PerceptionSettings {
    pub scenario: ScenarioKind,
    /// The AV's own CAM station id.
    pub ego_station_id: u32,
    /// Speed limit the AV plans with, for its time to the conflict point.
    pub ego_speed_limit_mps: f64,
    /// The road's speed limit, which perception assumes for humans (it cannot know theirs).
    pub road_speed_limit_mps: f64,
    /// A track without a CAM for this long is dropped.
    pub track_timeout_ns: u64,
}

#[derive(Clone, Debug)]
struct Track {
    vehicle: Vehicle,
    /// Monotonic time the state refers to.
    at_ns: u64,
    /// Monotonic time the last CAM arrived.
    received_ns: u64,
    /// Monotonic time the last CAM's data was taken (arrival less the CAM's age).
    measured_ns: u64,
    /// The vehicle as its last accepted CAM said, at `measured_ns`.
    measured: Vehicle,
    /// Implausible CAMs in a row since the last accepted one.
    implausible: u32,
    turn_signal: TurnSignal,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    #[error(
        "station {station}: position ({x_m:.1}, {y_m:.1}) m is on no lane of the {scenario} map"
    )]
    OffMap {
        station: u32,
        x_m: f64,
        y_m: f64,
        scenario: ScenarioKind,
    },
    #[error("station {0}: CAM without speed or heading")]
    Incomplete(u32),
    #[error("station {station}: implausible CAM ({why})")]
    Implausible { station: u32, why: String },
}

pub struct Perception {
    settings: PerceptionSettings,
    scenario: Arc<Scenario>,
    frame: LocalFrame,
    tracks: BTreeMap<u32, Track>,
}

fn turn_of(signal: TurnSignal) -> Turn {
    match signal {
        TurnSignal::None => Turn::Straight,
        TurnSignal::Left => Turn::Left,
        TurnSignal::Right => Turn::Right,
    }
}

impl Perception {
    pub fn new(settings: PerceptionSettings, frame: LocalFrame) -> Self {
        Self {
            scenario: Scenario::get(settings.scenario),
            settings,
            frame,
            tracks: BTreeMap::new(),
        }
    }

    /// The same perception on another map: the routes of a network the simulator does not
    /// know (`[map] routes_file`).
    pub fn on_map(mut self, scenario: Arc<Scenario>) -> Self {
        self.scenario = scenario;
        self
    }

    pub fn track_count(&self) -> usize {
        self.tracks.len()
    }

    /// Latest CAM arrival time over every track.
    pub fn last_received_ns(&self) -> Option<u64> {
        self.tracks.values().map(|t| t.received_ns).max()
    }

    /// The route, arc length and lane offset that fit a position and heading best.
    fn match_route(
        &self,
        position: Vec2,
        heading_rad: f64,
        signal: TurnSignal,
        current: Option<usize>,
    ) -> Option<(usize, f64)> {
        let wanted_turn = turn_of(signal);
        let mut best: Option<(usize, f64, f64)> = None;
        for (index, route) in self.scenario.routes.iter().enumerate() {
            let (s_m, offset_m) = route.path.project(position);
            if offset_m > MAX_LANE_OFFSET_M {
                continue;
            }
            let heading_error =
                world_model::geometry::wrap_angle(route.path.heading_at(s_m) - heading_rad).abs();
            if heading_error > MAX_HEADING_ERROR_RAD {
                continue;
            }
            let mut score = offset_m + heading_error;
            if route.turn != wanted_turn {
                score += TURN_MISMATCH_PENALTY;
            }
            if Some(index) == current {
                score -= CURRENT_ROUTE_BONUS;
            }
            if best.is_none_or(|(_, _, b)| score < b) {
                best = Some((index, s_m, score));
            }
        }
        best.map(|(index, s_m, _)| (index, s_m))
    }

    /// Takes in one CAM received at monotonic time `received_ns`, `age_ns` after its data
    /// was taken (from its generation time).
    pub fn ingest(
        &mut self,
        report: &CamReport,
        received_ns: u64,
        age_ns: u64,
    ) -> Result<(), TrackError> {
        let station = report.station_id;
        let (Some(speed_mps), Some(heading_deg)) = (report.speed_mps, report.heading_deg) else {
            return Err(TrackError::Incomplete(station));
        };
        let (x_m, y_m) = self.frame.to_map(report.latitude_deg, report.longitude_deg);
        let previous = self.tracks.get(&station);
        let signal = report
            .turn_signal
            .or(previous.map(|t| t.turn_signal))
            .unwrap_or(TurnSignal::None);
        let heading_rad = map_heading_rad(heading_deg);
        let position = Vec2 { x: x_m, y: y_m };
        let Some((route, s_m)) = self.match_route(
            position,
            heading_rad,
            signal,
            previous.map(|t| t.vehicle.route),
        ) else {
            return Err(TrackError::OffMap {
                station,
                x_m,
                y_m,
                scenario: self.settings.scenario,
            });
        };
        if !speed_mps.is_finite() || speed_mps > MAX_PLAUSIBLE_SPEED_MPS {
            return Err(TrackError::Implausible {
                station,
                why: format!("speed {speed_mps:.1} m/s"),
            });
        }
        let is_ego = station == self.settings.ego_station_id;
        let speed_limit_mps = if is_ego {
            self.settings.ego_speed_limit_mps
        } else {
            self.settings.road_speed_limit_mps
        }
        .max(speed_mps);
        let path = &self.scenario.routes[route].path;
        let vehicle = Vehicle {
            id: station,
            role: if is_ego {
                VehicleRole::Av
            } else {
                VehicleRole::Hv
            },
            style: None,
            route,
            s_m,
            speed_mps,
            accel_mps2: report.longitudinal_accel_mps2.unwrap_or(0.0),
            speed_limit_mps,
            pose: path.pose_at(s_m),
            active: s_m < path.length_m(),
        };
        let measured_ns = received_ns.saturating_sub(age_ns).max(1);
        let implausible = self.plausible(station, position, speed_mps, measured_ns)?;
        self.tracks.insert(
            station,
            Track {
                measured: vehicle.clone(),
                vehicle,
                at_ns: received_ns,
                received_ns,
                measured_ns,
                implausible,
                turn_signal: signal,
            },
        );
        Ok(())
    }

    /// The error when a CAM of `station` cannot be the vehicle its track follows, unless it
    /// has been so [`RETRACK_AFTER`] times in a row; else the track's new count of
    /// implausible CAMs in a row (0).
    fn plausible(
        &mut self,
        station: u32,
        position: Vec2,
        speed_mps: f64,
        measured_ns: u64,
    ) -> Result<u32, TrackError> {
        let Some(track) = self.tracks.get(&station) else {
            return Ok(0);
        };
        let Some(why) = self.implausibility(track, position, speed_mps, measured_ns) else {
            return Ok(0);
        };
        if track.implausible + 1 >= RETRACK_AFTER {
            tracing::warn!(
                "station {station}: {RETRACK_AFTER} implausible CAMs in a row ({why}): tracked anew from them"
            );
            return Ok(0);
        }
        if let Some(t) = self.tracks.get_mut(&station) {
            t.implausible += 1;
        }
        Err(TrackError::Implausible { station, why })
    }

    /// Why a CAM at `position` and `speed_mps`, measured at `measured_ns`, cannot be the
    /// vehicle `track` follows (`None` when it can).
    fn implausibility(
        &self,
        track: &Track,
        position: Vec2,
        speed_mps: f64,
        measured_ns: u64,
    ) -> Option<String> {
        let dt_s = measured_ns.saturating_sub(track.measured_ns) as f64 * 1e-9;
        let last = &track.measured;
        let (mut s_m, mut v) = (last.s_m, last.speed_mps);
        world_model::kinematics::advance(
            &mut s_m,
            &mut v,
            last.accel_mps2,
            last.speed_limit_mps,
            dt_s,
        );
        let expected = self.scenario.routes[last.route].path.pose_at(s_m).position;
        let jump_m = (position.x - expected.x).hypot(position.y - expected.y);
        let allowed_m = PLAUSIBLE_POSITION_ERROR_M + 0.5 * PLAUSIBLE_ACCEL_MPS2 * dt_s * dt_s;
        let allowed_mps = 1.0 + PLAUSIBLE_ACCEL_MPS2 * dt_s;
        if jump_m > allowed_m {
            Some(format!(
                "{jump_m:.1} m from where its last CAM puts it {dt_s:.2} s later (at most {allowed_m:.1})"
            ))
        } else if (speed_mps - v).abs() > allowed_mps {
            Some(format!(
                "speed {speed_mps:.1} m/s, {v:.1} expected {dt_s:.2} s after its last CAM"
            ))
        } else {
            None
        }
    }

    /// The scene at monotonic time `now_ns`: tracks dead-reckoned to it, the ego first.
    /// `None` until the ego itself has been heard from.
    pub fn scene(&mut self, now_ns: u64, sequence: u64) -> Option<SceneFrame> {
        let timeout = self.settings.track_timeout_ns;
        self.tracks
            .retain(|_, t| now_ns.saturating_sub(t.received_ns) <= timeout);
        for track in self.tracks.values_mut() {
            let dt_s = now_ns.saturating_sub(track.at_ns) as f64 * 1e-9;
            let v = &mut track.vehicle;
            let path = &self.scenario.routes[v.route].path;
            let mut speed = v.speed_mps;
            world_model::kinematics::advance(
                &mut v.s_m,
                &mut speed,
                v.accel_mps2,
                v.speed_limit_mps,
                dt_s,
            );
            v.speed_mps = speed;
            v.pose = path.pose_at(v.s_m);
            v.active = v.s_m < path.length_m() || v.role == VehicleRole::Av;
            track.at_ns = now_ns;
        }
        let ego = self
            .tracks
            .get(&self.settings.ego_station_id)?
            .vehicle
            .clone();
        let mut vehicles = Vec::with_capacity(self.tracks.len());
        vehicles.push(ego);
        vehicles.extend(
            self.tracks
                .values()
                .filter(|t| t.vehicle.id != self.settings.ego_station_id)
                .map(|t| t.vehicle.clone()),
        );
        let mut scene = world_model::scene_of(&self.scenario, &vehicles, sequence, 0.0);
        scene.header.stamp_ns = now_ns;
        // The scene is "now"; what it says of each vehicle is as old as its last CAM.
        let measured = |id: u32| self.tracks.get(&id).map_or(1, |t| t.measured_ns);
        scene.ego.measured_at_ns = measured(scene.ego.vehicle_id);
        if let Ok(others) = scene.others_mut() {
            for other in others {
                other.measured_at_ns = measured(other.vehicle_id);
            }
        }
        Some(scene)
    }
}
