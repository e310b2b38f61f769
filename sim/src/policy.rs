//! AV driving policies behind one trait: the baselines here, the Actor-Reasoner elsewhere.

use crate::world::{AvCommand, World, committed_to_conflict};
use ipc_schema::DrivingStyle;
use serde::{Deserialize, Serialize};
use world_model::game::{self, StyleParams};
use world_model::kinematics::{
    CONFLICT_ZONE_HALF_M, IdmParams, STOPPED_SPEED_MPS, VEHICLE_LENGTH_M,
};

/// Something that drives the AV, one step at a time.
pub trait Policy: Send {
    fn name(&self) -> &'static str;
    /// Called once before the first step of an episode.
    fn reset(&mut self, _world: &World) {}
    fn act(&mut self, world: &World) -> AvCommand;
}

/// The baselines selectable by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum BaselineKind {
    Idm,
    Game,
    Naive,
    /// The actor-critic MLP trained with PPO and shipped in the repository (`crate::learned`).
    Ppo,
    /// The kinematic guard (`world_model::guard`) around a constant cruise: what the guard
    /// alone achieves.
    Guard,
}

impl BaselineKind {
    pub const ALL: [BaselineKind; 5] = [
        BaselineKind::Idm,
        BaselineKind::Game,
        BaselineKind::Naive,
        BaselineKind::Ppo,
        BaselineKind::Guard,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            BaselineKind::Idm => "idm",
            BaselineKind::Game => "game",
            BaselineKind::Naive => "naive",
            BaselineKind::Ppo => "ppo",
            BaselineKind::Guard => "guard",
        }
    }

    /// The policy, ready to drive (the shipped PPO policy is parsed once per process).
    pub fn build(self) -> Result<Box<dyn Policy>, crate::learned::ShippedPolicyError> {
        Ok(match self {
            BaselineKind::Idm => Box::new(PriorityIdm::default()),
            BaselineKind::Game => Box::new(GamePolicy::default()),
            BaselineKind::Naive => Box::new(ConstantSpeed),
            BaselineKind::Guard => Box::new(GuardedCruise::default()),
            BaselineKind::Ppo => {
                static SHIPPED: std::sync::OnceLock<
                    Result<std::sync::Arc<crate::learned::ActorCritic>, String>,
                > = std::sync::OnceLock::new();
                let net = SHIPPED
                    .get_or_init(|| {
                        crate::learned::ActorCritic::shipped()
                            .map(std::sync::Arc::new)
                            .map_err(|e| e.to_string())
                    })
                    .clone()
                    .map_err(crate::learned::ShippedPolicyError)?;
                Box::new(crate::learned::LearnedPolicy::new(net))
            }
        })
    }
}

impl std::str::FromStr for BaselineKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        BaselineKind::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| {
                format!("unknown policy {s:?} (expected one of: idm, game, naive, ppo, guard)")
            })
    }
}

/// Keeps its initial speed whatever happens.
#[derive(Clone, Copy, Debug, Default)]
pub struct ConstantSpeed;

impl Policy for ConstantSpeed {
    fn name(&self) -> &'static str {
        "naive"
    }
    fn act(&mut self, _world: &World) -> AvCommand {
        AvCommand::Meta(ipc_schema::MetaAction::Idle)
    }
}

/// Cruises at the speed limit (FASTER below it, IDLE at it) inside the kinematic guard, which
/// yields, defers braking and drives off as it does around the Actor; each override counted.
#[derive(Clone, Debug, Default)]
pub struct GuardedCruise {
    pub config: world_model::guard::GuardConfig,
    /// Overrides by kind (yield, defer braking, go) and the steps driven.
    pub overrides: [u64; 3],
    pub steps: u64,
}

impl Policy for GuardedCruise {
    fn name(&self) -> &'static str {
        "guard"
    }

    fn act(&mut self, world: &World) -> AvCommand {
        let scene = world.scene_frame(u64::from(world.step_count()));
        let cruise = if scene.ego.speed_mps < self.config.av_speed_limit_mps - 0.05 {
            ipc_schema::MetaAction::Faster
        } else {
            ipc_schema::MetaAction::Idle
        };
        let (action, changed) = world_model::guard::guard(&scene, cruise, &self.config);
        self.steps += 1;
        if let Some(why) = changed {
            self.overrides[why as usize] += 1;
        }
        AvCommand::Meta(action)
    }
}

/// IDM car following with priority-aware gap acceptance at each conflict point (P-IDM-like).
///
/// For every human with an unresolved conflict the AV goes first only when it is predicted
/// to reach the conflict point earlier by a margin (smaller when it has the right of way) or
/// the human visibly yields; otherwise it stops at its stop line, or before the conflict zone
/// once past the line. A decision to go is kept once the AV is past its stop line, unless the
/// human is already in the zone.
#[derive(Clone, Debug)]
pub struct PriorityIdm {
    pub idm: IdmParams,
    /// Required arrival advantage with the right of way.
    pub go_margin_with_priority_s: f64,
    /// Required arrival advantage without it.
    pub go_margin_without_priority_s: f64,
    /// After standing this long in front of a standing human, the AV goes.
    pub standoff_patience_s: f64,
    committed: Vec<bool>,
    standoff_s: f64,
}

impl Default for PriorityIdm {
    fn default() -> Self {
        Self {
            idm: IdmParams::REFERENCE_AV,
            go_margin_with_priority_s: 1.5,
            go_margin_without_priority_s: 3.0,
            standoff_patience_s: 2.0,
            committed: Vec::new(),
            standoff_s: 0.0,
        }
    }
}

impl Policy for PriorityIdm {
    fn name(&self) -> &'static str {
        "idm"
    }

    fn reset(&mut self, world: &World) {
        self.committed.clear();
        self.committed.resize(world.vehicles().len(), false);
        self.standoff_s = 0.0;
    }

    // Kept whole: the go/yield rule for each human reads top to bottom on AV state computed once.
    fn act(&mut self, world: &World) -> AvCommand {
        if self.committed.len() != world.vehicles().len() {
            self.reset(world);
        }
        let av = world.av();
        let route = world.route_of(0);
        let mut idm = self.idm;
        idm.desired_speed_mps = idm.desired_speed_mps.min(av.speed_limit_mps);
        let mut accel = idm.accel(av.speed_mps, world.leader_of(0));
        let go_accel = idm.accel(av.speed_mps, None).max(0.0);
        let front = av.s_m + 0.5 * VEHICLE_LENGTH_M;
        let past_line = front > route.stop_line_s;
        let standing = av.speed_mps < STOPPED_SPEED_MPS;
        let impatient = self.standoff_s >= self.standoff_patience_s;
        let mut waiting_for_standing_human = false;
        for hv in 1..world.vehicles().len() {
            let Some(conflict) = world.active_conflict(0, hv) else {
                continue;
            };
            let cp = conflict.point;
            if world.visibly_yielding(hv, cp.s_second) {
                continue;
            }
            let human = &world.vehicles()[hv];
            let hv_standing = human.speed_mps < STOPPED_SPEED_MPS;
            // A human whose front reaches the zone goes through, so one braking to a stop at
            // the zone's edge is still coming: judge where it will stop.
            let stop_s = if human.accel_mps2 < -1e-6 {
                human.s_m + human.speed_mps * human.speed_mps / (-2.0 * human.accel_mps2)
            } else {
                human.s_m
            };
            let hv_in_zone = committed_to_conflict(stop_s, cp.s_second);
            // Two standing vehicles that each wait for the other: after a while, go.
            if standing && hv_standing && !hv_in_zone && impatient {
                continue;
            }
            let av_in_zone = av.s_m >= cp.s_first - CONFLICT_ZONE_HALF_M;
            // The AV's arrival if it went now (its current braking is its own choice, not a
            // reason to keep yielding).
            let av_arrival = world_model::kinematics::time_to_point(
                cp.s_first - av.s_m,
                av.speed_mps,
                go_accel,
                av.speed_limit_mps,
            );
            let advantage = world.ttcp(hv, cp.s_second) - av_arrival;
            let margin = if world
                .scenario()
                .has_priority(av.route, world.vehicles()[hv].route, &cp)
            {
                self.go_margin_with_priority_s
            } else {
                self.go_margin_without_priority_s
            };
            let go = if hv_in_zone && !av_in_zone {
                false
            } else {
                self.committed[hv] || av_in_zone || advantage > margin
            };
            if go {
                if past_line {
                    self.committed[hv] = true;
                }
                continue;
            }
            self.committed[hv] = false;
            waiting_for_standing_human |= hv_standing;
            let stop_at = if past_line {
                cp.s_first - CONFLICT_ZONE_HALF_M
            } else {
                route.stop_line_s
            };
            // Stopping for a virtual standing obstacle at `stop_at` (the IDM's own minimum gap
            // is added back so the bumper ends at the line, not 2 m short of it).
            let gap = stop_at - front + idm.min_gap_m;
            accel = accel.min(idm.accel(av.speed_mps, Some((gap.max(0.05), 0.0))));
        }
        if standing && (waiting_for_standing_human || impatient) {
            self.standoff_s += world.config().dt_s;
        } else {
            self.standoff_s = 0.0;
        }
        AvCommand::Acceleration(accel)
    }
}

/// The AV plays the same Bayesian game as the humans, from its own side.
#[derive(Clone, Debug)]
pub struct GamePolicy {
    /// The AV's own reward parameters. Conservative by default: the safest of the three
    /// (with the general weights it collided in 10 of 300 seeded roundabout episodes).
    pub own_style: StyleParams,
    pub following: IdmParams,
}

impl Default for GamePolicy {
    fn default() -> Self {
        Self {
            own_style: StyleParams::reference(DrivingStyle::Conservative),
            following: IdmParams::REFERENCE_AV,
        }
    }
}

impl Policy for GamePolicy {
    fn name(&self) -> &'static str {
        "game"
    }

    fn act(&mut self, world: &World) -> AvCommand {
        let av = world.av();
        let route = world.route_of(0);
        let opponent =
            world.most_critical_opponent(0, |hv, c| world.visibly_yielding(hv, c.point.s_second));
        let mut accel = match opponent {
            None => world.config().av_max_accel_mps2,
            Some((hv, _)) => {
                let mut own = world.game_player(0);
                own.speed_limit_mps = av.speed_limit_mps;
                let decision = game::play(
                    &own,
                    &self.own_style,
                    &world.game_player(hv),
                    &world.config().game,
                );
                let front_to_line = route.stop_line_s - (av.s_m + 0.5 * VEHICLE_LENGTH_M);
                game::approach_rule(
                    decision.accel_mps2,
                    av.speed_mps,
                    front_to_line,
                    world.config().av_max_decel_mps2,
                )
            }
        };
        if let Some(leader) = world.leader_of(0) {
            accel = accel.min(self.following.accel(av.speed_mps, Some(leader)));
        }
        AvCommand::Acceleration(accel)
    }
}
