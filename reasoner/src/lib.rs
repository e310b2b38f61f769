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
pub mod evidence;
pub mod fusion;
pub mod loader;
pub mod observer;
pub mod prompt;

pub use observer::{Observation, ObserverConfig, StyleBelief, StyleObserver};

use drafts::MessageDrafts;
use evidence::{EvidenceTracker, SceneEvidence};
use fusion::{ActionSource, FusedIntent, FusedStyle, IntentSource, StyleSource};
use intent::{InstructionReading, Understanding};
use ipc_schema::{DrivingStyle, HvIntent, MetaAction, ReasonerVerdict, SceneFrame, SchemaError};
use llm::{Llm, LlmError, PrefixCache, Stop};
use prompt::MessageKind;
use serde::{Deserialize, Serialize};
use std::cell::OnceCell;
use std::time::Instant;

/// Training asks for a reasoning line (stored in the memory's experience records); deployment
/// answers the fields only, fastest.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReasonerMode {
    Training,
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

/// What the LLM itself answered (before fusion). The probabilities are `None` where the
/// field was written into the chain rather than asked (deployment with a small model).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LlmAnswer {
    /// [yield, rush]
    pub intent_probabilities: Option<[f64; 2]>,
    pub style_probabilities: Option<[f64; 3]>,
    pub action_probabilities: Option<[f64; 3]>,
    /// The LLM's choice, or the written field when not asked.
    pub intent: HvIntent,
    pub style: DrivingStyle,
    pub action: MetaAction,
    /// The message as generated, before bounding.
    pub ehmi_raw: Option<String>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Latency {
    /// Building and tokenizing the per-scene text.
    pub prompt_ns: u64,
    /// Running it through the model.
    pub prefill_ns: u64,
    /// Scoring the options and generating text.
    pub decode_ns: u64,
    pub total_ns: u64,
    /// Tokens fed for the scene (after the cached prefix).
    pub prompt_tokens: usize,
    /// Tokens generated or scored after it.
    pub decoded_tokens: usize,
    /// Of the message's tokens, those that came from a draft the model confirmed.
    #[serde(default)]
    pub drafted_tokens: usize,
    /// Forward passes that wrote the message.
    #[serde(default)]
    pub message_passes: usize,
}

/// One answer of the Reasoner about one human.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    pub answered_scene_sequence: u64,
    pub hv_vehicle_id: u32,
    pub intent: HvIntent,
    pub intent_source: IntentSource,
    pub rush_probability: f64,
    pub style: DrivingStyle,
    pub style_source: StyleSource,
    pub style_probabilities: [f64; 3],
    /// The LLM's stated reason when it overruled the observer.
    pub style_reason: Option<String>,
    pub action: MetaAction,
    pub action_source: ActionSource,
    pub ehmi: String,
    /// Whether the message was carried over from the previous verdict.
    pub ehmi_reused: bool,
    /// Training mode's reasoning line.
    pub reasoning: Option<String>,
    pub llm: Option<LlmAnswer>,
    pub instruction: Option<String>,
    pub instruction_reading: Option<InstructionReading>,
    pub evidence: SceneEvidence,
    /// Why the model's answer was not usable, when it was not.
    pub fallback: Option<String>,
    pub mode: ReasonerMode,
    pub model_tag: String,
    pub latency: Latency,
}

impl Verdict {
    pub fn is_fallback(&self) -> bool {
        self.fallback.is_some()
    }

    /// The shared-memory payload of this verdict.
    pub fn to_payload(&self) -> ReasonerVerdict {
        let mut v = ReasonerVerdict::new(
            self.answered_scene_sequence,
            self.hv_vehicle_id,
            self.intent,
            self.style,
            self.action,
            &self.ehmi,
        );
        v.set_fallback(self.is_fallback());
        v.model_tag = ipc_schema::ModelTag::new(&self.model_tag);
        v.latency = ipc_schema::LatencySplit {
            prompt_ns: self.latency.prompt_ns,
            prefill_ns: self.latency.prefill_ns,
            decode_ns: self.latency.decode_ns,
            total_ns: self.latency.total_ns,
        };
        v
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

/// A fixed prompt prefix: its tokens and the model state after them.
struct CachedPrompt {
    cache: PrefixCache,
    ids: Vec<u32>,
}

impl CachedPrompt {
    fn new(llm: &Llm, text: &str) -> Result<Self, LlmError> {
        Ok(Self {
            cache: llm.cache_prefix(text)?,
            ids: llm.encode(text)?,
        })
    }
}

/// The LLM with its prompt prefixes, each computed once, when first needed: the chain of
/// thought's, and one per kind of message (deployment with a weightless model).
struct LoadedModel {
    llm: Llm,
    training: bool,
    chain: OnceCell<CachedPrompt>,
    messages: [OnceCell<CachedPrompt>; MessageKind::ALL.len()],
}

impl LoadedModel {
    fn chain(&self) -> Result<&CachedPrompt, LlmError> {
        cached(&self.chain, || {
            CachedPrompt::new(
                &self.llm,
                &prompt::prefix(self.llm.template(), self.training),
            )
        })
    }

    fn message(&self, kind: MessageKind) -> Result<&CachedPrompt, LlmError> {
        cached(&self.messages[kind.index()], || {
            CachedPrompt::new(
                &self.llm,
                &prompt::message_prefix(self.llm.template(), kind),
            )
        })
    }

    /// A continuation of `prompt` with what is still to be fed of it and `turn`: the turn
    /// after the cache, or everything (the naive path).
    fn open<'a>(
        &'a self,
        prompt: &CachedPrompt,
        turn: &[u32],
        reuse_prefix: bool,
    ) -> (llm::Continuation<'a>, Vec<u32>) {
        if reuse_prefix {
            (self.llm.continue_from(&prompt.cache), turn.to_vec())
        } else {
            let whole = prompt.ids.iter().chain(turn).copied().collect();
            (self.llm.continue_fresh(), whole)
        }
    }

    /// A continuation holding `prompt` and `turn`: from the cache, or recomputed whole.
    fn start<'a>(
        &'a self,
        prompt: &CachedPrompt,
        turn: &[u32],
        reuse_prefix: bool,
    ) -> Result<llm::Continuation<'a>, LlmError> {
        let (mut c, fed) = self.open(prompt, turn, reuse_prefix);
        c.feed_ids(&fed)?;
        Ok(c)
    }
}

fn cached<T>(
    cell: &OnceCell<T>,
    make: impl FnOnce() -> Result<T, LlmError>,
) -> Result<&T, LlmError> {
    if let Some(value) = cell.get() {
        return Ok(value);
    }
    let _ = cell.set(make()?);
    cell.get()
        .ok_or_else(|| LlmError::Tokenizer("prompt cache not kept".into()))
}

/// The words of a human and how they were understood; kept until the human says something
/// else, so each sentence is embedded once.
#[derive(Clone, Debug)]
struct Understood {
    text: String,
    reading: Option<InstructionReading>,
}

pub struct Reasoner {
    config: ReasonerConfig,
    model: Option<LoadedModel>,
    understanding: Option<Understanding>,
    tracker: EvidenceTracker,
    understood: Vec<(u32, Understood)>,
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
            understood: Vec::new(),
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
            understood: Vec::new(),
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
        self.tracker = EvidenceTracker::new(self.tracker.config().clone());
        self.understood.clear();
    }

    /// The intent model's reading of what human `hv` said (`None` without an intent model);
    /// kept until the human says something else.
    pub fn understand(&mut self, hv: u32, text: &str) -> Option<InstructionReading> {
        if let Some((_, u)) = self.understood.iter().find(|(id, _)| *id == hv)
            && u.text == text
        {
            return u.reading;
        }
        let reading = self
            .understanding
            .as_ref()
            .and_then(|u| u.model.read(&u.embedder, text).ok());
        self.understood.retain(|(id, _)| *id != hv);
        self.understood.push((
            hv,
            Understood {
                text: text.to_string(),
                reading,
            },
        ));
        reading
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
        let action = fusion::rule_action(intent.intent);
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

    /// Deployment with an LLM whose answers carry no weight (the small default model): the
    /// fields come from the pooled evidence and the rule, written into the chain in one
    /// prefill, and the model writes the eHMI message only (not even that when the previous
    /// message still holds).
    fn ask_model_for_message(
        &self,
        model: &LoadedModel,
        evidence: &SceneEvidence,
        instruction: Option<&str>,
        reading: Option<InstructionReading>,
        previous: Option<&Verdict>,
    ) -> Result<Verdict, String> {
        let llm = &model.llm;
        let err = |e: LlmError| format!("model error: {e}");
        let mut v = self.evidence_verdict(evidence, instruction, reading, previous);
        let action = v.action;
        v.model_tag = llm.tag();
        if let Some(text) = self.reusable_ehmi(previous, v.intent, v.style, action) {
            v.ehmi = text.to_string();
            v.ehmi_reused = true;
            return Ok(v);
        }
        let t0 = Instant::now();
        let kind = MessageKind::of(v.intent, action);
        let turn = prompt::message_turn(llm.template(), evidence.scenario, kind);
        let ids = llm.encode(&turn).map_err(err)?;
        let cached = model.message(kind).map_err(err)?;
        v.latency.prompt_ns = t0.elapsed().as_nanos() as u64;
        let drafts = self.drafts_for(v.intent, v.style, action);
        let (mut c, fed) = model.open(cached, &ids, self.config.reuse_prefix);
        let t1 = Instant::now();
        let (raw, drafted) = c
            .feed_then_generate_drafted(
                &fed,
                self.config.ehmi_max_tokens,
                Stop::EndOfSentence,
                &drafts,
            )
            .map_err(err)?;
        // The prompt's pass also checks the first draft: it counts as prefill.
        v.latency.prefill_ns = drafted.prompt_pass_ns;
        v.latency.decode_ns =
            (t1.elapsed().as_nanos() as u64).saturating_sub(drafted.prompt_pass_ns);
        v.latency.drafted_tokens = drafted.accepted_tokens;
        v.latency.message_passes = drafted.forward_passes;
        v.latency.prompt_tokens = ids.len();
        v.latency.decoded_tokens = drafted.tokens;
        (v.ehmi, v.fallback) = checked_message(&raw, self.config.ehmi_max_words, kind);
        v.llm = Some(LlmAnswer {
            intent_probabilities: None,
            style_probabilities: None,
            action_probabilities: None,
            intent: v.intent,
            style: v.style,
            action,
            ehmi_raw: Some(raw),
        });
        Ok(v)
    }

    #[allow(clippy::too_many_arguments)]
    fn ask_model(
        &self,
        model: &LoadedModel,
        evidence: &SceneEvidence,
        instruction: Option<&str>,
        reading: Option<InstructionReading>,
        previous: Option<&Verdict>,
        weight: f64,
    ) -> Result<Verdict, String> {
        let llm = &model.llm;
        let template = llm.template();
        let err = |e: LlmError| format!("model error: {e}");
        let t0 = Instant::now();
        let mut turn = prompt::scene_turn(evidence, instruction.map(|t| (t, reading)));
        turn.push_str(template.user_closing());
        let training = self.config.mode == ReasonerMode::Training;
        turn.push_str(if training {
            prompt::REASONING_LABEL
        } else {
            "Intention:"
        });
        let ids = llm.encode(&turn).map_err(err)?;
        let chain = model.chain().map_err(err)?;
        let prompt_ns = t0.elapsed().as_nanos() as u64;
        let t1 = Instant::now();
        let mut c = model
            .start(chain, &ids, self.config.reuse_prefix)
            .map_err(err)?;
        let prefill_ns = t1.elapsed().as_nanos() as u64;
        let t2 = Instant::now();
        let after_prompt = c.position();

        let reasoning = if training {
            let text = c
                .generate(self.config.reasoning_max_tokens, Stop::EndOfLine)
                .map_err(err)?;
            c.feed("\nIntention:").map_err(err)?;
            Some(text.trim().to_string()).filter(|t| !t.is_empty())
        } else {
            None
        };

        // Intention: the LLM's reading, then the pooled one written into the chain.
        let intent_scores = c
            .option_log_probs(&prompt::INTENT_OPTIONS.map(|o| o.0))
            .map_err(err)?;
        let intent_p = fusion::normalise(&intent_scores);
        let llm_intent = if intent_p[1] > intent_p[0] {
            HvIntent::Rush
        } else {
            HvIntent::Yield
        };
        let fused_intent: FusedIntent =
            fusion::fuse_intent(evidence, reading.as_ref(), Some(intent_p[1]), weight);
        let chain_intent = match fused_intent.intent {
            HvIntent::Unknown => llm_intent,
            known => known,
        };
        c.feed(&format!("{}\nStyle:", prompt::option_label(chain_intent)))
            .map_err(err)?;

        let style_scores = c
            .option_log_probs(&prompt::STYLE_OPTIONS.map(|o| o.0))
            .map_err(err)?;
        let style_p = fusion::normalise(&style_scores);
        let llm_style_p = [style_p[0], style_p[1], style_p[2]];
        let llm_style = DrivingStyle::ALL[(0..3).fold(1, |b, k| {
            if llm_style_p[k] > llm_style_p[b] {
                k
            } else {
                b
            }
        })];
        let mut fused_style: FusedStyle = fusion::fuse_style(
            evidence,
            Some(llm_style_p),
            weight,
            previous.map(|p| p.style),
        );
        let mut style_reason = None;
        if fused_style.source == StyleSource::Llm && evidence.motion.is_some() {
            // Overruling the observer needs a stated reason; without one the observer stands.
            let mut why = model
                .start(chain, &ids, self.config.reuse_prefix)
                .map_err(err)?;
            why.feed(&format!(
                "{}\nStyle:{}\nWhy not {}:",
                prompt::option_label(chain_intent),
                prompt::style_label(fused_style.style),
                evidence.motion.map_or("general", |b| b.style.as_str()),
            ))
            .map_err(err)?;
            let reason = why.generate(24, Stop::EndOfLine).map_err(err)?;
            let reason = reason.trim();
            if reason.split_whitespace().count() >= 3 {
                style_reason = Some(reason.to_string());
            } else {
                fused_style = fusion::fuse_style(evidence, None, 0.0, previous.map(|p| p.style));
            }
        }
        c.feed(&format!(
            "{}\nAction:",
            prompt::style_label(fused_style.style)
        ))
        .map_err(err)?;

        let action_scores = c
            .option_log_probs(&prompt::ACTION_OPTIONS.map(|o| o.0))
            .map_err(err)?;
        let action_p = fusion::normalise(&action_scores);
        let k = (0..3).fold(0, |b, k| if action_p[k] > action_p[b] { k } else { b });
        let llm_action = prompt::ACTION_OPTIONS[k].1;
        // FASTER into a human who is confidently going first is never taken from the model.
        let contradicts = llm_action == MetaAction::Faster
            && fused_intent.intent == HvIntent::Rush
            && fused_intent.rush_probability >= fusion::CONFIDENT_INTENT;
        let (action, action_source) = if contradicts {
            (fusion::rule_action(HvIntent::Rush), ActionSource::Rule)
        } else {
            (llm_action, ActionSource::Llm)
        };

        let reusable = self.reusable_ehmi(previous, fused_intent.intent, fused_style.style, action);
        let (mut drafted_tokens, mut message_passes) = (0, 0);
        let (ehmi, ehmi_raw, ehmi_reused, fallback) = match reusable {
            Some(text) => (text.to_string(), None, true, None),
            None => {
                c.feed(&format!("{}\neHMI:", prompt::action_label(action)))
                    .map_err(err)?;
                let drafts = self.drafts_for(fused_intent.intent, fused_style.style, action);
                let (raw, drafted) = c
                    .generate_drafted(self.config.ehmi_max_tokens, Stop::EndOfSentence, &drafts)
                    .map_err(err)?;
                drafted_tokens = drafted.accepted_tokens;
                message_passes = drafted.forward_passes;
                let kind = MessageKind::of(fused_intent.intent, action);
                let (text, why) = checked_message(&raw, self.config.ehmi_max_words, kind);
                (text, Some(raw), false, why)
            }
        };
        let decode_ns = t2.elapsed().as_nanos() as u64;
        Ok(Verdict {
            answered_scene_sequence: evidence.scene_sequence,
            hv_vehicle_id: evidence.hv_vehicle_id,
            intent: fused_intent.intent,
            intent_source: fused_intent.source,
            rush_probability: fused_intent.rush_probability,
            style: fused_style.style,
            style_source: fused_style.source,
            style_probabilities: fused_style.probabilities,
            style_reason,
            action,
            action_source,
            ehmi,
            ehmi_reused,
            reasoning,
            llm: Some(LlmAnswer {
                intent_probabilities: Some([intent_p[0], intent_p[1]]),
                style_probabilities: Some(llm_style_p),
                action_probabilities: Some([action_p[0], action_p[1], action_p[2]]),
                intent: llm_intent,
                style: llm_style,
                action: llm_action,
                ehmi_raw,
            }),
            instruction: instruction.map(str::to_string),
            instruction_reading: reading,
            evidence: evidence.clone(),
            fallback,
            mode: self.config.mode,
            model_tag: llm.tag(),
            latency: Latency {
                prompt_ns,
                prefill_ns,
                decode_ns,
                total_ns: 0,
                prompt_tokens: ids.len(),
                decoded_tokens: c.position() - after_prompt,
                drafted_tokens,
                message_passes,
            },
        })
    }
}

/// The eHMI message as the display may show it: one line of printable text with at least one
/// word, cut to `max_words` words; anything else is garbage and says why.
pub fn bound_ehmi(raw: &str, max_words: usize) -> Result<String, String> {
    let line = raw.lines().next().unwrap_or("").trim();
    let cleaned: String = line
        .chars()
        .filter(|c| !matches!(c, '"' | '\u{201c}' | '\u{201d}' | '*'))
        .collect();
    if cleaned.chars().any(|c| c.is_control()) {
        return Err(format!("eHMI message has control characters: {raw:?}"));
    }
    let words: Vec<&str> = cleaned.split_whitespace().collect();
    let wordy = words
        .iter()
        .filter(|w| w.chars().filter(|c| c.is_alphabetic()).count() >= 1)
        .count();
    if words.is_empty() || wordy * 2 < words.len() {
        return Err(format!("eHMI message is not text: {raw:?}"));
    }
    let mut text = words
        .iter()
        .take(max_words)
        .copied()
        .collect::<Vec<_>>()
        .join(" ");
    if words.len() > max_words {
        text = text.trim_end_matches([',', ';', ':']).to_string();
    }
    Ok(text)
}

/// Why `message` cannot be shown for a decision of `kind`, if it says the opposite about who
/// passes first: a display that tells the human "I will go first" while the AV gives way is
/// worse than none. The message is read with the instruction model's role reader, the AV
/// being the speaker ("I will slow down, you go first": the speaker waits, the listener goes).
pub fn message_contradiction(message: &str, kind: MessageKind) -> Option<String> {
    let roles = intent::roles(message);
    let says_av_goes = roles.speaker_goes > 0.0 || roles.listener_waits > 0.0;
    let says_human_goes = roles.listener_goes > 0.0;
    let says_av_waits = roles.speaker_waits > 0.0;
    let wrong = match kind {
        MessageKind::HumanFirst => says_av_goes.then_some("the AV goes first"),
        MessageKind::AvFirstFaster | MessageKind::AvFirstSteady => {
            (says_human_goes || says_av_waits).then_some("the AV gives way")
        }
        MessageKind::AvFirstSlower => says_human_goes.then_some("the human goes first"),
    }?;
    let decided = if kind.human_first() {
        "the AV gives way"
    } else {
        "the AV passes first"
    };
    Some(format!(
        "eHMI message {message:?} says {wrong}, but {decided}"
    ))
}

/// The model's message bounded and checked against the decision, or the kind's rule message
/// with the reason it was not shown.
fn checked_message(raw: &str, max_words: usize, kind: MessageKind) -> (String, Option<String>) {
    match bound_ehmi(raw, max_words) {
        Ok(text) => match message_contradiction(&text, kind) {
            None => (text, None),
            Some(why) => (kind.rule_message().to_string(), Some(why)),
        },
        Err(why) => (kind.rule_message().to_string(), Some(why)),
    }
}

#[cfg(test)]
mod tests {
    use super::{MessageKind, bound_ehmi, message_contradiction};

    #[test]
    fn messages_that_say_the_opposite_of_the_decision_are_caught() {
        for kind in MessageKind::ALL {
            assert_eq!(
                message_contradiction(kind.rule_message(), kind),
                None,
                "{kind:?}"
            );
        }
        for (kind, message) in super::prompt::example_messages() {
            assert_eq!(
                message_contradiction(message, kind),
                None,
                "{kind:?}: {message}"
            );
        }
        let human_first = MessageKind::HumanFirst;
        for wrong in [
            "Thank you, I will go first",
            "I am going first, please wait",
            "I will not let you in, thank you",
            "I will go first, you go first",
        ] {
            assert!(
                message_contradiction(wrong, human_first).is_some(),
                "{wrong}"
            );
        }
        for right in [
            "I will stop, you go first",
            "Go ahead, I am waiting",
            "After you",
        ] {
            assert_eq!(message_contradiction(right, human_first), None, "{right}");
        }
        for wrong in [
            "I will wait for you",
            "I will let you merge",
            "Go ahead, after you",
        ] {
            assert!(
                message_contradiction(wrong, MessageKind::AvFirstFaster).is_some(),
                "{wrong}"
            );
        }
        // Neither party named: nothing to contradict.
        assert_eq!(
            message_contradiction("Hello there", MessageKind::AvFirstSteady),
            None
        );
    }

    #[test]
    fn messages_are_bounded_or_refused() {
        assert_eq!(
            bound_ehmi(" \"I will slow down, you go first\"\nmore", 8).as_deref(),
            Ok("I will slow down, you go first")
        );
        assert_eq!(
            bound_ehmi("one two three four five six seven eight, nine ten", 8).as_deref(),
            Ok("one two three four five six seven eight")
        );
        for garbage in ["", "   ", "!!! ??? ...", "1 2 3 4", "ok\u{7}bell"] {
            assert!(bound_ehmi(garbage, 8).is_err(), "{garbage:?}");
        }
    }
}
