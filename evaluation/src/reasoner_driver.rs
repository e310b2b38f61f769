//! The Reasoner drives (training, the paper's Algorithm 1): every `reason_every_steps` steps it
//! reads the scene and decides; the action is held in between. Each decision, once the next
//! step shows whether it tightened the conflict, is offered to the memory's insertion filter.

use crate::{Ears, experience_of};
use actor::NO_CONFLICT_ACTION;
use ipc_schema::{MetaAction, SceneFrame};
use memory_index::{
    InsertionDecision, InsertionPolicy, Memory, NewRecord, Provenance, ScenarioFeatures,
    insertion::Candidate,
};
use reasoner::{Reasoner, Verdict};
use sim::{AvCommand, Policy, World};

/// A decision waiting for the next step to judge it.
struct Pending {
    record: NewRecord,
    opponent_id: u32,
    delta_ttcp_now_s: f64,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct DriverStats {
    pub decisions: u32,
    pub kept: u32,
    pub skipped_tightens: u32,
    pub skipped_duplicate: u32,
    /// Decisions without a conflict ahead (nothing to remember).
    pub no_conflict: u32,
    pub fallbacks: u32,
    pub reasoner_ns: Vec<u64>,
}

pub struct ReasonerDriver<'a> {
    reasoner: &'a mut Reasoner,
    /// The memory so far: insertion decisions compare against it (and against this episode's
    /// kept records, which are pushed into it with provisional ids).
    memory: &'a mut Memory,
    policy: InsertionPolicy,
    reason_every_steps: u32,
    episode_seed: u64,
    ears: Ears,
    action: MetaAction,
    previous: Option<Verdict>,
    pending: Option<Pending>,
    next_provisional_id: u64,
    pub kept: Vec<NewRecord>,
    pub stats: DriverStats,
}

fn delta_ttcp_of(scene: &SceneFrame, vehicle_id: u32) -> Option<f64> {
    let others = scene.others().ok()?;
    let i = others.iter().position(|o| o.vehicle_id == vehicle_id)?;
    let d = scene.conflicts().ok()?[i].delta_ttcp_s;
    d.is_finite().then_some(d)
}

impl<'a> ReasonerDriver<'a> {
    pub fn new(
        reasoner: &'a mut Reasoner,
        memory: &'a mut Memory,
        policy: InsertionPolicy,
        reason_every_steps: u32,
        episode_seed: u64,
    ) -> Self {
        Self {
            reasoner,
            memory,
            policy,
            reason_every_steps: reason_every_steps.max(1),
            episode_seed,
            ears: Ears::default(),
            action: MetaAction::Idle,
            previous: None,
            pending: None,
            next_provisional_id: u64::MAX / 2,
            kept: Vec::new(),
            stats: DriverStats::default(),
        }
    }

    /// Judges the pending decision against the conflict one step later.
    fn settle(&mut self, scene: &SceneFrame) {
        let Some(p) = self.pending.take() else {
            return;
        };
        let Some(delta_next) = delta_ttcp_of(scene, p.opponent_id) else {
            // The human left or the conflict is gone: the decision resolved it.
            self.keep(p.record);
            return;
        };
        let candidate = Candidate {
            scenario: p.record.provenance.scenario,
            block_style: p.record.block_style,
            features: &p.record.features,
            embedding: &p.record.embedding,
            action: p.record.action,
            delta_ttcp_now_s: p.delta_ttcp_now_s,
            delta_ttcp_next_s: delta_next,
        };
        match self.policy.decide(self.memory, &candidate) {
            InsertionDecision::Keep => self.keep(p.record),
            InsertionDecision::SkipTightens => self.stats.skipped_tightens += 1,
            InsertionDecision::SkipDuplicate { .. } => self.stats.skipped_duplicate += 1,
        }
    }

    fn keep(&mut self, record: NewRecord) {
        if self
            .memory
            .push(self.next_provisional_id, record.clone())
            .is_ok()
        {
            self.next_provisional_id += 1;
            self.stats.kept += 1;
            self.kept.push(record);
        }
    }

    fn decide(&mut self, world: &World, scene: &SceneFrame) -> MetaAction {
        let Some((index, opponent_id)) = world_model::opponent_of(scene) else {
            self.stats.no_conflict += 1;
            return NO_CONFLICT_ACTION;
        };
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
        let action = verdict.action;
        let experience = experience_of(&verdict);
        let embedding = self.reasoner.understanding().and_then(|u| {
            let mut e = u.embedder.embed_one(&experience.text()).ok()?;
            memory_index::record::normalise(&mut e).then_some(e)
        });
        let features = ScenarioFeatures::from_scene(scene, index, verdict.intent);
        if let (Some(embedding), Ok(features), Some(delta_now)) =
            (embedding, features, delta_ttcp_of(scene, opponent_id))
        {
            self.pending = Some(Pending {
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
                    },
                },
                opponent_id,
                delta_ttcp_now_s: delta_now,
            });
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
    }

    fn act(&mut self, world: &World) -> AvCommand {
        self.ears.listen(world);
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
