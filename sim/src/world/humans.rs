//! The `mixed` population's humans in the world (see `crate::population`): each carries out
//! its decisions after its own reaction time, with its own strength, and forms an intention
//! about its conflict with the AV several seconds before it, which it keeps to, may say, and
//! may reconsider.

use super::*;
use crate::population::HumanTraits;
use std::collections::VecDeque;
use world_model::style_filter::{Choices, FilterSettings, StyleFilter};

/// Seed tag of the humans' trait draws (their own stream: drawing them disturbs nothing else).
const TRAITS_STREAM: u64 = 0x4855_4D41;
/// Seed tag of the ceiling's sampled humans.
const CEILING_STREAM: u64 = 0x4345_494C;

/// What a mixed human has in mind about its conflict with the AV.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Mind {
    /// Go first or yield; `None` until it has formed one.
    intention: Option<HvIntent>,
    formed_at_s: f64,
    reconsidered: bool,
    /// How long it has stood waiting while meaning to yield.
    waited_s: f64,
}

/// One human of a `mixed` population and what it has in mind.
#[derive(Clone, Debug)]
pub(super) struct MixedHuman {
    pub(super) traits: HumanTraits,
    mind: Mind,
    /// Decisions taken and not yet carried out, oldest first: its reaction time in steps.
    pending_mps2: VecDeque<f64>,
    /// What each of the game's four actions would have had it decide at the last step (for
    /// calibrating against the simulator's truth).
    decided_options_mps2: Option<[f64; 4]>,
    /// Humans sampled from the population replaying this one's situation: the Bayes-optimal
    /// observer of its motion (kept with [`WorldConfig::keep_counterfactuals`]).
    ceiling: Option<StyleFilter<Mind>>,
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
            let ceiling = config.keep_counterfactuals.then(|| {
                let base = [0, 1, 2].map(|k| config.game.style(DrivingStyle::ALL[k]));
                let settings = FilterSettings {
                    dt_s: config.dt_s,
                    ..FilterSettings::default()
                };
                let seed = crate::rng::derive_seed(&[spec.seed, v as u64, CEILING_STREAM]);
                StyleFilter::new(&config.mixed_population, base, settings, seed, |_| {
                    Mind::default()
                })
            });
            Some(MixedHuman {
                traits,
                mind: Mind::default(),
                // Until its first decision takes effect it holds its speed.
                pending_mps2: std::iter::repeat_n(0.0, reaction_steps).collect(),
                decided_options_mps2: None,
                ceiling,
            })
        })
        .collect()
}

impl World {
    /// Every human's acceleration for this step into `hv_accel_buffer` (and the counterfactuals
    /// or the ceiling's predictions, when kept); which humans the ceiling watches.
    pub(super) fn decide_humans(&mut self) -> [bool; 1 + ipc_schema::MAX_OTHER_VEHICLES] {
        let mut observed_by_ceiling = [false; 1 + ipc_schema::MAX_OTHER_VEHICLES];
        for v in 1..self.vehicles.len() {
            let draw = self.choice_rng.next_f64();
            if self.vehicles[v].active && self.mixed[v].is_some() {
                self.predict_ceiling(v);
                observed_by_ceiling[v] = true;
            }
            let veh = &self.vehicles[v];
            if let (true, Some(_), None) = (veh.active, veh.style, &self.mixed[v])
                && self.counterfactual_accels_mps2.is_some()
            {
                let accels: [f64; 3] = std::array::from_fn(|k| {
                    let style = DrivingStyle::ALL[k];
                    let params = *self.config.game.style(style);
                    let (mut s_m, mut speed_mps) = (veh.s_m, veh.speed_mps);
                    kinematics::advance(
                        &mut s_m,
                        &mut speed_mps,
                        self.human_decision(v, &params, draw),
                        params.target_speed_mps,
                        self.config.dt_s,
                    )
                });
                if let Some(kept) = self.counterfactual_accels_mps2.as_mut() {
                    kept[v] = accels;
                }
            }
            if let (true, Some(script)) = (veh.active, &self.scripts[v]) {
                self.hv_accel_buffer[v] =
                    script.accel_mps2(self.time_s(), veh.speed_mps, self.config.dt_s);
                continue;
            }
            self.hv_accel_buffer[v] = match (veh.active, veh.style, &self.mixed[v]) {
                (true, _, Some(human)) => {
                    let choices = self.mixed_choices(v, &human.traits, &human.mind);
                    if let Some(human) = self.mixed[v].as_mut() {
                        human.decided_options_mps2 = Some(choices.accels_mps2);
                    }
                    self.carry_out(v, choices.pick(draw))
                }
                (true, Some(style), None) => {
                    let params = *self.config.game.style(style);
                    self.human_decision(v, &params, draw)
                }
                _ => 0.0,
            };
        }
        observed_by_ceiling
    }

    /// What a mixed human with `traits` and `mind` in vehicle `v`'s place may decide now.
    fn mixed_choices(&self, v: usize, t: &HumanTraits, mind: &Mind) -> Choices {
        let me = &self.vehicles[v];
        let route = &self.scenario.routes[me.route];
        let front_to_line = route.stop_line_s - (me.s_m + 0.5 * VEHICLE_LENGTH_M);
        let choices = match self.human_opponent(v) {
            None => Choices::certain(t.accel_mps2),
            Some((_, conflict)) if committed_to_conflict(me.s_m, conflict.point.s_first) => {
                Choices::certain(t.accel_mps2)
            }
            Some((opponent, _)) => {
                let beta = self.config.human_rationality.unwrap_or(t.rationality);
                let weights = self.game_weights(v, &t.params, opponent, beta);
                let standoff = self.goes_in_a_standoff(v, opponent);
                let accels_mps2 = game::GAME_ACTIONS_MPS2.map(|choice| {
                    let mut chosen = t.own_strength_mps2(choice);
                    if opponent == 0 {
                        chosen = self.kept_intention(v, t, mind, chosen, front_to_line);
                    }
                    if chosen < 0.0 && standoff {
                        chosen = t.accel_mps2;
                    }
                    game::approach_rule(chosen, me.speed_mps, front_to_line, t.max_brake_mps2)
                });
                Choices {
                    weights,
                    accels_mps2,
                }
            }
        };
        match self.leader_of(v) {
            Some(leader) => {
                let mut idm = self.config.hv_following;
                idm.desired_speed_mps = t.params.target_speed_mps;
                idm.max_accel_mps2 = t.accel_mps2;
                let following = idm.accel(me.speed_mps, Some(leader));
                choices.map(|a| a.min(following))
            }
            None => choices,
        }
    }

    /// The game's choice against the AV bent to the human's intention: meaning to go first it
    /// goes unless the AV is already in the conflict zone; meaning to yield it stops at its
    /// line (once past the line it drives by the game).
    fn kept_intention(
        &self,
        v: usize,
        traits: &HumanTraits,
        mind: &Mind,
        chosen_mps2: f64,
        front_to_line_m: f64,
    ) -> f64 {
        match mind.intention {
            Some(HvIntent::Rush) => {
                let av_in_the_way = self
                    .active_conflict(0, v)
                    .is_some_and(|c| committed_to_conflict(self.vehicles[0].s_m, c.point.s_first));
                if av_in_the_way {
                    chosen_mps2
                } else {
                    traits.accel_mps2
                }
            }
            Some(HvIntent::Yield) if front_to_line_m >= 0.0 => -traits.max_brake_mps2,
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

    /// Before the step: the ceiling's sampled humans in mixed human `v`'s place decide.
    pub(super) fn predict_ceiling(&mut self, v: usize) {
        let Some(mut ceiling) = self.mixed[v].as_mut().and_then(|h| h.ceiling.take()) else {
            return;
        };
        let (speed_mps, dt_s) = (self.vehicles[v].speed_mps, self.config.dt_s);
        ceiling.predict(
            |traits, mind| self.mixed_choices(v, traits, mind),
            |traits, accel_mps2| {
                kinematics::realised_accel_mps2(
                    speed_mps,
                    accel_mps2,
                    traits.params.target_speed_mps,
                    dt_s,
                )
            },
        );
        if let Some(human) = self.mixed[v].as_mut() {
            human.ceiling = Some(ceiling);
        }
    }

    /// After the step: the ceiling weighs its sampled humans by what human `v` realised.
    pub(super) fn weigh_ceiling(&mut self, v: usize) {
        let realised_mps2 = self.vehicles[v].accel_mps2;
        if let Some(ceiling) = self.mixed[v].as_mut().and_then(|h| h.ceiling.as_mut()) {
            ceiling.weigh(realised_mps2);
        }
    }

    /// What mixed human `v` would have decided at the last step under each of the game's four
    /// actions (+2, 0, -2, -4 m/s^2 carried out with its own strength, bent to its intention,
    /// its stop line and its leader), carried out after [`World::reaction_steps`]: the
    /// simulator's truth a calibration is checked against.
    pub fn decided_options_mps2(&self, v: usize) -> Option<[f64; 4]> {
        self.mixed.get(v)?.as_ref()?.decided_options_mps2
    }

    /// How many steps mixed human `v` takes to carry out a decision (its reaction time).
    pub fn reaction_steps(&self, v: usize) -> Option<usize> {
        Some(self.mixed.get(v)?.as_ref()?.pending_mps2.len())
    }

    /// P(style | motion so far) of mixed human `v` for the Bayes-optimal observer that knows
    /// the population (estimated by sampling it), when the world keeps counterfactuals.
    pub fn bayes_style_posterior(&self, v: usize) -> Option<[f64; 3]> {
        let ceiling = self.mixed.get(v)?.as_ref()?.ceiling.as_ref()?;
        (ceiling.steps() > 0).then(|| ceiling.posterior())
    }

    /// Whether a human with `traits` in vehicle `v`'s place, of mind `mind`, forms, keeps or
    /// reconsiders its intention about its conflict with the AV after the step (true: it
    /// changed).
    fn judge_mind(
        &self,
        v: usize,
        t: &HumanTraits,
        mind: &mut Mind,
        conflict: &ActiveConflict,
    ) -> bool {
        let time_s = self.time_s();
        let before = mind.intention;
        let me = &self.vehicles[v];
        let lead_reached = kinematics::time_to_point(
            conflict.point.s_first - me.s_m,
            me.speed_mps,
            me.accel_mps2,
            t.params.target_speed_mps,
        ) <= t.intention_lead_s;
        let go = || {
            if self.would_go_first(v, t, conflict) {
                HvIntent::Rush
            } else {
                HvIntent::Yield
            }
        };
        match mind.intention {
            None if lead_reached => {
                mind.intention = Some(go());
                mind.formed_at_s = time_s;
            }
            Some(_)
                if !mind.reconsidered
                    && t.reconsiders_after_s
                        .is_some_and(|after| time_s - mind.formed_at_s >= after) =>
            {
                mind.reconsidered = true;
                mind.intention = Some(go());
            }
            Some(HvIntent::Yield) if me.speed_mps < STOPPED_SPEED_MPS => {
                mind.waited_s += self.config.dt_s;
                if mind.waited_s >= t.patience_s {
                    mind.intention = Some(go());
                    mind.waited_s = 0.0;
                }
            }
            _ => {}
        }
        mind.intention != before
    }

    /// Forms, keeps or reconsiders human `v`'s intention about its conflict with the AV after
    /// the step (and its ceiling's sampled humans' theirs), and says it when it changes (if
    /// this human speaks at all).
    pub(super) fn update_mind(&mut self, v: usize) {
        let Some(conflict) = self.active_conflict(v, 0) else {
            return;
        };
        // Taken out while it is judged (the world's other state is all it reads), put back after.
        let Some(mut human) = self.mixed[v].take() else {
            return;
        };
        let changed = self.judge_mind(v, &human.traits, &mut human.mind, &conflict);
        if let Some(ceiling) = human.ceiling.as_mut() {
            for particle in ceiling.particles_mut() {
                self.judge_mind(v, &particle.traits, &mut particle.mind, &conflict);
            }
        }
        let (speaks, said) = (human.traits.speaks, human.mind.intention);
        self.mixed[v] = Some(human);
        if let (true, true, true, Some(intent)) =
            (changed, speaks, self.speech_source.speaks(), said)
        {
            let text = self.speech_source.phrase(intent, &mut self.speech_rng);
            self.new_instructions.push(InstructionEvent {
                step: self.step,
                time_s: self.time_s(),
                vehicle_id: self.vehicles[v].id,
                intent,
                text,
            });
        }
    }
}
