//! The Reasoner: `scene + latest HV instruction + previous verdict -> verdict`.
//!
//! The LLM writes the paper's chain of thought field by field into one continuation of a
//! cached prefix: the enumerated fields are chosen by scoring the allowed options (so the
//! answer is always one of them), the eHMI message is generated greedily and bounded. The
//! style and intent of the verdict are pooled with the observer's and the instruction model's
//! evidence ([`fusion`]). Any failure of the model (an error, a rambling or empty message)
//! gives a verdict marked as a fallback, built from the evidence alone; nothing here panics on
//! what the model writes.

pub mod calibration;
pub mod cases;
pub mod drafts;
mod ehmi;
pub mod evidence;
pub mod fusion;
pub mod loader;
pub mod observer;
pub mod prompt;
mod thinking;
mod verdict;

pub use ehmi::{bound_ehmi, message_contradiction};
pub use observer::{Observation, ObserverConfig, StyleBelief, StyleObserver};
pub use verdict::{Latency, LlmAnswer, Verdict};

use drafts::MessageDrafts;
use evidence::{EvidenceTracker, SceneEvidence};
use fusion::{ActionSource, FusedIntent, FusedStyle};
use intent::{HeardWords, InstructionReading, Understanding};
use ipc_schema::{DrivingStyle, HvIntent, MetaAction, SceneFrame, SchemaError};
use llm::{Llm, LlmError};
use prompt::MessageKind;
use serde::{Deserialize, Serialize};
use std::cell::OnceCell;
use std::time::Instant;
use thinking::LoadedModel;

/// Training asks for a reasoning line (stored in the memory's experience records); deployment
/// answers the fields only, fastest.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReasonerMode {
    Training,
    /// What the services run.
    #[default]
    Deployment,
}

impl std::str::FromStr for ReasonerMode {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, String> {
        match text {
            "training" => Ok(ReasonerMode::Training),
            "deployment" => Ok(ReasonerMode::Deployment),
            _ => Err(format!("{text:?} is not a mode: training or deployment")),
        }
    }
}

impl std::fmt::Display for ReasonerMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ReasonerMode::Training => "training",
            ReasonerMode::Deployment => "deployment",
        })
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReasonerConfig {
    pub mode: ReasonerMode,
    /// Weight of the LLM's own answers in the style and intent pools; `None` chooses by model
    /// size: 0 below [`LARGE_MODEL_PARAMETERS`], 1 from there on.
    pub llm_weight: Option<f64>,
    /// Words kept of the eHMI message.
    pub ehmi_max_words: usize,
    /// Tokens the eHMI message may take before it counts as rambling.
    pub ehmi_max_tokens: usize,
    pub reasoning_max_tokens: usize,
    /// Keep the previous verdict's model-written message when intent, style and action are
    /// unchanged: a display that rewrites itself every cycle is no message at all.
    pub reuse_ehmi: bool,
    /// Continue from the KV cache of the fixed prefix (false: recompute the whole prompt on
    /// every call, the naive path `bench reasoner` compares against).
    pub reuse_prefix: bool,
    /// Check earlier messages as drafts when writing the eHMI (same text, fewer passes).
    #[serde(default = "enabled")]
    pub draft_messages: bool,
    /// Who writes the eHMI message: the model, or the rule's sentence for the action.
    #[serde(default)]
    pub ehmi: ipc_schema::EhmiSource,
}

fn enabled() -> bool {
    true
}

impl Default for ReasonerConfig {
    fn default() -> Self {
        Self {
            mode: ReasonerMode::Deployment,
            llm_weight: None,
            ehmi_max_words: 8,
            ehmi_max_tokens: 14,
            reasoning_max_tokens: 48,
            reuse_ehmi: true,
            reuse_prefix: true,
            draft_messages: true,
            ehmi: ipc_schema::EhmiSource::Model,
        }
    }
}

/// From this many weights on, the LLM's answers count in the pools by default.
pub const LARGE_MODEL_PARAMETERS: u64 = 1_000_000_000;

/// The weight of the LLM's answers: as configured, else by the model's size.
fn llm_weight(configured: Option<f64>, parameters: Option<u64>) -> f64 {
    match (configured, parameters) {
        (Some(w), _) => w.max(0.0),
        (None, Some(p)) if p >= LARGE_MODEL_PARAMETERS => 1.0,
        _ => 0.0,
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ReasonerError {
    #[error("scene: {0}")]
    Scene(#[from] SchemaError),
    #[error("human {0} is not in the last scene")]
    UnknownHuman(u32),
    #[error("no scene observed yet")]
    NoScene,
    #[error("model: {0}")]
    Model(#[from] LlmError),
}

pub struct Reasoner {
    config: ReasonerConfig,
    model: Option<LoadedModel>,
    understanding: Option<Understanding>,
    tracker: EvidenceTracker,
    /// What each human said last and how it was read (each sentence is read once).
    heard: HeardWords,
    drafts: MessageDrafts,
}

impl Reasoner {
    /// A Reasoner on `llm` (its prompt prefix is computed here, once).
    pub fn new(
        llm: Llm,
        understanding: Option<Understanding>,
        config: ReasonerConfig,
        observer: ObserverConfig,
    ) -> Result<Self, ReasonerError> {
        let mut examples = Vec::new();
        for (kind, message) in prompt::example_messages() {
            examples.push((kind, llm.encode(&format!(" {message}"))?));
        }
        let training = config.mode == ReasonerMode::Training;
        let reasoner = Self {
            config,
            model: Some(LoadedModel {
                training,
                llm,
                chain: OnceCell::new(),
                messages: Default::default(),
            }),
            understanding,
            tracker: EvidenceTracker::new(observer),
            heard: HeardWords::default(),
            drafts: MessageDrafts::new(examples),
        };
        reasoner.warm_up()?;
        Ok(reasoner)
    }

    /// Computes the prompt prefixes this Reasoner's mode uses (done by [`Reasoner::new`], so
    /// that no verdict pays for it).
    pub fn warm_up(&self) -> Result<(), ReasonerError> {
        let Some(model) = &self.model else {
            return Ok(());
        };
        if self.message_only() {
            for kind in MessageKind::ALL {
                model.message(kind)?;
            }
        } else {
            model.chain()?;
        }
        Ok(())
    }

    /// Deployment with a weightless model: the model writes the message only.
    fn message_only(&self) -> bool {
        self.config.mode == ReasonerMode::Deployment && self.llm_weight() == 0.0
    }

    /// A Reasoner without a language model: every verdict comes from the evidence and is
    /// marked as a fallback (how the service degrades when the model file is unusable).
    pub fn without_model(
        understanding: Option<Understanding>,
        config: ReasonerConfig,
        observer: ObserverConfig,
    ) -> Self {
        Self {
            config,
            model: None,
            understanding,
            tracker: EvidenceTracker::new(observer),
            heard: HeardWords::default(),
            drafts: MessageDrafts::default(),
        }
    }

    pub fn config(&self) -> &ReasonerConfig {
        &self.config
    }

    pub fn model_tag(&self) -> String {
        self.model
            .as_ref()
            .map_or_else(|| "no model".to_string(), |m| m.llm.tag())
    }

    /// Tokens in the cached prefix of the chain of thought (0 before it is first needed).
    pub fn prefix_tokens(&self) -> usize {
        self.model
            .as_ref()
            .and_then(|m| m.chain.get())
            .map_or(0, |p| p.cache.tokens())
    }

    fn llm_weight(&self) -> f64 {
        llm_weight(
            self.config.llm_weight,
            self.model.as_ref().map(|m| m.llm.parameters()),
        )
    }

    /// Feeds one scene frame to the evidence (cheap: call it for every frame, reasoning or not).
    pub fn observe(&mut self, scene: &SceneFrame) -> Result<(), ReasonerError> {
        Ok(self.tracker.observe(scene)?)
    }

    pub fn understanding(&self) -> Option<&Understanding> {
        self.understanding.as_ref()
    }

    pub fn tracker(&self) -> &EvidenceTracker {
        &self.tracker
    }

    /// Forgets every human (a new encounter); the model and its cached prefix stay.
    pub fn reset(&mut self) {
        self.reset_with(self.tracker.config().clone());
    }

    /// Forgets every human and reads the next ones with `observer` (training meets humans of
    /// both populations with one Reasoner).
    pub fn reset_with(&mut self, observer: ObserverConfig) {
        self.tracker = EvidenceTracker::new(observer);
        self.heard.clear();
    }

    /// The intent model's reading of what human `hv` said (`None` without an intent model);
    /// kept until the human says something else.
    pub fn understand(&mut self, hv: u32, text: &str) -> Option<InstructionReading> {
        let understanding = self.understanding.as_ref();
        self.heard.hear(hv, text, None, |words| {
            understanding.and_then(|u| u.model.read(&u.embedder, words).ok())
        });
        self.heard.of(hv).1.copied()
    }

    /// Reasons about human `hv_vehicle_id` in the last observed scene.
    pub fn reason(
        &mut self,
        hv_vehicle_id: u32,
        instruction: Option<&str>,
        previous: Option<&Verdict>,
    ) -> Result<Verdict, ReasonerError> {
        let started = Instant::now();
        let evidence = self
            .tracker
            .evidence(hv_vehicle_id)?
            .ok_or(ReasonerError::UnknownHuman(hv_vehicle_id))?;
        let instruction = instruction.map(str::trim).filter(|t| !t.is_empty());
        let reading = instruction.and_then(|t| self.understand(hv_vehicle_id, t));
        let previous = previous.filter(|p| p.hv_vehicle_id == hv_vehicle_id);
        let weight = self.llm_weight();
        let mut verdict = match &self.model {
            Some(model) => {
                let answer = if self.message_only() {
                    self.ask_model_for_message(model, &evidence, instruction, reading, previous)
                } else {
                    self.ask_model(model, &evidence, instruction, reading, previous, weight)
                };
                match answer {
                    Ok(v) => v,
                    Err(e) => {
                        self.verdict_from_evidence(&evidence, instruction, reading, previous, e)
                    }
                }
            }
            None => self.verdict_from_evidence(
                &evidence,
                instruction,
                reading,
                previous,
                "no language model loaded".into(),
            ),
        };
        self.remember_message(&verdict);
        verdict.latency.total_ns = started.elapsed().as_nanos() as u64;
        Ok(verdict)
    }

    /// Keeps a message the model wrote as a draft for the next ones.
    fn remember_message(&mut self, verdict: &Verdict) {
        let (Some(model), Some(raw)) = (
            &self.model,
            verdict.llm.as_ref().and_then(|a| a.ehmi_raw.as_deref()),
        ) else {
            return;
        };
        if verdict.is_fallback() || verdict.ehmi_reused {
            return;
        }
        if let Ok(tokens) = model.llm.encode(raw) {
            self.drafts
                .remember((verdict.intent, verdict.style, verdict.action), tokens);
        }
    }

    /// The drafts for a message about this decision (none when drafting is off).
    fn drafts_for(
        &self,
        intent: HvIntent,
        style: DrivingStyle,
        action: MetaAction,
    ) -> Vec<Vec<u32>> {
        if self.config.draft_messages {
            self.drafts.for_decision((intent, style, action))
        } else {
            Vec::new()
        }
    }

    /// Observes `scene` and reasons about its opponent (the human of highest risk) or `hv`.
    pub fn reason_on(
        &mut self,
        scene: &SceneFrame,
        hv: Option<u32>,
        instruction: Option<&str>,
        previous: Option<&Verdict>,
    ) -> Result<Verdict, ReasonerError> {
        self.observe(scene)?;
        let id = match hv {
            Some(id) => id,
            None => {
                let others = scene.others()?;
                let index = world_model::select_opponent(scene)?.unwrap_or(0);
                others
                    .get(index)
                    .map(|o| o.vehicle_id)
                    .ok_or(ReasonerError::NoScene)?
            }
        };
        self.reason(id, instruction, previous)
    }

    /// A verdict from decided fields, to be completed by the caller.
    #[allow(clippy::too_many_arguments)]
    fn verdict(
        &self,
        evidence: &SceneEvidence,
        instruction: Option<&str>,
        reading: Option<InstructionReading>,
        intent: FusedIntent,
        style: FusedStyle,
        action: MetaAction,
        action_source: ActionSource,
        ehmi: String,
    ) -> Verdict {
        Verdict {
            answered_scene_sequence: evidence.scene_sequence,
            hv_vehicle_id: evidence.hv_vehicle_id,
            intent: intent.intent,
            intent_source: intent.source,
            rush_probability: intent.rush_probability,
            style: style.style,
            style_source: style.source,
            style_probabilities: style.probabilities,
            style_reason: None,
            action,
            action_source,
            ehmi,
            ehmi_reused: false,
            reasoning: None,
            llm: None,
            instruction: instruction.map(str::to_string),
            instruction_reading: reading,
            evidence: evidence.clone(),
            fallback: None,
            mode: self.config.mode,
            model_tag: self.model_tag(),
            latency: Latency::default(),
        }
    }

    /// The verdict when the model cannot answer: the pooled evidence, the rule's action and
    /// message, marked as a fallback with the reason.
    fn verdict_from_evidence(
        &self,
        evidence: &SceneEvidence,
        instruction: Option<&str>,
        reading: Option<InstructionReading>,
        previous: Option<&Verdict>,
        why: String,
    ) -> Verdict {
        let mut v = self.evidence_verdict(evidence, instruction, reading, previous);
        v.fallback = Some(why);
        v
    }

    /// The fields the evidence decides without the LLM: pooled words and motion, the rule's
    /// action and message.
    fn evidence_verdict(
        &self,
        evidence: &SceneEvidence,
        instruction: Option<&str>,
        reading: Option<InstructionReading>,
        previous: Option<&Verdict>,
    ) -> Verdict {
        let intent = fusion::fuse_intent(evidence, reading.as_ref(), None, 0.0);
        let style = fusion::fuse_style(evidence, None, 0.0, previous.map(|p| p.style));
        let action = fusion::scene_rule_action(intent.intent, evidence);
        self.verdict(
            evidence,
            instruction,
            reading,
            intent,
            style,
            action,
            ActionSource::Rule,
            action.rule_message().to_string(),
        )
    }

    /// The previous verdict's message, when it may stand for the decided fields.
    fn reusable_ehmi<'p>(
        &self,
        previous: Option<&'p Verdict>,
        intent: HvIntent,
        style: DrivingStyle,
        action: MetaAction,
    ) -> Option<&'p str> {
        previous
            .filter(|p| {
                self.config.reuse_ehmi
                    && !p.is_fallback()
                    && p.intent == intent
                    && p.style == style
                    && p.action == action
            })
            .map(|p| p.ehmi.as_str())
    }
}
