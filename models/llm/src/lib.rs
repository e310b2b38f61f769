//! Llama-family GGUF models on candle: the file's own tokenizer, its chat template, greedy
//! decoding.
//!
//! The tokenizer is built from the GGUF metadata (`tokenizer.ggml.tokens`, `.merges`,
//! `.token_type`) as a byte-level BPE without prefix space, digits split one by one, with the
//! control and user-defined tokens added as special tokens. candle's own `TokenizerFromGguf`
//! adds a prefix space, which breaks SmolLM2's chat markup (candle 0.11.1).

use candle_core::quantized::gguf_file;
use candle_core::{Device, Tensor};
use std::path::{Path, PathBuf};
use tokenizers::models::bpe::{BPE, Vocab};
use tokenizers::pre_tokenizers::byte_level::ByteLevel;
use tokenizers::pre_tokenizers::digits::Digits;
use tokenizers::pre_tokenizers::sequence::Sequence;
use tokenizers::{AddedToken, DecoderWrapper, PreTokenizerWrapper, Tokenizer};

mod llama;
pub use llama::{KvCache, Llama, LlamaConfig};

#[derive(Debug, thiserror::Error)]
pub enum LlmError {
    #[error("{path}: {detail}")]
    File { path: PathBuf, detail: String },
    #[error("{path}: not a usable GGUF model: {detail}")]
    BadModel { path: PathBuf, detail: String },
    #[error("{path}: architecture {found:?}; only llama-family GGUF models are supported")]
    Architecture { path: PathBuf, found: String },
    #[error("tokenizer: {0}")]
    Tokenizer(String),
    #[error("model: {0}")]
    Model(#[from] candle_core::Error),
}

/// How the file wants a conversation laid out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChatTemplate {
    /// `<|im_start|>role\ncontent<|im_end|>\n` (SmolLM2, Qwen).
    ChatMl,
    /// `<|start_header_id|>role<|end_header_id|>\n\ncontent<|eot_id|>` (Llama 3).
    Llama3,
}

impl ChatTemplate {
    /// Recognises the template the GGUF declares (`tokenizer.chat_template`).
    pub fn detect(template: Option<&str>) -> Option<ChatTemplate> {
        let t = template.unwrap_or("<|im_start|>");
        if t.contains("<|start_header_id|>") {
            Some(ChatTemplate::Llama3)
        } else if t.contains("<|im_start|>") {
            Some(ChatTemplate::ChatMl)
        } else {
            None
        }
    }

    /// A system + user turn, opened for the assistant's answer.
    pub fn prompt(self, system: &str, user: &str) -> String {
        format!("{}{}", self.system(system), self.user(user))
    }

    /// The opening of a conversation with its system message.
    pub fn system(self, system: &str) -> String {
        match self {
            ChatTemplate::ChatMl => format!("<|im_start|>system\n{system}<|im_end|>\n"),
            ChatTemplate::Llama3 => format!(
                "<|begin_of_text|><|start_header_id|>system<|end_header_id|>\n\n{system}<|eot_id|>"
            ),
        }
    }

    /// A user turn, followed by the opening of the assistant's answer.
    pub fn user(self, user: &str) -> String {
        format!("{}{user}{}", self.user_opening(), self.user_closing())
    }

    /// What comes before a user's words: a cached prompt prefix can end with it, so the
    /// per-call text starts with the words themselves.
    pub fn user_opening(self) -> &'static str {
        match self {
            ChatTemplate::ChatMl => "<|im_start|>user\n",
            ChatTemplate::Llama3 => "<|start_header_id|>user<|end_header_id|>\n\n",
        }
    }

    /// The end of a user turn and the opening of the assistant's answer.
    pub fn user_closing(self) -> &'static str {
        match self {
            ChatTemplate::ChatMl => "<|im_end|>\n<|im_start|>assistant\n",
            ChatTemplate::Llama3 => "<|eot_id|><|start_header_id|>assistant<|end_header_id|>\n\n",
        }
    }

    /// The rest of an assistant turn opened by [`ChatTemplate::user`].
    pub fn assistant(self, answer: &str) -> String {
        format!(
            "{answer}{}{}",
            self.end_of_turn(),
            match self {
                ChatTemplate::ChatMl => "\n",
                ChatTemplate::Llama3 => "",
            }
        )
    }

    /// The token text that ends an assistant turn.
    pub fn end_of_turn(self) -> &'static str {
        match self {
            ChatTemplate::ChatMl => "<|im_end|>",
            ChatTemplate::Llama3 => "<|eot_id|>",
        }
    }
}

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

/// The weight format the model runs in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightFormat {
    /// As the file stores them.
    AsShipped,
    /// Q4_1 (and other 4/5-bit block formats without a fast kernel in candle 0.11) re-quantized
    /// to Q8_0 at load, which candle runs with SIMD.
    Q8_0,
    /// Every matrix expanded to f32 at load: batched prefill runs on candle's f32 GEMM, which
    /// on some CPUs is several times faster than its Q8_0 kernel (four times as much memory).
    F32,
}

/// Re-quantizes slow block formats to Q8_0, writing a new GGUF image in memory.
fn requantize(
    content: &gguf_file::Content,
    file: &mut std::fs::File,
    path: &Path,
    target: candle_core::quantized::GgmlDType,
) -> Result<Vec<u8>, LlmError> {
    use candle_core::quantized::{GgmlDType, QTensor};
    let bad = |e: candle_core::Error| LlmError::BadModel {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    let device = Device::Cpu;
    let mut names: Vec<&String> = content.tensor_infos.keys().collect();
    names.sort();
    let mut tensors: Vec<(String, QTensor)> = Vec::with_capacity(names.len());
    for name in names {
        let q = content.tensor(file, name, &device).map_err(bad)?;
        let convert = match target {
            GgmlDType::F32 => q.dtype() != GgmlDType::F32,
            _ => matches!(
                q.dtype(),
                GgmlDType::Q4_1 | GgmlDType::Q4_0 | GgmlDType::Q5_0 | GgmlDType::Q5_1
            ),
        };
        let fits = target == GgmlDType::F32 || q.shape().dims().last().is_some_and(|d| d % 32 == 0);
        let q = if convert && fits {
            QTensor::quantize(&q.dequantize(&device).map_err(bad)?, target).map_err(bad)?
        } else {
            q
        };
        tensors.push((name.clone(), q));
    }
    let mut metadata: Vec<(&str, &gguf_file::Value)> = content
        .metadata
        .iter()
        .map(|(k, v)| (k.as_str(), v))
        .collect();
    metadata.sort_by(|a, b| a.0.cmp(b.0));
    let tensor_refs: Vec<(&str, &QTensor)> = tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let mut image = std::io::Cursor::new(Vec::new());
    gguf_file::write(&mut image, &metadata, &tensor_refs).map_err(bad)?;
    Ok(image.into_inner())
}

/// A model whose KV cache already holds a fixed prompt prefix; clone-cheap (weights are
/// shared), so every question continues from the same prefix without recomputing it.
#[derive(Clone)]
pub struct PrefixCache {
    cache: KvCache,
    prefix: String,
}

impl PrefixCache {
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    pub fn tokens(&self) -> usize {
        self.cache.len()
    }
}

/// A loaded model ready to continue text.
pub struct Llm {
    model: Llama,
    tokenizer: Tokenizer,
    template: ChatTemplate,
    end_of_turn: u32,
    /// Tokens whose text contains a line break (where one-line answers end).
    newline_tokens: Vec<u32>,
    /// Tokens whose text ends a sentence.
    sentence_end_tokens: Vec<u32>,
    name: String,
    parameters: u64,
    format: WeightFormat,
}

impl std::fmt::Debug for Llm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Llm")
            .field("template", &self.template)
            .finish_non_exhaustive()
    }
}

impl Llm {
    /// Loads any llama-architecture GGUF file, re-quantized to Q8_0 (the fastest format here
    /// that keeps the output; see `bench llm`).
    pub fn load(path: &Path) -> Result<Self, LlmError> {
        Self::load_with(path, WeightFormat::Q8_0)
    }

    /// Loads the model in each fast format, times the Reasoner's kind of work on it (a short
    /// prefill after a cached prefix and two drafted passes) and keeps the faster: which one wins depends on
    /// the CPU (docs/BENCHMARKS.md). Returns the timings in seconds too.
    pub fn load_fastest(path: &Path) -> Result<(Self, Vec<(WeightFormat, f64)>), LlmError> {
        let mut best: Option<(Self, f64)> = None;
        let mut timings = Vec::new();
        for format in [WeightFormat::Q8_0, WeightFormat::F32] {
            let llm = Self::load_with(path, format)?;
            let seconds = llm.time_reasoner_workload()?;
            timings.push((format, seconds));
            if best.as_ref().is_none_or(|(_, b)| seconds < *b) {
                best = Some((llm, seconds));
            }
        }
        match best {
            Some((llm, _)) => Ok((llm, timings)),
            None => Err(LlmError::BadModel {
                path: path.to_path_buf(),
                detail: "no weight format could be timed".into(),
            }),
        }
    }

    /// Seconds for the shape of one deployment verdict, best of two: a 24-token prefill after
    /// a cached 128-token prefix, then two 8-token passes (a message checked against drafts).
    fn time_reasoner_workload(&self) -> Result<f64, LlmError> {
        let text = "The other vehicle is close to the conflict point and keeps its speed while \
            the driver says that they will go first, so the automated vehicle should consider \
            slowing down to let it pass before continuing through the intersection safely. \
            The automated vehicle shows a short message on its display to tell the driver.";
        let mut ids = self.encode(text)?;
        ids.resize(128 + 24 + 16, ids.last().copied().unwrap_or(0));
        let mut prefix = KvCache::default();
        self.model.forward(&ids[..128], &mut prefix, 1)?;
        let mut best = f64::INFINITY;
        for _ in 0..2 {
            let started = std::time::Instant::now();
            let mut cache = prefix.clone();
            self.model.forward(&ids[128..152], &mut cache, 1)?;
            self.model.forward(&ids[152..160], &mut cache, 8)?;
            self.model.forward(&ids[160..168], &mut cache, 8)?;
            best = best.min(started.elapsed().as_secs_f64());
        }
        Ok(best)
    }

    pub fn load_with(path: &Path, format: WeightFormat) -> Result<Self, LlmError> {
        let file_error = |e: std::io::Error| LlmError::File {
            path: path.to_path_buf(),
            detail: format!("{e} (the default model comes from `actor-reasoner models fetch`)"),
        };
        let mut file = std::fs::File::open(path).map_err(file_error)?;
        let content = gguf_file::Content::read(&mut file).map_err(|e| LlmError::BadModel {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        let architecture = content
            .metadata
            .get("general.architecture")
            .and_then(|v| v.to_string().ok())
            .cloned()
            .unwrap_or_default();
        if architecture != "llama" {
            return Err(LlmError::Architecture {
                path: path.to_path_buf(),
                found: architecture,
            });
        }
        let declared = content
            .metadata
            .get("tokenizer.chat_template")
            .and_then(|v| v.to_string().ok())
            .cloned();
        let template =
            ChatTemplate::detect(declared.as_deref()).ok_or_else(|| LlmError::BadModel {
                path: path.to_path_buf(),
                detail: "its chat template is neither ChatML nor Llama 3".into(),
            })?;
        let tokenizer = tokenizer_from_gguf(&content, path)?;
        let name = content
            .metadata
            .get("general.name")
            .and_then(|v| v.to_string().ok())
            .cloned()
            .unwrap_or_else(|| {
                path.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            });
        let parameters = content
            .tensor_infos
            .values()
            .map(|t| t.shape.elem_count() as u64)
            .sum();
        let end_of_turn = tokenizer
            .token_to_id(template.end_of_turn())
            .ok_or_else(|| LlmError::BadModel {
                path: path.to_path_buf(),
                detail: format!("no {} token", template.end_of_turn()),
            })?;
        let device = Device::Cpu;
        let bad = |e: candle_core::Error| LlmError::BadModel {
            path: path.to_path_buf(),
            detail: e.to_string(),
        };
        let model = match format {
            WeightFormat::AsShipped => {
                Llama::from_gguf(&content, &mut file, &device).map_err(bad)?
            }
            WeightFormat::Q8_0 | WeightFormat::F32 => {
                let target = match format {
                    WeightFormat::F32 => candle_core::quantized::GgmlDType::F32,
                    _ => candle_core::quantized::GgmlDType::Q8_0,
                };
                let image = requantize(&content, &mut file, path, target)?;
                let mut reader = std::io::Cursor::new(image);
                let converted = gguf_file::Content::read(&mut reader).map_err(bad)?;
                Llama::from_gguf(&converted, &mut reader, &device).map_err(bad)?
            }
        };
        let newline_tokens = (0..tokenizer.get_vocab_size(true) as u32)
            .filter(|id| {
                tokenizer
                    .id_to_token(*id)
                    .is_some_and(|t| t.contains('\u{010a}') || t.contains('\n'))
            })
            .collect();
        let sentence_end_tokens = (0..tokenizer.get_vocab_size(true) as u32)
            .filter(|id| {
                tokenizer
                    .id_to_token(*id)
                    .is_some_and(|t| t.ends_with(['.', '!', '?']))
            })
            .collect();
        Ok(Self {
            model,
            sentence_end_tokens,
            tokenizer,
            template,
            end_of_turn,
            newline_tokens,
            name,
            parameters,
            format,
        })
    }

    /// The model's name as the file declares it (`general.name`), else the file name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of weights in the file.
    pub fn parameters(&self) -> u64 {
        self.parameters
    }

    pub fn format(&self) -> WeightFormat {
        self.format
    }

    /// A short tag naming the model and the format it runs in, for verdicts and reports.
    pub fn tag(&self) -> String {
        let format = match self.format {
            WeightFormat::AsShipped => "as-shipped",
            WeightFormat::Q8_0 => "q8_0",
            WeightFormat::F32 => "f32",
        };
        format!(
            "{} ({:.0}M, {format})",
            self.name,
            self.parameters as f64 / 1e6
        )
    }

    pub fn tokenizer(&self) -> &Tokenizer {
        &self.tokenizer
    }

    pub fn template(&self) -> ChatTemplate {
        self.template
    }

    /// Runs `ids` through the model from position 0 and returns the last position's logits
    /// (for timing the prefill).
    pub fn prefill(&self, ids: &[u32]) -> Result<Tensor, LlmError> {
        Ok(self.model.forward(ids, &mut KvCache::default(), 1)?)
    }

    pub fn encode(&self, text: &str) -> Result<Vec<u32>, LlmError> {
        Ok(self
            .tokenizer
            .encode(text, false)
            .map_err(|e| LlmError::Tokenizer(e.to_string()))?
            .get_ids()
            .to_vec())
    }

    /// Greedy continuation of `prompt` (raw text, template already applied), at most
    /// `max_tokens` tokens, stopping at the end of the assistant's turn.
    pub fn generate(&self, prompt: &str, max_tokens: usize) -> Result<String, LlmError> {
        let mut continuation = self.continue_fresh();
        continuation.feed(prompt)?;
        continuation.generate(max_tokens, Stop::EndOfTurn)
    }

    /// Runs `prefix` once and keeps the model state after it.
    pub fn cache_prefix(&self, prefix: &str) -> Result<PrefixCache, LlmError> {
        let ids = self.encode(prefix)?;
        let mut cache = KvCache::default();
        if !ids.is_empty() {
            self.model.forward(&ids, &mut cache, 1)?;
        }
        Ok(PrefixCache {
            cache,
            prefix: prefix.to_string(),
        })
    }

    /// Next-token logits after `cache.prefix() + suffix`.
    pub fn logits_after(&self, cache: &PrefixCache, suffix: &str) -> Result<Vec<f32>, LlmError> {
        let mut c = self.continue_from(cache);
        c.feed(suffix)?;
        Ok(c.next_logits()?.to_vec1::<f32>()?)
    }

    /// [`Llm::logits_after`] feeding the suffix one token at a time (for checking the cache).
    pub fn logits_after_stepwise(
        &self,
        cache: &PrefixCache,
        suffix: &str,
    ) -> Result<Vec<f32>, LlmError> {
        let mut c = self.continue_from(cache);
        for id in self.encode(suffix)? {
            c.feed_ids(&[id])?;
        }
        match &c.logits {
            Some(t) => Ok(t.to_vec1::<f32>()?),
            None => Ok(Vec::new()),
        }
    }

    /// Next-token logits after the whole of `prompt`.
    pub fn logits(&self, prompt: &str) -> Result<Vec<f32>, LlmError> {
        let ids = self.encode(prompt)?;
        Ok(self.prefill(&ids)?.squeeze(0)?.to_vec1::<f32>()?)
    }

    /// Log-probability of each option continuing `cache.prefix() + suffix` (summed over the
    /// option's tokens): how the Reasoner makes the model choose among allowed answers instead
    /// of parsing free text.
    pub fn score_options(
        &self,
        cache: &PrefixCache,
        suffix: &str,
        options: &[&str],
    ) -> Result<Vec<f64>, LlmError> {
        let mut continuation = self.continue_from(cache);
        continuation.feed(suffix)?;
        continuation.option_log_probs(options)
    }

    /// Greedy continuation of `cache.prefix() + suffix` without recomputing the prefix. The
    /// suffix is tokenized on its own, so the prefix should end at a token boundary (a newline
    /// or a chat-template marker).
    pub fn generate_after(
        &self,
        cache: &PrefixCache,
        suffix: &str,
        max_tokens: usize,
    ) -> Result<String, LlmError> {
        let mut continuation = self.continue_from(cache);
        continuation.feed(suffix)?;
        continuation.generate(max_tokens, Stop::EndOfTurn)
    }

    /// A text written from the start, nothing cached (the naive path, for comparison).
    pub fn continue_fresh(&self) -> Continuation<'_> {
        Continuation {
            llm: self,
            cache: KvCache::default(),
            logits: None,
        }
    }

    /// A text being written after a cached prefix, fed and decoded piece by piece.
    pub fn continue_from<'a>(&'a self, cache: &PrefixCache) -> Continuation<'a> {
        Continuation {
            llm: self,
            cache: cache.cache.clone(),
            logits: None,
        }
    }
}

/// Where greedy generation stops (besides its token budget).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    /// At the end of the assistant's turn.
    EndOfTurn,
    /// At the end of the turn or of the line, whichever comes first.
    EndOfLine,
    /// Also after the first sentence: a token ending in '.', '!' or '?' is kept and ends it.
    EndOfSentence,
}

/// The model state after a prefix and whatever was fed since: the Reasoner's chain of thought
/// is written field by field into one of these, so nothing is computed twice.
pub struct Continuation<'a> {
    llm: &'a Llm,
    cache: KvCache,
    /// Next-token logits after everything fed so far (None before the first feed).
    logits: Option<Tensor>,
}

/// How a drafted generation went: drafted tokens the model confirmed, and forward passes run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DraftStats {
    /// Tokens written.
    pub tokens: usize,
    pub accepted_tokens: usize,
    pub forward_passes: usize,
    /// The pass that fed the prompt (with a first draft), when there was one.
    pub prompt_pass_ns: u64,
}

impl Continuation<'_> {
    /// Tokens in the context so far (prefix included).
    pub fn position(&self) -> usize {
        self.cache.len()
    }

    /// Appends `text` in one forward pass.
    pub fn feed(&mut self, text: &str) -> Result<(), LlmError> {
        let ids = self.llm.encode(text)?;
        self.feed_ids(&ids)
    }

    /// Appends already tokenized text in one forward pass.
    pub fn feed_ids(&mut self, ids: &[u32]) -> Result<(), LlmError> {
        if ids.is_empty() {
            return Ok(());
        }
        let logits = self.llm.model.forward(ids, &mut self.cache, 1)?;
        self.logits = Some(logits.squeeze(0)?);
        Ok(())
    }

    fn next_logits(&self) -> Result<&Tensor, LlmError> {
        self.logits
            .as_ref()
            .ok_or_else(|| LlmError::Tokenizer("nothing fed after the prefix yet".into()))
    }

    /// Log-probability of each option as the next text (summed over its tokens); the state is
    /// left as it was. A multi-token option costs one forward pass over its tokens.
    pub fn option_log_probs(&self, options: &[&str]) -> Result<Vec<f64>, LlmError> {
        let first = self.next_logits()?;
        let first_log_probs = candle_nn::ops::log_softmax(first, 0)?;
        let mut scores = Vec::with_capacity(options.len());
        for option in options {
            let ids = self.llm.encode(option)?;
            let Some((head, rest)) = ids.split_first() else {
                return Err(LlmError::Tokenizer(format!(
                    "option {option:?} has no tokens"
                )));
            };
            let mut total = first_log_probs.get(*head as usize)?.to_scalar::<f32>()? as f64;
            if !rest.is_empty() {
                let mut cache = self.cache.clone();
                let fed = &ids[..ids.len() - 1];
                let logits = self.llm.model.forward(fed, &mut cache, fed.len())?;
                let log_probs = candle_nn::ops::log_softmax(&logits, 1)?;
                for (row, id) in rest.iter().enumerate() {
                    total += log_probs.get(row)?.get(*id as usize)?.to_scalar::<f32>()? as f64;
                }
            }
            scores.push(total);
        }
        Ok(scores)
    }

    /// Whether `token` ends the text before it is written.
    fn stops(&self, token: u32, stop: Stop) -> bool {
        token == self.llm.end_of_turn
            || (stop != Stop::EndOfTurn && self.llm.newline_tokens.contains(&token))
    }

    /// Whether the text ends after `token` is written.
    fn ends_after(&self, token: u32, stop: Stop) -> bool {
        stop == Stop::EndOfSentence && self.llm.sentence_end_tokens.contains(&token)
    }

    /// Greedy decoding of at most `max_tokens` tokens; the generated tokens (not the stop
    /// token, nor a sentence's closing token with [`Stop::EndOfSentence`]) stay in the context.
    pub fn generate(&mut self, max_tokens: usize, stop: Stop) -> Result<String, LlmError> {
        Ok(self.generate_drafted(max_tokens, stop, &[])?.0)
    }

    /// Greedy decoding that checks drafts: whenever a draft continues the tokens written so
    /// far, its remaining tokens are fed in one forward pass and kept as far as they are what
    /// greedy decoding picks, so the text is the one [`Continuation::generate`] writes (up to
    /// floating-point ties) in fewer passes. Drafts are token sequences, typically earlier
    /// messages, most likely first; one that is wrong costs its length in extra work, nothing
    /// else.
    pub fn generate_drafted(
        &mut self,
        max_tokens: usize,
        stop: Stop,
        drafts: &[Vec<u32>],
    ) -> Result<(String, DraftStats), LlmError> {
        let next = self.next_logits()?.argmax(0)?.to_scalar::<u32>()?;
        self.decode_drafted(
            Vec::new(),
            next,
            max_tokens,
            stop,
            drafts,
            DraftStats::default(),
        )
    }

    /// Feeds `ids` and writes greedily what follows, as [`Continuation::generate_drafted`];
    /// the first draft rides along with `ids` in the same forward pass, so a message that
    /// repeats an earlier one costs one pass in all. `prompt_pass_ns` in the statistics is that
    /// pass; `forward_passes` counts the ones after it.
    pub fn feed_then_generate_drafted(
        &mut self,
        ids: &[u32],
        max_tokens: usize,
        stop: Stop,
        drafts: &[Vec<u32>],
    ) -> Result<(String, DraftStats), LlmError> {
        if ids.is_empty() {
            return self.generate_drafted(max_tokens, stop, drafts);
        }
        let guess = drafts
            .first()
            .map_or(&[][..], |d| &d[..d.len().min(max_tokens)]);
        let started = std::time::Instant::now();
        let mut out = Vec::new();
        let (next, kept, ended) = self.feed_checked(ids, guess, stop, &mut out)?;
        let stats = DraftStats {
            accepted_tokens: kept,
            prompt_pass_ns: started.elapsed().as_nanos() as u64,
            ..DraftStats::default()
        };
        if ended {
            return self.finish(out, stats);
        }
        self.decode_drafted(out, next, max_tokens, stop, drafts, stats)
    }

    /// Feeds `known` (certainly in the text) and `guess` (a draft after it) in one pass, and
    /// keeps the guess as far as greedy decoding agrees, appending it to `out`. Returns the
    /// greedy token after what was kept, how many guessed tokens were kept, and whether a
    /// sentence ended.
    fn feed_checked(
        &mut self,
        known: &[u32],
        guess: &[u32],
        stop: Stop,
        out: &mut Vec<u32>,
    ) -> Result<(u32, usize, bool), LlmError> {
        let fed: Vec<u32> = known.iter().chain(guess).copied().collect();
        let before = self.cache.len();
        let logits = self
            .llm
            .model
            .forward(&fed, &mut self.cache, guess.len() + 1)?;
        // picks[i]: the greedy token after `known` and the first i guessed tokens.
        let picks = llama::argmax_rows(&logits)?;
        let (mut kept, mut ended) = (0, false);
        while !ended
            && kept < guess.len()
            && picks[kept] == guess[kept]
            && !self.stops(guess[kept], stop)
        {
            out.push(guess[kept]);
            ended = self.ends_after(guess[kept], stop);
            kept += 1;
        }
        self.cache.truncate(before + known.len() + kept)?;
        self.logits = Some(logits.get(kept)?);
        Ok((picks[kept], kept, ended))
    }

    fn decode_drafted(
        &mut self,
        mut out: Vec<u32>,
        mut next: u32,
        max_tokens: usize,
        stop: Stop,
        drafts: &[Vec<u32>],
        mut stats: DraftStats,
    ) -> Result<(String, DraftStats), LlmError> {
        while out.len() < max_tokens && !self.stops(next, stop) {
            out.push(next);
            if self.ends_after(next, stop) {
                // Written, not fed: nothing follows a finished sentence here.
                break;
            }
            let room = max_tokens - out.len();
            // The first draft (the caller orders them) that continues what is written.
            let draft = drafts
                .iter()
                .find(|d| d.len() > out.len() && d.starts_with(&out))
                .map_or(&[][..], |d| &d[out.len()..d.len().min(out.len() + room)]);
            let (after, kept, ended) = self.feed_checked(&[next], draft, stop, &mut out)?;
            stats.forward_passes += 1;
            stats.accepted_tokens += kept;
            next = after;
            if ended {
                break;
            }
        }
        self.finish(out, stats)
    }

    fn finish(
        &self,
        out: Vec<u32>,
        mut stats: DraftStats,
    ) -> Result<(String, DraftStats), LlmError> {
        stats.tokens = out.len();
        let text = self
            .llm
            .tokenizer
            .decode(&out, true)
            .map_err(|e| LlmError::Tokenizer(e.to_string()))?;
        Ok((text, stats))
    }
}
