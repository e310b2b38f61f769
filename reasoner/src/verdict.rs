//! What the Reasoner answers about one human, and its shared-memory payload.

use crate::ReasonerMode;
use crate::evidence::SceneEvidence;
use crate::fusion::{ActionSource, IntentSource, StyleSource};
use intent::InstructionReading;
use ipc_schema::{DrivingStyle, HvIntent, MetaAction, ReasonerVerdict};
use serde::{Deserialize, Serialize};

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
