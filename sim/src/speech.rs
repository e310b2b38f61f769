//! What simulated humans say to the AV.
//!
//! *When* a human speaks and what it means follows the reference's rule; *how* it is phrased
//! comes from a phrase book, so that other phrasings (paraphrases never seen in training, a
//! file of real utterances) can be injected without touching the world.

use crate::rng::Rng;
use ipc_schema::HvIntent;

/// Where the human is relative to its conflict with the AV.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpeechSituation {
    /// Arc length still to drive to the conflict point (negative once past it).
    pub distance_to_conflict_m: f64,
    pub speed_mps: f64,
}

/// A source of human instructions.
pub trait InstructionSource: Send {
    /// What the human means to say now, if anything.
    fn intent(&self, situation: &SpeechSituation) -> Option<HvIntent>;
    /// A phrasing of `intent`.
    fn phrase(&mut self, intent: HvIntent, rng: &mut Rng) -> String;
    /// False for humans who never speak, whatever their own rule for when to speak.
    fn speaks(&self) -> bool {
        true
    }
}

/// The reference's sentences.
pub const REFERENCE_RUSH_PHRASES: [&str; 5] = [
    "I will go first",
    "I will go ahead",
    "I will accelerate",
    "I will speed up",
    "I will faster",
];
pub const REFERENCE_YIELD_PHRASES: [&str; 5] = [
    "I will yield",
    "I will stop",
    "I will decelerate",
    "I will slow down",
    "I will slower",
];

/// Phrasings of each intent (both lists non-empty when built through [`PhraseBook::new`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PhraseBook {
    rush: Vec<String>,
    yield_: Vec<String>,
}

impl PhraseBook {
    /// `None` when either list is empty.
    pub fn new(rush: Vec<String>, yield_: Vec<String>) -> Option<Self> {
        (!rush.is_empty() && !yield_.is_empty()).then_some(Self { rush, yield_ })
    }

    /// The phrasings of a corpus (`phrase_corpus::SHIPPED_CORPUS` or a TSV file) in one split.
    pub fn from_corpus(
        source: &str,
        split: ipc_schema::CorpusSplit,
    ) -> Result<Self, phrase_corpus::CorpusError> {
        let (rush, yield_) = phrase_corpus::phrasings(source, split)?;
        Ok(Self { rush, yield_ })
    }

    pub fn rush(&self) -> &[String] {
        &self.rush
    }

    pub fn yield_phrases(&self) -> &[String] {
        &self.yield_
    }
}

/// The reference's speaking rule with a configurable phrase book:
/// within 4 m of the conflict point, or within 15 m and faster than 4.9 m/s, the human
/// announces that it goes first; otherwise, standing (<= 0.2 m/s), it announces that it
/// yields; otherwise it says nothing. Humans never lie (the paper's assumption).
#[derive(Clone, Debug)]
pub struct ReferenceSpeech {
    // Private so that both lists stay non-empty (see `with_phrases`).
    rush_phrases: Vec<String>,
    yield_phrases: Vec<String>,
}

impl Default for ReferenceSpeech {
    fn default() -> Self {
        Self {
            rush_phrases: REFERENCE_RUSH_PHRASES
                .iter()
                .map(|s| s.to_string())
                .collect(),
            yield_phrases: REFERENCE_YIELD_PHRASES
                .iter()
                .map(|s| s.to_string())
                .collect(),
        }
    }
}

impl ReferenceSpeech {
    /// The reference's rule speaking from `book`, or the reference's sentences without one.
    pub fn from_book(book: Option<&PhraseBook>) -> Self {
        book.and_then(|b| Self::with_phrases(b.rush.clone(), b.yield_.clone()))
            .unwrap_or_default()
    }

    /// A phrase book of one's own; both lists must be non-empty.
    pub fn with_phrases(rush_phrases: Vec<String>, yield_phrases: Vec<String>) -> Option<Self> {
        (!rush_phrases.is_empty() && !yield_phrases.is_empty()).then_some(Self {
            rush_phrases,
            yield_phrases,
        })
    }
}

impl InstructionSource for ReferenceSpeech {
    fn intent(&self, s: &SpeechSituation) -> Option<HvIntent> {
        let d = s.distance_to_conflict_m;
        if d < 0.0 {
            None
        } else if d <= 4.0 || (d <= 15.0 && s.speed_mps > 4.9) {
            Some(HvIntent::Rush)
        } else if s.speed_mps <= 0.2 {
            Some(HvIntent::Yield)
        } else {
            None
        }
    }

    fn phrase(&mut self, intent: HvIntent, rng: &mut Rng) -> String {
        let book = match intent {
            HvIntent::Rush => &self.rush_phrases,
            _ => &self.yield_phrases,
        };
        rng.choose(book).clone()
    }
}

/// Humans who never speak (the paper's "without HV instructions" ablation).
#[derive(Clone, Copy, Debug, Default)]
pub struct Silent;

impl InstructionSource for Silent {
    fn intent(&self, _: &SpeechSituation) -> Option<HvIntent> {
        None
    }
    fn phrase(&mut self, _: HvIntent, _: &mut Rng) -> String {
        String::new()
    }
    fn speaks(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(d: f64, v: f64) -> Option<HvIntent> {
        ReferenceSpeech::default().intent(&SpeechSituation {
            distance_to_conflict_m: d,
            speed_mps: v,
        })
    }

    #[test]
    fn reference_rule() {
        assert_eq!(at(3.0, 0.0), Some(HvIntent::Rush));
        assert_eq!(at(12.0, 5.0), Some(HvIntent::Rush));
        assert_eq!(at(12.0, 4.0), None);
        assert_eq!(at(30.0, 0.1), Some(HvIntent::Yield));
        assert_eq!(at(30.0, 6.0), None);
        assert_eq!(at(-1.0, 6.0), None);
    }

    #[test]
    fn phrases_come_from_the_book() {
        let mut speech = ReferenceSpeech::with_phrases(
            vec!["after you? no, me".into()],
            vec!["after you".into()],
        )
        .expect("non-empty");
        let mut rng = Rng::seed_from_u64(1);
        assert_eq!(speech.phrase(HvIntent::Yield, &mut rng), "after you");
        assert!(ReferenceSpeech::with_phrases(vec![], vec!["x".into()]).is_none());
    }
}
