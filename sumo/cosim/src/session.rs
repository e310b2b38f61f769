//! One SUMO process as co-simulation drives it: the vehicles it reports, tracked on our
//! routes, and the AV it is told to move.

use crate::CosimError;
use crate::files::NetworkFacts;
use crate::network::{LaneCache, route_of};
use crate::sumo::SumoProcess;
use ipc_schema::{DrivingStyle, ScenarioKind, VehicleRole};
use sim::world::CollisionEvent;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;
use traci::{Client, Domain, Subscription, Value, var};
use world_model::geometry::{Pose, Vec2};
use world_model::scenario::{Route, Scenario};
use world_model::scene::Vehicle;

/// The answer to a simulation subscription (its command 0xdb plus 0x10).
const SIMULATION_ANSWER: u8 = 0xeb;
/// The answer to a vehicle subscription (0xd4 plus 0x10).
const VEHICLE_ANSWER: u8 = 0xe4;

const VEHICLE_VARIABLES: [u8; 5] = [
    var::POSITION,
    var::SPEED,
    var::ACCELERATION,
    var::ANGLE,
    var::ALLOWED_SPEED,
];

/// A SUMO vehicle as we track it.
pub(crate) struct Tracked {
    pub(crate) sumo_id: String,
    pub(crate) route: usize,
    length_m: f64,
    pub(crate) vehicle: Vehicle,
}

pub(crate) struct Session {
    pub(crate) client: Client,
    pub(crate) process: SumoProcess,
    lanes: LaneCache,
    pub(crate) routes: Vec<Route>,
    route_of_edges: BTreeMap<Vec<String>, usize>,
    pub(crate) scenario: Arc<Scenario>,
    pub(crate) kind: Option<ScenarioKind>,
    facts: NetworkFacts,
    av_id: String,
    pub(crate) av: Option<Tracked>,
    pub(crate) humans: Vec<Tracked>,
    dt_s: f64,
    av_limit_mps: f64,
    pub(crate) steps: u64,
    /// SUMO has no vehicle left to run or to insert: its simulation is over.
    pub(crate) ended: bool,
}

fn style_of(vehicle_type: &str) -> DrivingStyle {
    let t = vehicle_type.to_ascii_lowercase();
    if t.contains("aggressive") {
        DrivingStyle::Aggressive
    } else if t.contains("conservative") {
        DrivingStyle::Conservative
    } else {
        DrivingStyle::General
    }
}

fn answer(what: &str, value: &Value) -> CosimError {
    CosimError::Answer {
        what: what.to_string(),
        detail: format!("a {}", value.type_name()),
    }
}

impl Session {
    /// A session on a started SUMO: departures, arrivals, collisions and the vehicles still
    /// to come subscribed.
    pub(crate) fn open(
        process: SumoProcess,
        mut client: Client,
        facts: NetworkFacts,
        plan: &crate::CosimPlan,
    ) -> Result<Session, CosimError> {
        client.subscribe(
            Domain::Simulation,
            "",
            &[
                var::DEPARTED_VEHICLES_IDS,
                var::ARRIVED_VEHICLES_IDS,
                var::COLLIDING_VEHICLES_IDS,
                var::MIN_EXPECTED_VEHICLES,
            ],
        )?;
        Ok(Session {
            client,
            process,
            lanes: LaneCache::default(),
            routes: Vec::new(),
            route_of_edges: BTreeMap::new(),
            scenario: Arc::new(Scenario::from_routes(
                ScenarioKind::Intersection,
                Vec::new(),
            )),
            kind: plan.kind,
            facts,
            av_id: plan.av_id.clone(),
            av: None,
            humans: Vec::new(),
            dt_s: plan.world.dt_s,
            av_limit_mps: plan.world.av_speed_limit_mps,
            steps: 0,
            ended: false,
        })
    }

    /// A TraCI failure, told as SUMO's exit when SUMO is what went away.
    fn failed(&mut self, error: traci::TraciError) -> CosimError {
        std::thread::sleep(Duration::from_millis(50));
        match self.process.exit_status() {
            Some(status) => CosimError::SumoExited {
                status,
                output: self.process.output_tail(),
            },
            None => CosimError::Traci(error),
        }
    }

    fn get(&mut self, variable: u8, id: &str) -> Result<Value, CosimError> {
        let got = self.client.get(Domain::Vehicle, variable, id);
        got.map_err(|e| self.failed(e))
    }

    fn route_index(&mut self, edges: Vec<String>) -> Result<usize, CosimError> {
        if let Some(index) = self.route_of_edges.get(&edges) {
            return Ok(*index);
        }
        let geometry = self.lanes.route_geometry(&mut self.client, &edges)?;
        let route = route_of(edges.join(" "), &geometry)?;
        self.routes.push(route);
        let index = self.routes.len() - 1;
        self.route_of_edges.insert(edges, index);
        let kind = self.kind.unwrap_or(ScenarioKind::Intersection);
        self.scenario = Arc::new(Scenario::from_routes(kind, self.routes.clone()));
        Ok(index)
    }

    /// Starts tracking a vehicle that departed; the AV is handed to our policy.
    fn admit(&mut self, id: &str) -> Result<(), CosimError> {
        let edges = self.get(var::EDGES, id)?;
        let edges = edges
            .as_str_list()
            .ok_or_else(|| answer(&format!("route of {id}"), &edges))?
            .to_vec();
        let is_av = id == self.av_id;
        if is_av && self.kind.is_none() {
            self.kind = Some(self.facts.kind_of(&edges));
        }
        let route = self.route_index(edges)?;
        if is_av {
            let kind = self.kind.unwrap_or(ScenarioKind::Intersection);
            self.scenario = Arc::new(Scenario::from_routes(kind, self.routes.clone()));
        }
        let vehicle_type = self.get(var::TYPE, id)?;
        let length = self.get(var::LENGTH, id)?;
        let length_m = length
            .as_f64()
            .unwrap_or(world_model::kinematics::VEHICLE_LENGTH_M);
        let sub = self
            .client
            .subscribe(Domain::Vehicle, id, &VEHICLE_VARIABLES);
        let sub = sub.map_err(|e| self.failed(e))?;
        if is_av {
            // SUMO's own control of the AV off: no safe speed, no right of way, no limits
            // of its own, no lane changes; it drives the speed it is given.
            for (variable, mode) in [(var::SPEED_MODE, 0), (var::LANE_CHANGE_MODE, 0)] {
                let set = self
                    .client
                    .set(Domain::Vehicle, variable, id, &Value::Int(mode));
                set.map_err(|e| self.failed(e))?;
            }
        }
        let mut tracked = Tracked {
            sumo_id: id.to_string(),
            route,
            length_m,
            vehicle: Vehicle {
                id: 0,
                role: if is_av {
                    VehicleRole::Av
                } else {
                    VehicleRole::Hv
                },
                style: (!is_av).then(|| style_of(vehicle_type.as_str().unwrap_or_default())),
                route,
                s_m: 0.0,
                speed_mps: 0.0,
                accel_mps2: 0.0,
                speed_limit_mps: self.av_limit_mps,
                pose: Pose::default(),
                active: true,
            },
        };
        update_tracked(&mut tracked, &sub);
        tracked.vehicle.s_m = self.routes[route]
            .path
            .project(tracked.vehicle.pose.position)
            .0;
        if is_av {
            self.av = Some(tracked);
        } else {
            self.humans.push(tracked);
        }
        Ok(())
    }

    /// One SUMO step: departures, arrivals, every vehicle's new state, and the AV's
    /// collisions and those among humans.
    pub(crate) fn step(&mut self) -> Result<Vec<CollisionEvent>, CosimError> {
        let subs = self.client.step(0.0);
        let subs = subs.map_err(|e| self.failed(e))?;
        self.steps += 1;
        let list = |sub: Option<&Subscription>, variable| -> Vec<String> {
            sub.and_then(|s| s.value(variable))
                .and_then(Value::as_str_list)
                .map(<[String]>::to_vec)
                .unwrap_or_default()
        };
        let simulation = subs.iter().find(|s| s.domain_response == SIMULATION_ANSWER);
        let departed = list(simulation, var::DEPARTED_VEHICLES_IDS);
        let arrived = list(simulation, var::ARRIVED_VEHICLES_IDS);
        let colliding = list(simulation, var::COLLIDING_VEHICLES_IDS);
        self.ended = simulation
            .and_then(|s| s.value(var::MIN_EXPECTED_VEHICLES))
            .is_some_and(|v| matches!(v, Value::Int(0)));
        for sub in subs.iter().filter(|s| s.domain_response == VEHICLE_ANSWER) {
            if let Some(t) = self.tracked_mut(&sub.object_id) {
                update_tracked(t, sub);
            }
        }
        let routes = &self.routes;
        for t in self.av.iter_mut().chain(self.humans.iter_mut()) {
            refresh_arc_length(routes, t);
            if arrived.contains(&t.sumo_id) {
                t.vehicle.active = false;
                if t.vehicle.role == VehicleRole::Av {
                    // Off the end of its route: past its exit.
                    t.vehicle.s_m = t.vehicle.s_m.max(routes[t.route].path.length_m());
                }
            }
        }
        for id in departed {
            self.admit(&id)?;
        }
        Ok(self.collisions(&colliding))
    }

    fn tracked_mut(&mut self, id: &str) -> Option<&mut Tracked> {
        self.av
            .iter_mut()
            .chain(self.humans.iter_mut())
            .find(|t| t.sumo_id == id)
    }

    /// SUMO's colliding vehicles as events: the AV with the nearest other one, then the
    /// humans among themselves in pairs.
    fn collisions(&self, colliding: &[String]) -> Vec<CollisionEvent> {
        let index = |id: &String| self.humans.iter().position(|h| &h.sumo_id == id);
        let mut humans: Vec<usize> = colliding.iter().filter_map(index).collect();
        let mut events = Vec::new();
        if let Some(av) = &self.av
            && colliding.contains(&av.sumo_id)
        {
            let at = av.vehicle.pose.position;
            let nearest = humans.iter().copied().min_by(|a, b| {
                let d = |h: usize| self.humans[h].vehicle.pose.position.distance(at);
                d(*a).total_cmp(&d(*b))
            });
            if let Some(h) = nearest {
                humans.retain(|x| *x != h);
                events.push(CollisionEvent {
                    time_s: 0.0,
                    first_id: 0,
                    second_id: (h + 1) as u32,
                });
            }
        }
        for pair in humans.chunks(2) {
            if let [a, b] = pair {
                events.push(CollisionEvent {
                    time_s: 0.0,
                    first_id: (*a + 1) as u32,
                    second_id: (*b + 1) as u32,
                });
            }
        }
        events
    }

    /// The vehicles as the world holds them: the AV first, each human at its index.
    pub(crate) fn vehicles(&self) -> Vec<Vehicle> {
        self.av
            .iter()
            .chain(self.humans.iter())
            .enumerate()
            .map(|(i, t)| Vehicle {
                id: i as u32,
                ..t.vehicle.clone()
            })
            .collect()
    }

    /// Gives the AV the speed our policy's acceleration reaches in one step.
    pub(crate) fn drive_av(&mut self, accel_mps2: f64) -> Result<(), CosimError> {
        let Some(av) = &self.av else {
            return Ok(());
        };
        if !av.vehicle.active {
            return Ok(());
        }
        let speed = (av.vehicle.speed_mps + accel_mps2 * self.dt_s).clamp(0.0, self.av_limit_mps);
        let id = av.sumo_id.clone();
        let set = self
            .client
            .set(Domain::Vehicle, var::SPEED, &id, &Value::Double(speed));
        set.map_err(|e| self.failed(e))
    }
}

/// A vehicle's state from its subscription: SUMO gives the front bumper's middle and a
/// compass angle; ours is the centre and a mathematical heading.
fn update_tracked(t: &mut Tracked, sub: &Subscription) {
    let v = &mut t.vehicle;
    if let Some((x, y)) = sub.value(var::POSITION).and_then(Value::as_position) {
        let heading = sub
            .value(var::ANGLE)
            .and_then(Value::as_f64)
            .map_or(v.pose.heading_rad, |deg| (90.0 - deg).to_radians());
        let front = Vec2::new(x, y);
        v.pose = Pose {
            position: front.minus(Vec2::from_angle(heading).scale(0.5 * t.length_m)),
            heading_rad: heading,
        };
    }
    if let Some(speed) = sub.value(var::SPEED).and_then(Value::as_f64) {
        v.speed_mps = speed.max(0.0);
    }
    if let Some(accel) = sub.value(var::ACCELERATION).and_then(Value::as_f64) {
        v.accel_mps2 = accel;
    }
    if v.role == VehicleRole::Hv
        && let Some(limit) = sub.value(var::ALLOWED_SPEED).and_then(Value::as_f64)
    {
        v.speed_limit_mps = limit.max(0.1);
    }
}

/// The arc length from the position, searched just around where the vehicle was (a route
/// that comes back near itself would otherwise jump).
fn refresh_arc_length(routes: &[Route], t: &mut Tracked) {
    if !t.vehicle.active {
        return;
    }
    let path = &routes[t.route].path;
    let reach = t.vehicle.speed_mps.max(1.0) * 1.0 + 2.0;
    let (s, _) = path.project_between(
        t.vehicle.pose.position,
        t.vehicle.s_m - 1.0,
        t.vehicle.s_m + reach,
    );
    t.vehicle.s_m = s;
}
