//! The labelled phrase corpus: one phrase per line, its intent and its split.
//!
//! Two readers share it: the intent model, which learns from the training split, and the
//! simulated humans, which speak a split's phrasings (evaluation the held-out split, training
//! the training split). Neither needs a model to parse it, so it lives apart from the intent
//! model and the simulator's process (`ar-world`) links no tensor library for it.

use ipc_schema::{CorpusSplit, HumanPopulation, HvIntent};
use serde::{Deserialize, Serialize};

/// The corpus shipped with the project (`data/instructions/phrases.tsv`).
pub const DEFAULT_CORPUS: &str = include_str!("../../../data/instructions/phrases.tsv");

/// The name that selects the shipped corpus wherever a corpus file is asked for.
pub const SHIPPED_CORPUS: &str = "default";

#[derive(Debug, thiserror::Error)]
pub enum CorpusError {
    #[error("corpus line {line}: {detail}")]
    Line { line: usize, detail: String },
    #[error("reading the phrase corpus {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("phrase corpus {corpus}: {error}")]
    In {
        corpus: String,
        error: Box<CorpusError>,
    },
    #[error("phrase corpus {corpus}: the {split} split lacks rush or yield phrasings")]
    MissingPhrasings { corpus: String, split: CorpusSplit },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InstructionIntent {
    Rush,
    Yield,
    Unclear,
}

impl InstructionIntent {
    pub const ALL: [InstructionIntent; 3] = [
        InstructionIntent::Rush,
        InstructionIntent::Yield,
        InstructionIntent::Unclear,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            InstructionIntent::Rush => "rush",
            InstructionIntent::Yield => "yield",
            InstructionIntent::Unclear => "unclear",
        }
    }

    /// Its position in [`InstructionIntent::ALL`].
    pub fn index(self) -> usize {
        match self {
            InstructionIntent::Rush => 0,
            InstructionIntent::Yield => 1,
            InstructionIntent::Unclear => 2,
        }
    }

    pub fn to_hv_intent(self) -> HvIntent {
        match self {
            InstructionIntent::Rush => HvIntent::Rush,
            InstructionIntent::Yield => HvIntent::Yield,
            InstructionIntent::Unclear => HvIntent::Unknown,
        }
    }
}

impl std::str::FromStr for InstructionIntent {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "rush" => Ok(Self::Rush),
            "yield" => Ok(Self::Yield),
            "unclear" => Ok(Self::Unclear),
            other => Err(format!("unknown intent {other:?} (rush, yield or unclear)")),
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct LabelledPhrase {
    pub intent: InstructionIntent,
    pub held_out: bool,
    pub text: String,
}

impl LabelledPhrase {
    pub fn in_split(&self, split: CorpusSplit) -> bool {
        match split {
            CorpusSplit::Train => !self.held_out,
            CorpusSplit::HeldOut => self.held_out,
            CorpusSplit::All => true,
        }
    }
}

/// Parses the corpus: one phrase per line, `intent<TAB>split<TAB>text`, split `train` or
/// `heldout`; `#` starts a comment line.
pub fn parse_corpus(text: &str) -> Result<Vec<LabelledPhrase>, CorpusError> {
    let mut phrases = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        let bad = |detail: String| CorpusError::Line {
            line: line_no,
            detail,
        };
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let mut fields = line.splitn(3, '\t');
        let (Some(intent), Some(split), Some(phrase)) =
            (fields.next(), fields.next(), fields.next())
        else {
            return Err(bad("expected intent<TAB>split<TAB>text".into()));
        };
        let intent = intent.trim().parse().map_err(bad)?;
        let held_out = match split.trim() {
            "train" => false,
            "heldout" => true,
            other => return Err(bad(format!("split {other:?} is neither train nor heldout"))),
        };
        let phrase = phrase.trim();
        if phrase.is_empty() {
            return Err(bad("empty phrase".into()));
        }
        phrases.push(LabelledPhrase {
            intent,
            held_out,
            text: phrase.to_string(),
        });
    }
    Ok(phrases)
}

/// The corpus `source` names: [`SHIPPED_CORPUS`] or a TSV file, parsed.
pub fn load(source: &str) -> Result<Vec<LabelledPhrase>, CorpusError> {
    if source == SHIPPED_CORPUS {
        return parse_corpus(DEFAULT_CORPUS);
    }
    let text = std::fs::read_to_string(source).map_err(|e| CorpusError::Read {
        path: source.to_string(),
        source: e,
    })?;
    parse_corpus(&text).map_err(|e| CorpusError::In {
        corpus: source.to_string(),
        error: Box::new(e),
    })
}

/// The rush and the yield phrasings of `source` in `split`; an error when either is missing.
pub fn phrasings(
    source: &str,
    split: CorpusSplit,
) -> Result<(Vec<String>, Vec<String>), CorpusError> {
    let phrases = load(source)?;
    let pick = |intent: InstructionIntent| -> Vec<String> {
        phrases
            .iter()
            .filter(|p| p.intent == intent && p.in_split(split))
            .map(|p| p.text.clone())
            .collect()
    };
    let (rush, yield_) = (
        pick(InstructionIntent::Rush),
        pick(InstructionIntent::Yield),
    );
    if rush.is_empty() || yield_.is_empty() {
        return Err(CorpusError::MissingPhrasings {
            corpus: source.to_string(),
            split,
        });
    }
    Ok((rush, yield_))
}

/// The corpus a population's humans speak from: the one chosen, else the shipped corpus for
/// the mixed population (people phrase things their own way) and none for the reference's
/// humans (they speak the reference's ten sentences).
pub fn spoken_by(population: HumanPopulation, chosen: Option<&str>) -> Option<&str> {
    match (chosen, population) {
        (Some(source), _) => Some(source),
        (None, HumanPopulation::Mixed) => Some(SHIPPED_CORPUS),
        (None, HumanPopulation::Reference) => None,
    }
}

/// What the humans speak, for a report.
pub fn describe(source: Option<&str>, split: CorpusSplit) -> String {
    match source {
        None => "reference sentences".into(),
        Some(source) => format!("{source} corpus, {split} split"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_corpus_has_both_intents_in_both_splits() {
        for split in [CorpusSplit::Train, CorpusSplit::HeldOut] {
            let (rush, yield_) = phrasings(SHIPPED_CORPUS, split).expect("shipped corpus");
            assert!(rush.len() > 10 && yield_.len() > 10, "{split}");
        }
        let train = phrasings(SHIPPED_CORPUS, CorpusSplit::Train).expect("train");
        let held = phrasings(SHIPPED_CORPUS, CorpusSplit::HeldOut).expect("held out");
        assert!(
            train.0.iter().all(|p| !held.0.contains(p)),
            "splits overlap"
        );
    }

    #[test]
    fn a_bad_corpus_file_is_named_with_its_line() {
        let dir = std::env::temp_dir().join(format!("phrase-corpus-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let bad = dir.join("bad.tsv");
        std::fs::write(&bad, "rush\ttrain\tgo\nrush\tsometimes\tgo\n").expect("write");
        let e = load(&bad.to_string_lossy())
            .expect_err("bad split")
            .to_string();
        assert!(e.contains("bad.tsv") && e.contains("line 2"), "{e}");
        let only_rush = dir.join("rush.tsv");
        std::fs::write(&only_rush, "rush\theldout\tgo\n").expect("write");
        let e = phrasings(&only_rush.to_string_lossy(), CorpusSplit::HeldOut)
            .expect_err("no yield phrasing")
            .to_string();
        assert!(e.contains("lacks rush or yield"), "{e}");
        let e = load("/nonexistent/phrases.tsv")
            .expect_err("missing")
            .to_string();
        assert!(e.contains("/nonexistent/phrases.tsv"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn mixed_humans_speak_the_shipped_corpus_unless_told_otherwise() {
        assert_eq!(
            spoken_by(HumanPopulation::Mixed, None),
            Some(SHIPPED_CORPUS)
        );
        assert_eq!(spoken_by(HumanPopulation::Reference, None), None);
        assert_eq!(
            spoken_by(HumanPopulation::Reference, Some("mine.tsv")),
            Some("mine.tsv")
        );
    }
}
