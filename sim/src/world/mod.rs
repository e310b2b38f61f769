//! The simulated world: one AV and its human-driven neighbours moving along their routes.

mod external;
mod humans;
mod scripted;
mod spec;

pub use spec::{CollisionEvent, EpisodeSpec, InstructionEvent, SimError, VehicleSpec};

use crate::config::WorldConfig;
use crate::rng::Rng;
use crate::speech::{InstructionSource, SpeechSituation};
use ipc_schema::{DrivingStyle, HvIntent, MetaAction, ScenarioKind, SceneFrame, VehicleRole};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use world_model::game::{self, Player, StyleParams};
use world_model::kinematics::{self, CONFLICT_ZONE_HALF_M, STOPPED_SPEED_MPS, VEHICLE_LENGTH_M};
use world_model::scenario::Scenario;
use world_model::scene::{
    ActiveConflict, Vehicle, active_conflict_between, scene_of, time_to_reach,
};

/// A vehicle whose front is within this distance past its stop line still counts as at it.
pub const STOP_LINE_SLACK_M: f64 = 0.5;

/// A human with no conflict left accelerates at this rate up to its target speed.
pub const HV_FREE_ACCEL_MPS2: f64 = 2.0;

/// True once a vehicle at arc length `s_m` has its front in the conflict zone around
/// `conflict_s`: a human then clears the zone, and a careful AV treats it as coming through.
pub fn committed_to_conflict(s_m: f64, conflict_s: f64) -> bool {
    s_m + 0.5 * VEHICLE_LENGTH_M >= conflict_s - CONFLICT_ZONE_HALF_M
}

/// What the AV is told to do for one step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AvCommand {
    Meta(MetaAction),
    /// Continuous acceleration, clamped to the AV's limits.
    Acceleration(f64),
}

#[derive(Clone, Debug, Default)]
struct SpeechState {
    intent: Option<HvIntent>,
}

pub struct World {
    scenario: Arc<Scenario>,
    config: WorldConfig,
    vehicles: Vec<Vehicle>,
    step: u32,
    speech: Vec<SpeechState>,
    speech_source: Box<dyn InstructionSource>,
    speech_rng: Rng,
    /// Draws of boundedly rational humans (own stream: they never disturb the others).
    choice_rng: Rng,
    new_instructions: Vec<InstructionEvent>,
    new_collisions: Vec<CollisionEvent>,
    hv_accel_buffer: Vec<f64>,
    /// Per vehicle, the acceleration each style (in [`DrivingStyle::ALL`] order) would have
    /// produced in the last step; kept only when the config asks for it.
    counterfactual_accels_mps2: Option<Vec<[f64; 3]>>,
    /// Per vehicle, the drawn human of a `mixed` population (`None`: the AV, and every human
    /// of the reference population).
    mixed: Vec<Option<humans::MixedHuman>>,
    /// Per vehicle, when it enters (`None`: it has entered).
    entering_at_s: Vec<Option<f64>>,
    /// Per vehicle, the script a scripted human follows (`None`: a model decides).
    scripts: Vec<Option<crate::script::HumanScript>>,
}

/// Vehicle `index` (the AV when `style` is `None`) at its start on its route, after checking
/// the route exists in the scenario `kind` and the initial state is finite and non-negative.
fn initial_vehicle(
    scenario: &Scenario,
    kind: ScenarioKind,
    config: &WorldConfig,
    index: usize,
    vspec: &VehicleSpec,
    style: Option<DrivingStyle>,
) -> Result<Vehicle, SimError> {
    let route = scenario
        .route_index(&vspec.route)
        .ok_or_else(|| SimError::UnknownRoute {
            scenario: kind,
            route: vspec.route.clone(),
        })?;
    for (what, value) in [
        ("start_s_m", vspec.start_s_m),
        ("start_speed_mps", vspec.start_speed_mps),
        ("enter_after_s", vspec.enter_after_s),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(SimError::BadInitialState {
                vehicle: index,
                what,
                value,
            });
        }
    }
    let speed_limit_mps = match style {
        None => config.av_speed_limit_mps,
        Some(style) => config.game.style(style).target_speed_mps,
    };
    Ok(Vehicle {
        id: index as u32,
        role: if style.is_none() {
            VehicleRole::Av
        } else {
            VehicleRole::Hv
        },
        style,
        route,
        s_m: vspec.start_s_m,
        // Drawn speeds reach 9 m/s (the reference's range); nobody starts above
        // their own limit (8 m/s for the AV and conservative humans).
        speed_mps: vspec.start_speed_mps.min(speed_limit_mps),
        accel_mps2: 0.0,
        speed_limit_mps,
        pose: scenario.routes[route].path.pose_at(vspec.start_s_m),
        active: vspec.enter_after_s <= 0.0,
    })
}

impl World {
    pub fn new(
        spec: &EpisodeSpec,
        config: WorldConfig,
        speech_source: Box<dyn InstructionSource>,
    ) -> Result<World, SimError> {
        if !(config.dt_s > 0.0 && config.dt_s.is_finite()) {
            return Err(SimError::BadConfig(format!(
                "dt_s must be positive, got {}",
                config.dt_s
            )));
        }
        if spec.hvs.len() > ipc_schema::MAX_OTHER_VEHICLES {
            return Err(SimError::TooManyVehicles {
                count: spec.hvs.len(),
                max: ipc_schema::MAX_OTHER_VEHICLES,
            });
        }
        let scenario = Scenario::get(spec.scenario);
        let mut vehicles = Vec::with_capacity(1 + spec.hvs.len());
        let all =
            std::iter::once((&spec.av, None)).chain(spec.hvs.iter().map(|(v, s)| (v, Some(*s))));
        for (index, (vspec, style)) in all.enumerate() {
            vehicles.push(initial_vehicle(
                &scenario,
                spec.scenario,
                &config,
                index,
                vspec,
                style,
            )?);
        }
        let mixed = humans::draw_mixed(spec, &config, &mut vehicles);
        let (scripts, mixed) = scripted::scripts_of(spec, &mut vehicles, mixed)?;

        let entering_at_s: Vec<Option<f64>> = std::iter::once(&spec.av)
            .chain(spec.hvs.iter().map(|(v, _)| v))
            .map(|v| (v.enter_after_s > 0.0).then_some(v.enter_after_s))
            .collect();
        let n = vehicles.len();
        let counterfactual_accels_mps2 = config.keep_counterfactuals.then(|| vec![[0.0; 3]; n]);
        Ok(World {
            scenario,
            config,
            vehicles,
            step: 0,
            speech: vec![SpeechState::default(); n],
            speech_source,
            speech_rng: Rng::seed_from_u64(crate::rng::derive_seed(&[spec.seed, 0x005B_EEC4])),
            choice_rng: Rng::seed_from_u64(crate::rng::derive_seed(&[spec.seed, 0x00C4_0ACE])),
            new_instructions: Vec::with_capacity(n),
            new_collisions: Vec::with_capacity(n),
            hv_accel_buffer: vec![0.0; n],
            counterfactual_accels_mps2,
            mixed,
            entering_at_s,
            scripts,
        })
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    pub fn vehicles(&self) -> &[Vehicle] {
        &self.vehicles
    }

    pub fn av(&self) -> &Vehicle {
        &self.vehicles[0]
    }

    pub fn step_count(&self) -> u32 {
        self.step
    }

    pub fn time_s(&self) -> f64 {
        self.step as f64 * self.config.dt_s
    }

    /// Instructions spoken during the last step.
    pub fn new_instructions(&self) -> &[InstructionEvent] {
        &self.new_instructions
    }

    /// Collisions that happened in the last step.
    pub fn new_collisions(&self) -> &[CollisionEvent] {
        &self.new_collisions
    }

    pub fn route_of(&self, vehicle: usize) -> &world_model::scenario::Route {
        &self.scenario.routes[self.vehicles[vehicle].route]
    }

    /// The first conflict between vehicles `a` and `b` that neither has cleared, seen from `a`.
    pub fn active_conflict(&self, a: usize, b: usize) -> Option<ActiveConflict> {
        active_conflict_between(&self.scenario, &self.vehicles[a], &self.vehicles[b])
    }

    /// Time for vehicle `v` to reach arc length `s_target` at its current speed and acceleration.
    pub fn ttcp(&self, v: usize, s_target: f64) -> f64 {
        time_to_reach(&self.vehicles[v], s_target)
    }

    /// The nearest vehicle ahead in `v`'s lane: (bumper-to-bumper gap, its speed).
    pub fn leader_of(&self, v: usize) -> Option<(f64, f64)> {
        let me = &self.vehicles[v];
        let mut best: Option<(f64, f64)> = None;
        for (j, other) in self.vehicles.iter().enumerate() {
            if j == v || !other.active {
                continue;
            }
            for section in &self.scenario.pair(me.route, other.route).shared {
                let other_in_section =
                    other.s_m >= section.s_second_start && other.s_m <= section.s_second_end;
                if !other_in_section || me.s_m > section.s_first_end {
                    continue;
                }
                let other_on_mine = section.second_to_first(other.s_m);
                let gap = other_on_mine - me.s_m - VEHICLE_LENGTH_M;
                if other_on_mine > me.s_m && best.is_none_or(|(g, _)| gap < g) {
                    best = Some((gap, other.speed_mps));
                }
            }
        }
        best
    }

    fn player(&self, v: usize) -> Player<'_> {
        let veh = &self.vehicles[v];
        let path = &self.scenario.routes[veh.route].path;
        Player {
            track: game::Track::Route { path, s_m: veh.s_m },
            speed_mps: veh.speed_mps,
            speed_limit_mps: veh.speed_limit_mps,
            distance_to_destination_m: path.length_m() - veh.s_m,
        }
    }

    /// The game player view of vehicle `v`, for policies that play the game themselves.
    pub fn game_player(&self, v: usize) -> Player<'_> {
        self.player(v)
    }

    /// The opponent a player picks: the vehicle with an unresolved conflict and the smallest
    /// |delta TTCP|; `skip` can rule vehicles out (e.g. ones that visibly yield).
    pub fn most_critical_opponent(
        &self,
        v: usize,
        skip: impl Fn(usize, &ActiveConflict) -> bool,
    ) -> Option<(usize, ActiveConflict)> {
        let mut best: Option<(usize, ActiveConflict, f64)> = None;
        for j in 0..self.vehicles.len() {
            if j == v {
                continue;
            }
            let Some(conflict) = self.active_conflict(v, j) else {
                continue;
            };
            if skip(j, &conflict) {
                continue;
            }
            let delta = (self.ttcp(j, conflict.point.s_second)
                - self.ttcp(v, conflict.point.s_first))
            .abs();
            if best.as_ref().is_none_or(|(_, _, d)| delta < *d) {
                best = Some((j, conflict, delta));
            }
        }
        best.map(|(j, c, _)| (j, c))
    }

    /// True when vehicle `v` stands still where it visibly lets others go: at or before its
    /// stop line, or more than one vehicle length before the conflict zone at `conflict_s`
    /// (the reference's "it yields, go").
    pub fn visibly_yielding(&self, v: usize, conflict_s: f64) -> bool {
        let veh = &self.vehicles[v];
        let front = veh.s_m + 0.5 * VEHICLE_LENGTH_M;
        let at_line = front <= self.scenario.routes[veh.route].stop_line_s + STOP_LINE_SLACK_M;
        let well_before_zone = conflict_s - CONFLICT_ZONE_HALF_M - front > VEHICLE_LENGTH_M;
        veh.speed_mps < STOPPED_SPEED_MPS && (at_line || well_before_zone)
    }

    /// Per vehicle (the AV's entry is zeros), the acceleration each style in
    /// [`DrivingStyle::ALL`] order would have produced in the last step from the same state
    /// and the same draw, speed limit included; `None` unless
    /// [`WorldConfig::keep_counterfactuals`], and `None` for a mixed population, whose
    /// humans of one style differ from each other (what a style would have done is then a
    /// distribution, not one acceleration).
    pub fn counterfactual_accels_mps2(&self) -> Option<&[[f64; 3]]> {
        if self.mixed.iter().any(Option::is_some) || self.scripts.iter().any(Option::is_some) {
            return None;
        }
        self.counterfactual_accels_mps2.as_deref()
    }

    /// The acceleration of the reference's four that human `v` of `style` chooses against
    /// `opponent`: its best response, or with `rationality` beta a Boltzmann draw (`draw` in
    /// [0, 1) picks it).
    fn game_choice(
        &self,
        v: usize,
        style: &StyleParams,
        opponent: usize,
        draw: f64,
        rationality: Option<f64>,
    ) -> f64 {
        match rationality {
            None => {
                game::play(
                    &self.player(v),
                    style,
                    &self.player(opponent),
                    &self.config.game,
                )
                .accel_mps2
            }
            Some(beta) => {
                let weights = self.game_weights(v, style, opponent, beta);
                let total: f64 = weights.iter().sum();
                let mut pick = draw * total;
                let mut chosen = 3;
                for (k, w) in weights.iter().enumerate() {
                    if pick < *w {
                        chosen = k;
                        break;
                    }
                    pick -= w;
                }
                game::GAME_ACTIONS_MPS2[chosen]
            }
        }
    }

    /// Boltzmann weights exp(beta * (R - best)) of the game's four actions for human `v`
    /// against `opponent`.
    fn game_weights(&self, v: usize, style: &StyleParams, opponent: usize, beta: f64) -> [f64; 4] {
        let (rewards, _) = game::expected_rewards(
            &self.player(v),
            style,
            &self.player(opponent),
            &self.config.game,
        );
        game::boltzmann_weights(&rewards, beta)
    }

    /// The opponent human `v` plays against: inside the junction (past its own line) it does
    /// not wait for a vehicle that visibly waits for it.
    fn human_opponent(&self, v: usize) -> Option<(usize, ActiveConflict)> {
        let me = &self.vehicles[v];
        let route = &self.scenario.routes[me.route];
        let inside = me.s_m + 0.5 * VEHICLE_LENGTH_M > route.stop_line_s + STOP_LINE_SLACK_M;
        self.most_critical_opponent(v, |j, c| {
            inside && self.visibly_yielding(j, c.point.s_second)
        })
    }

    /// Two humans both standing, each waiting for the other: the one with the lower id goes,
    /// standing in for the wave of a hand that settles such standoffs.
    fn goes_in_a_standoff(&self, v: usize, opponent: usize) -> bool {
        let (me, other) = (&self.vehicles[v], &self.vehicles[opponent]);
        other.role == VehicleRole::Hv
            && me.speed_mps < STOPPED_SPEED_MPS
            && other.speed_mps < STOPPED_SPEED_MPS
            && me.id < other.id
    }

    /// The human driver's acceleration for this step.
    fn human_decision(&self, v: usize, style: &StyleParams, draw: f64) -> f64 {
        let me = &self.vehicles[v];
        let route = &self.scenario.routes[me.route];
        // Inside the junction (past its own line) a human does not wait for a vehicle that
        // visibly waits for it; before its line it plays the game whatever the other does, so
        // a standoff at the lines is for the AV to resolve, as in the reference.
        let mut accel = match self.human_opponent(v) {
            // No unresolved conflict (e.g. past the conflict point): speed up, as in the reference.
            None => HV_FREE_ACCEL_MPS2,
            // Once its front reaches the conflict zone a human clears it rather than stop with
            // its nose in the other's path (the reference's "past the conflict point,
            // accelerate", from the zone's edge).
            Some((_, conflict)) if committed_to_conflict(me.s_m, conflict.point.s_first) => {
                HV_FREE_ACCEL_MPS2
            }
            Some((opponent, _)) => {
                let mut game_accel =
                    self.game_choice(v, style, opponent, draw, self.config.human_rationality);
                if game_accel < 0.0 && self.goes_in_a_standoff(v, opponent) {
                    game_accel = 2.0;
                }
                let front_to_line = route.stop_line_s - (me.s_m + 0.5 * VEHICLE_LENGTH_M);
                game::approach_rule(
                    game_accel,
                    me.speed_mps,
                    front_to_line,
                    self.config.hv_max_decel_mps2,
                )
            }
        };
        if let Some(leader) = self.leader_of(v) {
            let mut idm = self.config.hv_following;
            idm.desired_speed_mps = style.target_speed_mps;
            accel = accel.min(idm.accel(me.speed_mps, Some(leader)));
        }
        accel
    }

    /// The acceleration `command` asks of the AV, within its limits (a command that is not a
    /// number brakes fully).
    pub fn av_acceleration_mps2(&self, command: AvCommand) -> f64 {
        match command {
            AvCommand::Meta(action) => action.acceleration_mps2(),
            AvCommand::Acceleration(a) if a.is_finite() => a,
            AvCommand::Acceleration(_) => -self.config.av_max_decel_mps2,
        }
        .clamp(
            -self.config.av_max_decel_mps2,
            self.config.av_max_accel_mps2,
        )
    }

    /// Advances the world by one step: the AV follows `command`, the humans play their game.
    pub fn step(&mut self, command: AvCommand) {
        self.new_instructions.clear();
        self.new_collisions.clear();
        // Decide on the state at the start of the step, then move everyone together.
        let observed_by_ceiling = self.decide_humans();
        self.hv_accel_buffer[0] = self.av_acceleration_mps2(command);
        let dt = self.config.dt_s;
        for (v, veh) in self.vehicles.iter_mut().enumerate() {
            if !veh.active {
                continue;
            }
            let commanded = self.hv_accel_buffer[v];
            veh.accel_mps2 = kinematics::advance(
                &mut veh.s_m,
                &mut veh.speed_mps,
                commanded,
                veh.speed_limit_mps,
                dt,
            );
            let path = &self.scenario.routes[veh.route].path;
            veh.pose = path.pose_at(veh.s_m);
            if veh.role == VehicleRole::Hv && veh.s_m >= path.length_m() {
                veh.active = false;
            }
        }
        for (v, observed) in observed_by_ceiling.iter().enumerate() {
            if *observed {
                self.weigh_ceiling(v);
            }
        }
        self.step += 1;
        self.let_vehicles_enter();
        self.detect_collisions();
        self.update_speech();
    }

    /// Vehicles whose entry time has come appear at their start.
    fn let_vehicles_enter(&mut self) {
        let time_s = self.time_s();
        for (v, entering) in self.entering_at_s.iter_mut().enumerate() {
            if entering.is_some_and(|at| time_s + 1e-9 >= at) {
                *entering = None;
                self.vehicles[v].active = true;
            }
        }
    }

    fn detect_collisions(&mut self) {
        let time_s = self.time_s();
        for a in 0..self.vehicles.len() {
            for b in (a + 1)..self.vehicles.len() {
                let (va, vb) = (&self.vehicles[a], &self.vehicles[b]);
                if va.active && vb.active && va.footprint().overlaps(&vb.footprint()) {
                    self.new_collisions.push(CollisionEvent {
                        time_s,
                        first_id: va.id,
                        second_id: vb.id,
                    });
                }
            }
        }
        // Humans who collided with each other are towed away; an AV collision ends the episode
        // in the runner.
        for c in &self.new_collisions {
            if c.first_id != 0 {
                self.vehicles[c.first_id as usize].active = false;
                self.vehicles[c.second_id as usize].active = false;
            }
        }
    }

    fn update_speech(&mut self) {
        let time_s = self.time_s();
        for v in 1..self.vehicles.len() {
            if !self.vehicles[v].active {
                continue;
            }
            if self.scripts[v].is_some() {
                self.say_scripted(v);
                continue;
            }
            if self.mixed[v].is_some() {
                self.update_mind(v);
                continue;
            }
            // Humans speak to the AV about their conflict with it.
            let situation = self.active_conflict(v, 0).map(|c| SpeechSituation {
                distance_to_conflict_m: c.point.s_first - self.vehicles[v].s_m,
                speed_mps: self.vehicles[v].speed_mps,
            });
            let intent = situation.and_then(|s| self.speech_source.intent(&s));
            if intent != self.speech[v].intent {
                self.speech[v].intent = intent;
                if let Some(intent) = intent {
                    let text = self.speech_source.phrase(intent, &mut self.speech_rng);
                    self.new_instructions.push(InstructionEvent {
                        step: self.step,
                        time_s,
                        vehicle_id: self.vehicles[v].id,
                        intent,
                        text,
                    });
                }
            }
        }
    }

    /// The scene as the AV's perception would publish it.
    pub fn scene_frame(&self, sequence: u64) -> SceneFrame {
        scene_of(&self.scenario, &self.vehicles, sequence, self.time_s())
    }
}
