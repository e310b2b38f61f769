//! What one memory holds: scenario, experience, action, provenance.

use crate::features::ScenarioFeatures;
use ipc_schema::{DrivingStyle, HvIntent, MetaAction, ScenarioKind};
use serde::{Deserialize, Serialize};

/// The Reasoner's reading of an interaction: the paper's E = [intent, style, instruction, eHMI].
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Experience {
    pub intent: HvIntent,
    pub style: DrivingStyle,
    /// What the human said (empty when silent).
    pub instruction: String,
    /// How those words were understood (`Unknown`: unclear), so that retrieval does not hang
    /// on their exact wording. `None` in records kept before it was stored (schema v1).
    #[serde(default)]
    pub said_intent: Option<HvIntent>,
    /// What the AV showed on its display.
    pub ehmi: String,
}

impl Experience {
    /// The experience description that is embedded: fixed phrasing, numbers removed (as the
    /// reference does), so that equal experiences share one text and one embedding.
    pub fn text(&self) -> String {
        let words = self.instruction.trim();
        let said = match self.said_intent {
            _ if words.is_empty() => "nothing".to_string(),
            None => words.to_string(),
            Some(intent) => format!("{words} (meaning: {})", said_meaning(intent)),
        };
        let raw = format!(
            "The other driver intends to {}. The other driver is {}. The other driver said: {}. The AV displays: {}.",
            self.intent,
            self.style,
            said,
            self.ehmi.trim()
        );
        raw.chars().filter(|c| !c.is_ascii_digit()).collect()
    }
}

fn said_meaning(intent: HvIntent) -> &'static str {
    match intent {
        HvIntent::Rush => "the other driver goes first",
        HvIntent::Yield => "the AV goes first",
        HvIntent::Unknown => "unclear",
    }
}

/// Where a memory came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    pub scenario: ScenarioKind,
    pub episode_seed: u64,
    pub step: u32,
    /// Which Reasoner model made the decision.
    pub model_tag: String,
    /// Set when training replayed this decision because its episode went wrong: the action
    /// kept is the best of those replayed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reflection: Option<Reflection>,
}

/// A decision revisited by counterfactual replay: the episode run again from that decision
/// under each action (the simulator is deterministic), each outcome written down.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reflection {
    /// The action the Reasoner took.
    pub original: MetaAction,
    /// Every action tried, the original's own episode included.
    pub outcomes: Vec<ReplayOutcome>,
}

/// How an episode ended when one decision took `action`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayOutcome {
    pub action: MetaAction,
    pub collision: bool,
    pub dangerous_interactions: u32,
    /// A deadlock, or the step limit reached before the exit.
    pub stalled: bool,
    /// When the AV reached its exit (`None`: it did not).
    pub exit_time_s: Option<f64>,
    /// How far the AV drove along its route (recorded beside the outcome; not ranked, see
    /// [`ReplayOutcome::rank_key`]).
    pub progress_m: f64,
}

impl ReplayOutcome {
    /// Safety first (collision, then dangerous interactions, then stalling), then time: the
    /// lower the key, the better the outcome. The distance driven is not in it: of two stalled
    /// episodes the one that got farther is no better, and ranking by it taught FASTER in close
    /// races (the AV drove on until the episode stalled) that the Actor then followed into
    /// collisions.
    pub fn rank_key(&self) -> (bool, u32, bool, f64) {
        (
            self.collision,
            self.dangerous_interactions,
            self.stalled,
            self.exit_time_s.unwrap_or(f64::INFINITY),
        )
    }

    /// Strictly better than `other` by [`ReplayOutcome::rank_key`].
    pub fn is_better_than(&self, other: &ReplayOutcome) -> bool {
        self.rank_key()
            .partial_cmp(&other.rank_key())
            .is_some_and(|o| o == std::cmp::Ordering::Less)
    }
}

/// A memory before it is stored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NewRecord {
    /// The block it goes to: the HV style the Reasoner inferred.
    pub block_style: DrivingStyle,
    pub features: ScenarioFeatures,
    pub experience: Experience,
    /// Unit-length embedding of `experience.text()` (left out of compact exports, which are
    /// embedded again at import).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub embedding: Vec<f32>,
    pub action: MetaAction,
    pub provenance: Provenance,
}

/// A stored memory. Its embedding lives once per distinct experience text in the [`Memory`].
///
/// [`Memory`]: crate::Memory
#[derive(Clone, Debug, PartialEq)]
pub struct MemoryRecord {
    pub id: u64,
    pub block_style: DrivingStyle,
    pub features: ScenarioFeatures,
    pub experience: Experience,
    pub experience_index: u32,
    pub action: MetaAction,
    pub provenance: Provenance,
}

/// A record as one JSON line (export / import): the embedding travels with it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordJson {
    /// Ignored on import (the store assigns ids).
    #[serde(default)]
    pub id: Option<u64>,
    /// The definition its features follow ([`crate::features::FEATURES_VERSION`]); lines
    /// written before the field existed hold the reference's, version 1.
    #[serde(default = "reference_features_version")]
    pub features_version: u32,
    #[serde(flatten)]
    pub record: NewRecord,
}

fn reference_features_version() -> u32 {
    1
}

/// The dot product of two equally long vectors.
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    // Four accumulators let the compiler vectorise without reassociation rules.
    let mut acc = [0.0f32; 4];
    let chunks = a.len() / 4;
    for i in 0..chunks {
        for j in 0..4 {
            acc[j] += a[4 * i + j] * b[4 * i + j];
        }
    }
    let mut total = acc[0] + acc[1] + acc[2] + acc[3];
    for i in chunks * 4..a.len() {
        total += a[i] * b[i];
    }
    total
}

/// Normalises `v` in place; false if it has no length or is not finite.
pub fn normalise(v: &mut [f32]) -> bool {
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if !(norm.is_finite() && norm > 1e-12) {
        return false;
    }
    // Already unit (e.g. loaded from the store): leave the bits alone.
    if (norm - 1.0).abs() > 1e-6 {
        v.iter_mut().for_each(|x| *x /= norm);
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn experience(instruction: &str, said_intent: Option<HvIntent>) -> Experience {
        Experience {
            intent: HvIntent::Rush,
            style: DrivingStyle::Aggressive,
            instruction: instruction.into(),
            said_intent,
            ehmi: "I will yield 2 times".into(),
        }
    }

    #[test]
    fn the_text_carries_the_understood_intent_next_to_the_words() {
        assert_eq!(
            experience("Not stopping, sorry", Some(HvIntent::Rush)).text(),
            "The other driver intends to rush. The other driver is aggressive. The other driver said: Not stopping, sorry (meaning: the other driver goes first). The AV displays: I will yield  times."
        );
        // Silence reads the same whatever was understood; a schema-1 record keeps its text.
        assert_eq!(
            experience(" ", Some(HvIntent::Yield)).text(),
            experience("", None).text()
        );
        assert_eq!(
            experience("after you", None).text(),
            "The other driver intends to rush. The other driver is aggressive. The other driver said: after you. The AV displays: I will yield  times."
        );
    }
}
