//! The Actor: the fast half of the Actor-Reasoner. Every tick it retrieves the AV's action
//! from the memory the Reasoner built in simulation, in the block of the human's inferred
//! style, by two-layer retrieval (the paper's Section IV-C), with the experience embedding
//! cached until the experience text changes. The same code acts in `eval` and in `ar-actor`.
//!
//! - [`Actor`]: one retrieval per tick from a [`Belief`] about the opponent.
//! - [`belief`]: the belief held between ticks (from a verdict payload and the words heard).
//! - [`guard`]: the optional kinematic envelope around the retrieved action.

#![forbid(unsafe_code)]

pub mod belief;
pub use world_model::guard;

pub use belief::HeldBelief;
pub use guard::{GuardConfig, GuardOverride, guard};

use embedder::Embedder;
use intent::InstructionReading;
use ipc_schema::{DrivingStyle, EmptyLayerRule, HvIntent, MetaAction};
use memory_index::{Experience, Memory, Query, RetrievalMode, ScenarioFeatures};
use std::time::Instant;

/// Without a conflict ahead the AV drives on to its cruising speed.
pub const NO_CONFLICT_ACTION: MetaAction = MetaAction::Faster;

/// The experience before any verdict: nothing known, the general block, what was said and
/// how it was understood.
pub fn initial_experience(
    instruction: Option<&str>,
    reading: Option<&InstructionReading>,
) -> Experience {
    Experience {
        intent: HvIntent::Unknown,
        style: ipc_schema::DrivingStyle::General,
        instruction: instruction.unwrap_or_default().to_string(),
        said_intent: said_intent(reading),
        ehmi: String::new(),
    }
}

/// The intent the words were understood as; words the model could not read are "unclear".
pub fn said_intent(reading: Option<&InstructionReading>) -> Option<HvIntent> {
    Some(reading.map_or(HvIntent::Unknown, |r| r.intent.to_hv_intent()))
}

/// What the Actor believes about its opponent when it retrieves.
pub struct Belief<'a> {
    pub experience: &'a Experience,
    pub style: DrivingStyle,
    pub intent: HvIntent,
}

/// An experience text's embedding, as its source has it.
#[derive(Clone, Debug, PartialEq)]
pub enum ExperienceEmbedding {
    Ready(Vec<f32>),
    /// Being computed off the tick: the Actor keeps the last experience's meanwhile.
    Pending,
    Failed,
}

/// Where the Actor gets experience embeddings: the [`Embedder`] itself (it waits for the
/// model: evaluation, training), or a source that never waits (the `ar-actor` service).
pub trait ExperienceEmbedder {
    fn experience_embedding(&self, text: &str) -> ExperienceEmbedding;
}

impl ExperienceEmbedder for Embedder {
    fn experience_embedding(&self, text: &str) -> ExperienceEmbedding {
        self.embed_cached(text)
            .map_or(ExperienceEmbedding::Failed, ExperienceEmbedding::Ready)
    }
}

/// One retrieval's outcome.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    pub action: MetaAction,
    /// The memory record acted on; `None` for a fallback action.
    pub record_id: Option<u64>,
    /// Time spent embedding a changed experience text (`None`: the cached one was reused).
    pub embed_ns: Option<u64>,
    /// Time of the memory search itself (`None`: no search ran).
    pub retrieval_ns: Option<u64>,
    /// What the search was asked and found (`None`: no search ran).
    pub retrieval: Option<(ScenarioFeatures, memory_index::Retrieval)>,
    /// The experience changed and its embedding is not ready: the last one was used.
    pub experience_pending: bool,
}

/// The Actor: two-layer retrieval from the memory, with the experience embedding cached
/// until the experience text changes. The same code acts in `eval` and in `ar-actor`.
pub struct Actor<'m> {
    memory: &'m Memory,
    mode: RetrievalMode,
    experience_text: String,
    experience_embedding: Vec<f32>,
}

impl<'m> Actor<'m> {
    pub fn new(memory: &'m Memory, mode: RetrievalMode) -> Self {
        Self {
            memory,
            mode,
            experience_text: String::new(),
            experience_embedding: Vec::new(),
        }
    }

    /// The action for `scene` against the human at `opponent_index` among its others. Without
    /// an embedder, or when the search fails, the Actor slows down (the empty-layer rule).
    pub fn decide(
        &mut self,
        scenario: ipc_schema::ScenarioKind,
        scene: &ipc_schema::SceneFrame,
        opponent_index: usize,
        belief: &Belief<'_>,
        embedder: Option<&dyn ExperienceEmbedder>,
    ) -> Decision {
        let mut decision = Decision {
            action: MetaAction::Slower,
            record_id: None,
            embed_ns: None,
            retrieval_ns: None,
            retrieval: None,
            experience_pending: false,
        };
        let text = belief.experience.text();
        if text != self.experience_text {
            let started = Instant::now();
            let looked_up = embedder.map_or(ExperienceEmbedding::Failed, |e| {
                e.experience_embedding(&text)
            });
            decision.embed_ns = Some(started.elapsed().as_nanos() as u64);
            let looked_up = match looked_up {
                ExperienceEmbedding::Ready(mut v) => {
                    if memory_index::record::normalise(&mut v) {
                        ExperienceEmbedding::Ready(v)
                    } else {
                        ExperienceEmbedding::Failed
                    }
                }
                other => other,
            };
            match looked_up {
                ExperienceEmbedding::Ready(v) => {
                    self.experience_embedding = v;
                    self.experience_text = text;
                }
                ExperienceEmbedding::Pending if !self.experience_embedding.is_empty() => {
                    decision.experience_pending = true;
                }
                _ => return decision,
            }
        }
        let features = match ScenarioFeatures::from_scene(scene, opponent_index, belief.intent) {
            Ok(f) => f,
            Err(memory_index::features::FeatureError::NoConflict { .. }) => {
                decision.action = NO_CONFLICT_ACTION;
                return decision;
            }
            // Corrupt or non-finite scene data: the safe action, never "faster".
            Err(_) => return decision,
        };
        let query = Query {
            scenario,
            style: belief.style,
            features,
            experience_embedding: &self.experience_embedding,
        };
        let started = Instant::now();
        let result = self.memory.retrieve(&query, self.mode, false);
        decision.retrieval_ns = Some(started.elapsed().as_nanos() as u64);
        if let Ok(r) = result {
            decision.action = r.action;
            if r.record_id.is_none()
                && self.memory.config().empty_rule == EmptyLayerRule::SlowerWhenNeeded
                && guard::braking_can_wait(scene, &GuardConfig::default())
            {
                decision.action = MetaAction::Idle;
            }
            decision.record_id = r.record_id;
            decision.retrieval = Some((features, r));
        }
        decision
    }

    /// The experience text whose embedding layer 2 compares now.
    pub fn experience_text(&self) -> &str {
        &self.experience_text
    }

    /// Forgets the cached experience (a new encounter).
    pub fn reset(&mut self) {
        self.experience_text.clear();
        self.experience_embedding.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::{
        ConflictData, ConflictKind, ScenarioKind, SceneFrame, VehicleRole, VehicleState,
    };

    /// A scene whose conflict data arrived corrupt (NaN) must not make the Actor speed up.
    #[test]
    fn corrupt_scene_data_gives_the_safe_action() {
        let memory = Memory::new(4, memory_index::RetrievalConfig::default());
        let mut actor = Actor::new(&memory, RetrievalMode::TwoLayer);
        let mut scene = SceneFrame::new(
            ScenarioKind::Intersection,
            VehicleState::new(100, VehicleRole::Av, "n2-straight"),
        );
        let mut conflict = ConflictData::none(101);
        conflict.set_kind(ConflictKind::Crossing);
        conflict.delta_ttcp_s = f64::NAN;
        scene
            .push_other(
                VehicleState::new(101, VehicleRole::Hv, "e2-straight"),
                conflict,
            )
            .expect("room");
        let experience = crate::initial_experience(None, None);
        // The experience embedding is cached already: no embedder needed for this call.
        actor.experience_text = experience.text();
        actor.experience_embedding = vec![0.5; 4];
        let decision = actor.decide(
            ScenarioKind::Intersection,
            &scene,
            0,
            &Belief {
                experience: &experience,
                style: DrivingStyle::General,
                intent: HvIntent::Unknown,
            },
            None,
        );
        assert_eq!(decision.action, MetaAction::Slower);
        assert_eq!(decision.record_id, None);
    }

    /// A source that is still computing every embedding (the service's background reader).
    struct StillComputing;

    impl ExperienceEmbedder for StillComputing {
        fn experience_embedding(&self, _: &str) -> ExperienceEmbedding {
            ExperienceEmbedding::Pending
        }
    }

    #[test]
    fn a_pending_embedding_keeps_the_last_experience_and_none_gives_the_safe_action() {
        let memory = Memory::new(4, memory_index::RetrievalConfig::default());
        let mut actor = Actor::new(&memory, RetrievalMode::TwoLayer);
        let scene = SceneFrame::new(
            ScenarioKind::Intersection,
            VehicleState::new(100, VehicleRole::Av, "n2-straight"),
        );
        let said = crate::initial_experience(Some("after you"), None);
        let belief = Belief {
            experience: &said,
            style: DrivingStyle::General,
            intent: HvIntent::Unknown,
        };
        let first = actor.decide(
            ScenarioKind::Intersection,
            &scene,
            0,
            &belief,
            Some(&StillComputing),
        );
        assert!(!first.experience_pending, "nothing to keep yet");
        assert_eq!(first.action, MetaAction::Slower);
        let before = crate::initial_experience(None, None);
        actor.experience_text = before.text();
        actor.experience_embedding = vec![0.5; 4];
        let second = actor.decide(
            ScenarioKind::Intersection,
            &scene,
            0,
            &belief,
            Some(&StillComputing),
        );
        assert!(second.experience_pending);
        assert_eq!(
            actor.experience_text,
            before.text(),
            "asked again next tick"
        );
    }

    /// A silent memory brakes at once under the reference's rule, and only once braking can
    /// no longer wait under `slower-when-needed`.
    #[test]
    fn a_silent_memory_brakes_when_the_rule_says() {
        let scene = |av_distance_m: f64| {
            let mut ego = VehicleState::new(100, VehicleRole::Av, "n2-straight");
            ego.speed_mps = 8.0;
            let mut scene = SceneFrame::new(ScenarioKind::Intersection, ego);
            let mut hv = VehicleState::new(101, VehicleRole::Hv, "e2-straight");
            hv.speed_mps = 8.0;
            let mut conflict = ConflictData::none(101);
            conflict.set_kind(ConflictKind::Crossing);
            conflict.ego_distance_to_conflict_m = av_distance_m;
            conflict.other_distance_to_conflict_m = av_distance_m - 10.0;
            scene.push_other(hv, conflict).expect("room");
            scene
        };
        let experience = crate::initial_experience(None, None);
        let belief = Belief {
            experience: &experience,
            style: DrivingStyle::General,
            intent: HvIntent::Unknown,
        };
        let decide = |rule: EmptyLayerRule, av_distance_m: f64| {
            let memory = Memory::new(
                4,
                memory_index::RetrievalConfig {
                    empty_rule: rule,
                    ..Default::default()
                },
            );
            let mut actor = Actor::new(&memory, RetrievalMode::TwoLayer);
            actor.experience_text = experience.text();
            actor.experience_embedding = vec![0.5; 4];
            let d = actor.decide(
                ScenarioKind::Intersection,
                &scene(av_distance_m),
                0,
                &belief,
                None,
            );
            assert_eq!(d.record_id, None, "a fallback");
            d.action
        };
        assert_eq!(decide(EmptyLayerRule::Slower, 60.0), MetaAction::Slower);
        assert_eq!(
            decide(EmptyLayerRule::SlowerWhenNeeded, 60.0),
            MetaAction::Idle
        );
        assert_eq!(
            decide(EmptyLayerRule::SlowerWhenNeeded, 20.0),
            MetaAction::Slower
        );
    }
}
