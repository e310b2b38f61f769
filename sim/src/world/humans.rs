//! The `mixed` population's humans in the world (see `crate::population`): each carries out
//! its decisions after its own reaction time, with its own strength, and forms an intention
//! about its conflict with the AV several seconds before it, which it keeps to, may say, and
//! may reconsider.

use super::*;
use crate::population::HumanTraits;
use std::collections::VecDeque;

/// Seed tag of the humans' trait draws (their own stream: drawing them disturbs nothing else).
const TRAITS_STREAM: u64 = 0x4855_4D41;

/// One human of a `mixed` population and what it has in mind.
#[derive(Clone, Debug)]
pub(super) struct MixedHuman {
    pub(super) traits: HumanTraits,
    /// Go first or yield, about its conflict with the AV; `None` until it has formed one.
    intention: Option<HvIntent>,
    formed_at_s: f64,
    reconsidered: bool,
    /// How long it has stood waiting while meaning to yield.
    waited_s: f64,
    /// Decisions taken and not yet carried out, oldest first: its reaction time in steps.
    pending_mps2: VecDeque<f64>,
}

/// The humans of `spec` drawn from the config's mixed population (their speed limits set to
/// their own target speeds), or none when the world has the reference's humans.
pub(super) fn draw_mixed(
    spec: &EpisodeSpec,
    config: &WorldConfig,
    vehicles: &mut [Vehicle],
) -> Vec<Option<MixedHuman>> {
    if config.humans != ipc_schema::HumanPopulation::Mixed {
        return vec![None; vehicles.len()];
    }
    vehicles
        .iter_mut()
        .enumerate()
        .map(|(v, vehicle)| {
            let style = vehicle.style?;
            let mut rng = Rng::seed_from_u64(crate::rng::derive_seed(&[
                spec.seed,
                v as u64,
                TRAITS_STREAM,
            ]));
            let traits = config
                .mixed_population
                .draw(style, config.game.style(style), &mut rng);
            vehicle.speed_limit_mps = traits.params.target_speed_mps;
            vehicle.speed_mps = vehicle.speed_mps.min(vehicle.speed_limit_mps);
            let reaction_steps = (traits.reaction_time_s / config.dt_s).round() as usize;
            Some(MixedHuman {
                traits,
                intention: None,
                formed_at_s: 0.0,
                reconsidered: false,
                waited_s: 0.0,
                // Until its first decision takes effect it holds its speed.
                pending_mps2: std::iter::repeat_n(0.0, reaction_steps).collect(),
            })
        })
        .collect()
}

impl World {
    /// What mixed human `v` decides now (carried out after its reaction time).
    pub(super) fn mixed_decision(&self, v: usize, human: &MixedHuman, draw: f64) -> f64 {
        let t = &human.traits;
        let me = &self.vehicles[v];
        let route = &self.scenario.routes[me.route];
        let front_to_line = route.stop_line_s - (me.s_m + 0.5 * VEHICLE_LENGTH_M);
        let mut accel = match self.human_opponent(v) {
            None => t.accel_mps2,
            Some((_, conflict)) if committed_to_conflict(me.s_m, conflict.point.s_first) => {
                t.accel_mps2
            }
            Some((opponent, _)) => {
                let rationality = self.config.human_rationality.or(Some(t.rationality));
                let choice = self.game_choice(v, &t.params, opponent, draw, rationality);
                // The reference's four actions, carried out with this human's own strength.
                let mut chosen = if choice > 0.0 {
                    t.accel_mps2 * choice / 2.0
                } else {
                    t.max_brake_mps2 * choice / 4.0
                };
                if opponent == 0 {
                    chosen = self.kept_intention(v, human, chosen, front_to_line);
                }
                if chosen < 0.0 && self.goes_in_a_standoff(v, opponent) {
                    chosen = t.accel_mps2;
                }
                game::approach_rule(chosen, me.speed_mps, front_to_line, t.max_brake_mps2)
            }
        };
        if let Some(leader) = self.leader_of(v) {
            let mut idm = self.config.hv_following;
            idm.desired_speed_mps = t.params.target_speed_mps;
            idm.max_accel_mps2 = t.accel_mps2;
            accel = accel.min(idm.accel(me.speed_mps, Some(leader)));
        }
        accel
    }

    /// The game's choice against the AV bent to the human's intention: meaning to go first it
    /// goes unless the AV is already in the conflict zone; meaning to yield it stops at its
    /// line (once past the line it drives by the game).
    fn kept_intention(
        &self,
        v: usize,
        human: &MixedHuman,
        chosen_mps2: f64,
        front_to_line_m: f64,
    ) -> f64 {
        match human.intention {
            Some(HvIntent::Rush) => {
                let av_in_the_way = self
                    .active_conflict(0, v)
                    .is_some_and(|c| committed_to_conflict(self.vehicles[0].s_m, c.point.s_first));
                if av_in_the_way {
                    chosen_mps2
                } else {
                    human.traits.accel_mps2
                }
            }
            Some(HvIntent::Yield) if front_to_line_m >= 0.0 => -human.traits.max_brake_mps2,
            _ => chosen_mps2,
        }
    }

    /// Queues `decided_mps2` and returns the decision human `v` took its reaction time ago.
    pub(super) fn carry_out(&mut self, v: usize, decided_mps2: f64) -> f64 {
        let Some(human) = self.mixed[v].as_mut() else {
            return decided_mps2;
        };
        human.pending_mps2.push_back(decided_mps2);
        human.pending_mps2.pop_front().unwrap_or(decided_mps2)
    }

    /// Whether human `v` means to go first now: it could reach the conflict point (speeding
    /// up from its speed) at least its accepted gap before the AV would at the AV's.
    fn would_go_first(&self, v: usize, traits: &HumanTraits, conflict: &ActiveConflict) -> bool {
        let me = &self.vehicles[v];
        let own_s = world_model::kinematics::time_to_point(
            conflict.point.s_first - me.s_m,
            me.speed_mps,
            traits.accel_mps2,
            traits.params.target_speed_mps,
        );
        let av_s = self.ttcp(0, conflict.point.s_second);
        av_s - own_s >= traits.accepted_gap_s
    }

    /// Forms, keeps or reconsiders human `v`'s intention about its conflict with the AV after
    /// the step, and says it when it changes (if this human speaks at all).
    pub(super) fn update_mind(&mut self, v: usize) {
        let time_s = self.time_s();
        let dt = self.config.dt_s;
        let Some(conflict) = self.active_conflict(v, 0) else {
            return;
        };
        // Taken out while it is judged (the world's other state is all it reads), put back after.
        let Some(mut next) = self.mixed[v].take() else {
            return;
        };
        let t = next.traits;
        let before = next.intention;
        let me = &self.vehicles[v];
        let lead_reached = kinematics::time_to_point(
            conflict.point.s_first - me.s_m,
            me.speed_mps,
            me.accel_mps2,
            me.speed_limit_mps,
        ) <= t.intention_lead_s;
        let go = |w: &World| {
            if w.would_go_first(v, &t, &conflict) {
                HvIntent::Rush
            } else {
                HvIntent::Yield
            }
        };
        match next.intention {
            None if lead_reached => {
                next.intention = Some(go(self));
                next.formed_at_s = time_s;
            }
            Some(_)
                if !next.reconsidered
                    && t.reconsiders_after_s
                        .is_some_and(|after| time_s - next.formed_at_s >= after) =>
            {
                next.reconsidered = true;
                next.intention = Some(go(self));
            }
            Some(HvIntent::Yield) if me.speed_mps < STOPPED_SPEED_MPS => {
                next.waited_s += dt;
                if next.waited_s >= t.patience_s {
                    next.intention = Some(go(self));
                    next.waited_s = 0.0;
                }
            }
            _ => {}
        }
        let changed = next.intention != before;
        let said = next.intention;
        self.mixed[v] = Some(next);
        if let (true, true, true, Some(intent)) =
            (changed, t.speaks, self.speech_source.speaks(), said)
        {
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
