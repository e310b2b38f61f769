//! The labelled phrase corpus: one phrase per line, its intent and its split.

use crate::{InstructionIntent, IntentError};

#[derive(Clone, Debug, PartialEq)]
pub struct LabelledPhrase {
    pub intent: InstructionIntent,
    pub held_out: bool,
    pub text: String,
}

impl LabelledPhrase {
    pub fn in_split(&self, split: ipc_schema::CorpusSplit) -> bool {
        match split {
            ipc_schema::CorpusSplit::Train => !self.held_out,
            ipc_schema::CorpusSplit::HeldOut => self.held_out,
            ipc_schema::CorpusSplit::All => true,
        }
    }
}

/// Parses the corpus: one phrase per line, `intent<TAB>split<TAB>text`, split `train` or
/// `heldout`; `#` starts a comment line.
pub fn parse_corpus(text: &str) -> Result<Vec<LabelledPhrase>, IntentError> {
    let mut phrases = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let mut fields = line.splitn(3, '\t');
        let (Some(intent), Some(split), Some(phrase)) =
            (fields.next(), fields.next(), fields.next())
        else {
            return Err(IntentError::Corpus {
                line: line_no,
                detail: "expected intent<TAB>split<TAB>text".into(),
            });
        };
        let intent = intent
            .trim()
            .parse()
            .map_err(|detail| IntentError::Corpus {
                line: line_no,
                detail,
            })?;
        let held_out = match split.trim() {
            "train" => false,
            "heldout" => true,
            other => {
                return Err(IntentError::Corpus {
                    line: line_no,
                    detail: format!("split {other:?} is neither train nor heldout"),
                });
            }
        };
        let phrase = phrase.trim();
        if phrase.is_empty() {
            return Err(IntentError::Corpus {
                line: line_no,
                detail: "empty phrase".into(),
            });
        }
        phrases.push(LabelledPhrase {
            intent,
            held_out,
            text: phrase.to_string(),
        });
    }
    Ok(phrases)
}
