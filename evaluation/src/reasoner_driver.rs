//! The Reasoner drives (training, the paper's Algorithm 1): every `reason_every_steps` steps it
//! reads the scene and decides; the action is held in between. Each decision against a human
//! becomes a candidate memory, with the conflict one step later written beside it so that the
//! insertion filter can judge it when the episode is merged into the memory (in episode order,
//! which keeps parallel training identical to serial).
//!
//! The same driver replays an episode for reflection: told to take another action at one of
//! its decisions, it reproduces every earlier step exactly (the Reasoner and the simulator are
//! deterministic) and decides on its own again afterwards.

use crate::{Ears, experience_of};
use actor::NO_CONFLICT_ACTION;
use ipc_schema::{MetaAction, SceneFrame};
use memory_index::{NewRecord, Provenance, ScenarioFeatures};
use reasoner::{Reasoner, Verdict};
use sim::{AvCommand, Policy, World};

/// A decision offered to the memory once its episode is merged.
#[derive(Clone, Debug, PartialEq)]
pub struct DecisionCandidate {
    pub record: NewRecord,
    pub delta_ttcp_now_s: f64,
    /// Delta TTCP one step later; `None` when the human left or the conflict was gone (the
    /// decision resolved it).
    pub delta_ttcp_next_s: Option<f64>,
}

/// One decision of an episode, as reflection needs it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DecisionLog {
    /// The step the decision was taken at (its action held for `reason_every_steps`).
    pub step: u32,
    pub time_s: f64,
    pub action: MetaAction,
    /// The human decided against (`None`: no conflict ahead).
    pub opponent_id: Option<u32>,
    /// This decision's entry in [`ReasonerDriver::candidates`], if it made one.
    pub candidate: Option<usize>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct DriverStats {
    pub decisions: u32,
    /// Decisions without a conflict ahead (nothing to remember).
    pub no_conflict: u32,
    pub fallbacks: u32,
    pub reasoner_ns: Vec<u64>,
}

pub struct ReasonerDriver<'a> {
    reasoner: &'a mut Reasoner,
    /// False: a replay, which records nothing.
    recording: bool,
    reason_every_steps: u32,
    episode_seed: u64,
    /// The kinematic envelope the verdict's action passes before it is taken and remembered.
    envelope: Option<actor::GuardConfig>,
    /// Take these actions at these decisions (by their index in the episode) instead of the
    /// verdicts'.
    replace: Vec<(usize, MetaAction)>,
    ears: Ears,
    action: MetaAction,
    previous: Option<Verdict>,
    /// The candidate waiting for the next step, and its human.
    pending: Option<(usize, u32)>,
    pub candidates: Vec<DecisionCandidate>,
    pub decisions: Vec<DecisionLog>,
    pub stats: DriverStats,
    /// How far the AV had driven along its route at the last step seen (m).
    pub av_progress_m: f64,
    /// The action held now was imposed (see [`ReasonerDriver::replacing`]).
    holds_imposed: bool,
}

fn delta_ttcp_of(scene: &SceneFrame, vehicle_id: u32) -> Option<f64> {
    let others = scene.others().ok()?;
    let i = others.iter().position(|o| o.vehicle_id == vehicle_id)?;
    let d = scene.conflicts().ok()?[i].delta_ttcp_s;
    d.is_finite().then_some(d)
}

impl<'a> ReasonerDriver<'a> {
    /// A driver that records its decisions as candidate memories.
    pub fn recording(
        reasoner: &'a mut Reasoner,
        reason_every_steps: u32,
        episode_seed: u64,
    ) -> Self {
        Self::new(reasoner, true, reason_every_steps, episode_seed)
    }

    /// A driver that records nothing (a replay).
    pub fn replaying(reasoner: &'a mut Reasoner, reason_every_steps: u32) -> Self {
        Self::new(reasoner, false, reason_every_steps, 0)
    }

    /// Passes every verdict's action through the kinematic envelope (`actor::guard`, planned
    /// over the driver's hold time) before it is taken and remembered.
    pub fn with_envelope(mut self, config: actor::GuardConfig) -> Self {
        self.envelope = Some(actor::GuardConfig {
            step_s: 0.1 * f64::from(self.reason_every_steps),
            ..config
        });
        self
    }

    /// Whether the action held now was imposed rather than decided.
    pub fn holds_imposed_action(&self) -> bool {
        self.holds_imposed
    }

    /// Takes `action` at decision `decision` (its index in the episode) whatever the verdict.
    pub fn replacing(mut self, decision: usize, action: MetaAction) -> Self {
        self.replace.retain(|(d, _)| *d != decision);
        self.replace.push((decision, action));
        self
    }

    fn new(
        reasoner: &'a mut Reasoner,
        recording: bool,
        reason_every_steps: u32,
        episode_seed: u64,
    ) -> Self {
        Self {
            reasoner,
            recording,
            reason_every_steps: reason_every_steps.max(1),
            episode_seed,
            replace: Vec::new(),
            envelope: None,
            ears: Ears::default(),
            action: MetaAction::Idle,
            previous: None,
            pending: None,
            candidates: Vec::new(),
            decisions: Vec::new(),
            stats: DriverStats::default(),
            av_progress_m: 0.0,
            holds_imposed: false,
        }
    }

    /// Writes the conflict one step after the pending decision beside it.
    fn settle(&mut self, scene: &SceneFrame) {
        if let Some((index, opponent_id)) = self.pending.take() {
            self.candidates[index].delta_ttcp_next_s = delta_ttcp_of(scene, opponent_id);
        }
    }

    fn decide(&mut self, world: &World, scene: &SceneFrame) -> MetaAction {
        let mut log = DecisionLog {
            step: world.step_count(),
            time_s: world.time_s(),
            action: NO_CONFLICT_ACTION,
            opponent_id: None,
            candidate: None,
        };
        let action = self.decide_logged(world, scene, &mut log);
        let index = self.decisions.len();
        let imposed = self
            .replace
            .iter()
            .find(|(decision, _)| *decision == index)
            .map(|(_, replaced)| *replaced);
        self.holds_imposed = imposed.is_some();
        let action = imposed.unwrap_or(action);
        log.action = action;
        self.decisions.push(log);
        action
    }

    fn decide_logged(
        &mut self,
        world: &World,
        scene: &SceneFrame,
        log: &mut DecisionLog,
    ) -> MetaAction {
        let Some((index, opponent_id)) = world_model::opponent_of(scene) else {
            self.stats.no_conflict += 1;
            return NO_CONFLICT_ACTION;
        };
        log.opponent_id = Some(opponent_id);
        let said = self.ears.latest(opponent_id).map(str::to_string);
        let verdict =
            match self
                .reasoner
                .reason(opponent_id, said.as_deref(), self.previous.as_ref())
            {
                Ok(v) => v,
                // The human is not in the tracker (cannot happen after observe): hold the action.
                Err(_) => return self.action,
            };
        self.stats.decisions += 1;
        self.stats.fallbacks += u32::from(verdict.is_fallback());
        self.stats.reasoner_ns.push(verdict.latency.total_ns);
        let action = match &self.envelope {
            Some(config) => actor::guard(scene, verdict.action, config).0,
            None => verdict.action,
        };
        if self.recording {
            let experience = experience_of(&verdict);
            // Experience texts repeat (intent, style, words and display from small sets).
            let embedding = self.reasoner.understanding().and_then(|u| {
                let mut e = u.embedder.embed_cached(&experience.text()).ok()?;
                memory_index::record::normalise(&mut e).then_some(e)
            });
            let features = ScenarioFeatures::from_scene(scene, index, verdict.intent);
            if let (Some(embedding), Ok(features), Some(delta_now)) =
                (embedding, features, delta_ttcp_of(scene, opponent_id))
            {
                log.candidate = Some(self.candidates.len());
                self.pending = Some((self.candidates.len(), opponent_id));
                self.candidates.push(DecisionCandidate {
                    record: NewRecord {
                        block_style: verdict.style,
                        features,
                        experience,
                        embedding,
                        action,
                        provenance: Provenance {
                            scenario: world.scenario().kind,
                            episode_seed: self.episode_seed,
                            step: world.step_count(),
                            model_tag: verdict.model_tag.clone(),
                            reflection: None,
                        },
                    },
                    delta_ttcp_now_s: delta_now,
                    delta_ttcp_next_s: None,
                });
            }
        }
        self.previous = Some(verdict);
        action
    }
}

impl Policy for ReasonerDriver<'_> {
    fn name(&self) -> &'static str {
        "reasoner-driver"
    }

    fn reset(&mut self, _world: &World) {
        self.reasoner.reset();
        self.ears.clear();
        self.action = MetaAction::Idle;
        self.previous = None;
        self.pending = None;
        self.candidates.clear();
        self.decisions.clear();
        self.holds_imposed = false;
    }

    fn act(&mut self, world: &World) -> AvCommand {
        self.ears.listen(world);
        self.av_progress_m = world.av().s_m;
        let scene = world.scene_frame(u64::from(world.step_count()));
        // The simulator's own frames cannot be malformed; a failure would only lose evidence.
        let _ = self.reasoner.observe(&scene);
        self.settle(&scene);
        if world.step_count().is_multiple_of(self.reason_every_steps) {
            self.action = self.decide(world, &scene);
        }
        AvCommand::Meta(self.action)
    }
}
