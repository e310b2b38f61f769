//! What simulated humans say when they speak a corpus's phrasings instead of the reference's
//! ten sentences.

use crate::EvalError;
use crate::error::Result;
use intent::{InstructionIntent, parse_corpus};
use ipc_schema::CorpusSplit;
use sim::speech::PhraseBook;

/// The name that selects the shipped corpus (data/instructions/phrases.tsv).
pub const SHIPPED_CORPUS: &str = "default";

/// The phrase book of a corpus (`default` or a TSV file) restricted to one split.
pub fn phrase_book(source: &str, split: CorpusSplit) -> Result<PhraseBook> {
    let text = if source == SHIPPED_CORPUS {
        intent::DEFAULT_CORPUS.to_string()
    } else {
        std::fs::read_to_string(source).map_err(EvalError::io(std::path::Path::new(source)))?
    };
    let phrases = parse_corpus(&text)
        .map_err(|e| EvalError::invalid(format!("phrase corpus {source}: {e}")))?;
    let pick = |intent: InstructionIntent| -> Vec<String> {
        phrases
            .iter()
            .filter(|p| p.intent == intent && p.in_split(split))
            .map(|p| p.text.clone())
            .collect()
    };
    PhraseBook::new(
        pick(InstructionIntent::Rush),
        pick(InstructionIntent::Yield),
    )
    .ok_or_else(|| {
        EvalError::invalid(format!(
            "{source}: the {split} split lacks rush or yield phrasings"
        ))
    })
}

/// What the humans speak, for a report.
pub fn describe(source: Option<&str>, split: CorpusSplit) -> String {
    match source {
        None => "reference sentences".into(),
        Some(source) => format!("{source} corpus, {split} split"),
    }
}
