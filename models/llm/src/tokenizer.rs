//! The tokenizer a GGUF file describes: a byte-level BPE from its own vocabulary and merges.

use crate::LlmError;
use candle_core::quantized::gguf_file;
use std::path::Path;
use tokenizers::models::bpe::{BPE, Vocab};
use tokenizers::pre_tokenizers::byte_level::ByteLevel;
use tokenizers::pre_tokenizers::digits::Digits;
use tokenizers::pre_tokenizers::sequence::Sequence;
use tokenizers::{AddedToken, DecoderWrapper, PreTokenizerWrapper, Tokenizer};

fn strings(content: &gguf_file::Content, key: &str, path: &Path) -> Result<Vec<String>, LlmError> {
    let bad = |detail: String| LlmError::BadModel {
        path: path.to_path_buf(),
        detail,
    };
    let value = content
        .metadata
        .get(key)
        .ok_or_else(|| bad(format!("no {key} in the metadata")))?;
    value
        .to_vec()
        .map_err(|e| bad(format!("{key}: {e}")))?
        .iter()
        .map(|v| {
            v.to_string()
                .cloned()
                .map_err(|e| bad(format!("{key}: {e}")))
        })
        .collect()
}

/// The tokenizer a GGUF file describes.
pub fn tokenizer_from_gguf(
    content: &gguf_file::Content,
    path: &Path,
) -> Result<Tokenizer, LlmError> {
    let tokens = strings(content, "tokenizer.ggml.tokens", path)?;
    let merges: Vec<(String, String)> = strings(content, "tokenizer.ggml.merges", path)?
        .into_iter()
        .filter_map(|m| {
            m.split_once(' ')
                .map(|(a, b)| (a.to_string(), b.to_string()))
        })
        .collect();
    let types: Vec<i32> = match content.metadata.get("tokenizer.ggml.token_type") {
        Some(v) => v
            .to_vec()
            .map_err(|e| LlmError::BadModel {
                path: path.to_path_buf(),
                detail: format!("token_type: {e}"),
            })?
            .iter()
            .map(|t| t.to_i32().unwrap_or(1))
            .collect(),
        None => vec![1; tokens.len()],
    };
    let vocab: Vocab = tokens
        .iter()
        .enumerate()
        .map(|(i, t)| (t.clone(), i as u32))
        .collect();
    let bpe = BPE::builder()
        .vocab_and_merges(vocab, merges)
        .build()
        .map_err(|e| LlmError::Tokenizer(e.to_string()))?;
    let mut tokenizer = Tokenizer::new(bpe);
    tokenizer.with_pre_tokenizer(Some(PreTokenizerWrapper::Sequence(Sequence::new(vec![
        PreTokenizerWrapper::Digits(Digits::new(true)),
        PreTokenizerWrapper::ByteLevel(ByteLevel::new(false, true, true)),
    ]))));
    tokenizer.with_decoder(Some(DecoderWrapper::ByteLevel(ByteLevel::default())));
    // GGUF token types: 1 normal, 2 unknown, 3 control, 4 user defined, 5 unused, 6 byte.
    let special: Vec<AddedToken> = tokens
        .iter()
        .zip(&types)
        .filter(|(_, t)| (2..=5).contains(*t))
        .map(|(s, _)| AddedToken::from(s.clone(), true))
        .collect();
    tokenizer
        .add_special_tokens(special)
        .map_err(|e| LlmError::Tokenizer(e.to_string()))?;
    Ok(tokenizer)
}
