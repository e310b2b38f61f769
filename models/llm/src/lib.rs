//! GGUF language models (the llama, qwen2 and gemma3 architectures) on candle: the file's own
//! tokenizer, its chat template, greedy decoding.
//!
//! The tokenizer is built from the GGUF metadata as the Hugging Face tokenizer the file was
//! converted from: a byte-level BPE split the way `tokenizer.ggml.pre` names (Llama 3,
//! SmolLM, Qwen2, GPT-2) or a SentencePiece BPE from the pieces' scores, with the control and
//! user-defined tokens added. candle's own `TokenizerFromGguf` adds a prefix space and knows
//! no pre-tokenizer, which breaks SmolLM2's chat markup (candle 0.11.1).

// The GGUF reader turns a dependency's panic on malformed input into an error
// (`catch_unwind`): that needs unwinding panics.
#[cfg(not(panic = "unwind"))]
compile_error!(
    "the GGUF reader needs panic = \"unwind\" (see the workspace Cargo.toml's profiles)"
);

use candle_core::quantized::gguf_file;
use candle_core::{Device, Tensor};
use std::path::{Path, PathBuf};
use tokenizers::Tokenizer;

mod decode;
mod template;
mod tokenizer;
mod transformer;

pub use decode::{Continuation, DraftStats, Stop};
pub use template::{
    CHATML_TEMPLATE, ChatTemplate, GEMMA_TEMPLATE, Message, Role, TemplateError, utc_civil_date,
};
pub use tokenizer::tokenizer_from_gguf;
pub use transformer::{Architecture, KvCache, ModelConfig, SlidingWindow, Transformer};

#[derive(Debug, thiserror::Error)]
pub enum LlmError {
    #[error("{path}: {detail}")]
    File { path: PathBuf, detail: String },
    #[error("{path}: not a usable GGUF model: {detail}")]
    BadModel { path: PathBuf, detail: String },
    #[error("{path}: architecture {found:?}; supported: {}", Architecture::NAMES.join(", "))]
    Architecture { path: PathBuf, found: String },
    #[error("tokenizer: {0}")]
    Tokenizer(String),
    #[error("{0}")]
    Template(#[from] TemplateError),
    #[error("model: {0}")]
    Model(#[from] candle_core::Error),
}

/// The weight format the model runs in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightFormat {
    /// As the file stores them.
    AsShipped,
    /// Every matrix re-quantized to Q8_0 at load (from any block format, f16 or bf16), so
    /// all of them run on the int8 kernel (`transformer/int8.rs`).
    Q8_0,
    /// Every matrix expanded to f32 at load: batched prefill runs on candle's f32 GEMM, on
    /// some CPUs faster than the int8 kernel (four times as much memory, slower to decode).
    F32,
}

/// Writes every quantized or half-precision tensor in `target` (Q8_0 or f32), as a new GGUF
/// image in memory.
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
        // Vectors (norms, biases) are f32 in every GGUF and stay so.
        let convert = q.dtype() != target && q.dtype() != GgmlDType::F32;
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

/// Writes the GGUF file at `path` with its weights in `format` to `out` (what `load_with`
/// runs on), so another runtime can be timed on exactly the same weights.
pub fn write_in_format(path: &Path, format: WeightFormat, out: &Path) -> Result<(), LlmError> {
    let file_error = |path: &Path, e: std::io::Error| LlmError::File {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    let mut file = std::fs::File::open(path).map_err(|e| file_error(path, e))?;
    let content = read_gguf(&mut file, path)?;
    let target = match format {
        WeightFormat::AsShipped => {
            std::fs::copy(path, out).map_err(|e| file_error(out, e))?;
            return Ok(());
        }
        WeightFormat::Q8_0 => candle_core::quantized::GgmlDType::Q8_0,
        WeightFormat::F32 => candle_core::quantized::GgmlDType::F32,
    };
    let image = requantize(&content, &mut file, path, target)?;
    std::fs::write(out, image).map_err(|e| file_error(out, e))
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

/// The file's architecture, if this crate runs it.
fn check_architecture(content: &gguf_file::Content, path: &Path) -> Result<Architecture, LlmError> {
    let found = content
        .metadata
        .get("general.architecture")
        .and_then(|v| v.to_string().ok())
        .cloned()
        .unwrap_or_default();
    Architecture::from_name(&found).ok_or_else(|| LlmError::Architecture {
        path: path.to_path_buf(),
        found,
    })
}

/// The file's chat template (`tokenizer.chat_template`; when it declares none, Gemma's for
/// gemma3 and ChatML otherwise, as llama.cpp assumes) with its BOS and EOS tokens and its
/// special tokens.
fn file_template(
    content: &gguf_file::Content,
    tokenizer: &Tokenizer,
    architecture: Architecture,
    path: &Path,
) -> Result<ChatTemplate, LlmError> {
    let token_text = |key: &str| {
        content
            .metadata
            .get(key)
            .and_then(|v| v.to_u32().ok())
            .and_then(|id| tokenizer.id_to_token(id))
            .unwrap_or_default()
    };
    let source = content
        .metadata
        .get("tokenizer.chat_template")
        .and_then(|v| v.to_string().ok())
        .cloned()
        .unwrap_or_else(|| match architecture {
            Architecture::Gemma3 => GEMMA_TEMPLATE.to_string(),
            _ => CHATML_TEMPLATE.to_string(),
        });
    // Any added token, control or user-defined, may be the one that ends a turn.
    let added: Vec<String> = tokenizer
        .get_added_tokens_decoder()
        .values()
        .map(|t| t.content.clone())
        .collect();
    ChatTemplate::new(
        &source,
        &token_text("tokenizer.ggml.bos_token_id"),
        &token_text("tokenizer.ggml.eos_token_id"),
        &added,
    )
    .map_err(|e| LlmError::BadModel {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })
}

/// A GGUF header read by candle, its panics turned into errors: candle 0.11 divides by the
/// file's `general.alignment` (gguf_file.rs, `Content::read`), so a file claiming 0 would stop
/// the Reasoner, and a restarted Reasoner again, rather than fall back to evidence alone.
/// `panic = "unwind"` is pinned in the workspace's profiles for this.
fn read_gguf<R: std::io::Seek + std::io::Read>(
    reader: &mut R,
    path: &Path,
) -> Result<gguf_file::Content, LlmError> {
    let bad = |detail: String| LlmError::BadModel {
        path: path.to_path_buf(),
        detail,
    };
    let alignment_zero = "general.alignment is 0";
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        gguf_file::Content::read(reader)
    }));
    match outcome {
        Ok(read) => read.map_err(|e| bad(e.to_string())),
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic".to_string());
            let why = if what.contains("divide by zero") {
                alignment_zero.to_string()
            } else {
                what
            };
            Err(bad(format!("malformed GGUF header ({why})")))
        }
    }
}

/// The model's weights on the CPU in `format`: as the file stores them, or re-quantized
/// through an in-memory GGUF image.
fn load_weights(
    content: &gguf_file::Content,
    file: &mut std::fs::File,
    path: &Path,
    architecture: Architecture,
    format: WeightFormat,
) -> Result<Transformer, LlmError> {
    let device = Device::Cpu;
    let bad = |e: candle_core::Error| LlmError::BadModel {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    let model = match format {
        WeightFormat::AsShipped => {
            Transformer::from_gguf(content, file, architecture, &device).map_err(bad)?
        }
        WeightFormat::Q8_0 | WeightFormat::F32 => {
            let target = match format {
                WeightFormat::F32 => candle_core::quantized::GgmlDType::F32,
                _ => candle_core::quantized::GgmlDType::Q8_0,
            };
            let image = requantize(content, file, path, target)?;
            let mut reader = std::io::Cursor::new(image);
            let converted = read_gguf(&mut reader, path)?;
            Transformer::from_gguf(&converted, &mut reader, architecture, &device).map_err(bad)?
        }
    };
    Ok(model)
}

/// The ids, in order, of the vocabulary's tokens (added ones included) whose text satisfies
/// `keep`.
fn tokens_where(tokenizer: &Tokenizer, keep: impl Fn(&str) -> bool) -> Vec<u32> {
    (0..tokenizer.get_vocab_size(true) as u32)
        .filter(|id| tokenizer.id_to_token(*id).is_some_and(|t| keep(&t)))
        .collect()
}

/// A loaded model ready to continue text.
pub struct Llm {
    model: Transformer,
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
    /// Loads a llama, qwen2 or gemma3 GGUF file, re-quantized to Q8_0 (the fastest format here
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
        prefix.share();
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
        let content = read_gguf(&mut file, path)?;
        let architecture = check_architecture(&content, path)?;
        let tokenizer = tokenizer_from_gguf(&content, path)?;
        let template = file_template(&content, &tokenizer, architecture, path)?;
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
        let model = load_weights(&content, &mut file, path, architecture, format)?;
        let newline_tokens =
            tokens_where(&tokenizer, |t| t.contains('\u{010a}') || t.contains('\n'));
        let sentence_end_tokens = tokens_where(&tokenizer, |t| t.ends_with(['.', '!', '?']));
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

    pub fn template(&self) -> &ChatTemplate {
        &self.template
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
        cache.share();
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
