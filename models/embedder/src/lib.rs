//! all-MiniLM-L6-v2 sentence embeddings on candle's BERT: mean pooling over the real tokens,
//! then L2 normalisation (what sentence-transformers does), batched.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use candle_transformers::models::bert::{BertModel, Config, DTYPE};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use tokenizers::{PaddingParams, PaddingStrategy, Tokenizer, TruncationParams};

/// Longest input kept, in tokens (the model was trained on up to 256 word pieces).
pub const MAX_TOKENS: usize = 256;
/// all-MiniLM-L6-v2's embedding size.
pub const EMBEDDING_DIM: usize = 384;

#[derive(Debug, thiserror::Error)]
pub enum EmbedderError {
    #[error("{path}: {detail} (run `actor-reasoner models fetch`)")]
    Missing { path: PathBuf, detail: String },
    #[error("{path}: not a usable {what}: {detail}")]
    BadFile {
        path: PathBuf,
        what: &'static str,
        detail: String,
    },
    #[error("tokenizer: {0}")]
    Tokenizer(String),
    #[error("model: {0}")]
    Model(#[from] candle_core::Error),
}

pub struct Embedder {
    model: BertModel,
    tokenizer: Tokenizer,
    device: Device,
    dim: usize,
    /// [`Embedder::embed_cached`]'s embeddings by text.
    cache: std::sync::Mutex<HashMap<String, Vec<f32>>>,
}

/// Texts [`Embedder::embed_cached`] keeps before it starts afresh (the experience texts and
/// phrasings of a run number in the hundreds; a flood of new words cannot grow it further).
pub const CACHED_TEXTS: usize = 4096;

fn read(path: &Path) -> Result<Vec<u8>, EmbedderError> {
    std::fs::read(path).map_err(|e| EmbedderError::Missing {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })
}

impl std::fmt::Debug for Embedder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Embedder")
            .field("dim", &self.dim)
            .finish_non_exhaustive()
    }
}

impl Embedder {
    /// Loads `config.json`, `model.safetensors` and `tokenizer.json` from `dir`.
    pub fn load(dir: &Path) -> Result<Self, EmbedderError> {
        let config_path = dir.join("config.json");
        let config: Config =
            serde_json::from_slice(&read(&config_path)?).map_err(|e| EmbedderError::BadFile {
                path: config_path.clone(),
                what: "BERT configuration",
                detail: e.to_string(),
            })?;
        let dim = serde_json::from_slice::<serde_json::Value>(&read(&config_path)?)
            .ok()
            .and_then(|v| v["hidden_size"].as_u64())
            .unwrap_or(384) as usize;
        let weights_path = dir.join("model.safetensors");
        let device = Device::Cpu;
        // Read into memory rather than mmap: no unsafe, and 90 MB is nothing here.
        let vb = VarBuilder::from_buffered_safetensors(read(&weights_path)?, DTYPE, &device)
            .map_err(|e| EmbedderError::BadFile {
                path: weights_path.clone(),
                what: "safetensors file",
                detail: e.to_string(),
            })?;
        let model = BertModel::load(vb, &config).map_err(|e| EmbedderError::BadFile {
            path: weights_path.clone(),
            what: "BERT model",
            detail: e.to_string(),
        })?;
        let tokenizer_path = dir.join("tokenizer.json");
        let mut tokenizer =
            Tokenizer::from_bytes(read(&tokenizer_path)?).map_err(|e| EmbedderError::BadFile {
                path: tokenizer_path.clone(),
                what: "tokenizer",
                detail: e.to_string(),
            })?;
        // The packaged tokenizer pads every input to 128 tokens: pad a batch to its longest.
        tokenizer.with_padding(Some(PaddingParams {
            strategy: PaddingStrategy::BatchLongest,
            ..PaddingParams::default()
        }));
        tokenizer
            .with_truncation(Some(TruncationParams {
                max_length: MAX_TOKENS,
                ..TruncationParams::default()
            }))
            .map_err(|e| EmbedderError::Tokenizer(e.to_string()))?;
        Ok(Self {
            model,
            tokenizer,
            device,
            dim,
            cache: Default::default(),
        })
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Unit-length embeddings of `texts`, one batch.
    pub fn embed(&self, texts: &[&str]) -> Result<Vec<Vec<f32>>, EmbedderError> {
        if texts.is_empty() {
            return Ok(Vec::new());
        }
        let encodings = self
            .tokenizer
            .encode_batch(texts.to_vec(), true)
            .map_err(|e| EmbedderError::Tokenizer(e.to_string()))?;
        let n = encodings.len();
        let len = encodings
            .iter()
            .map(|e| e.get_ids().len())
            .max()
            .unwrap_or(0);
        let mut ids = Vec::with_capacity(n * len);
        let mut mask = Vec::with_capacity(n * len);
        for e in &encodings {
            ids.extend(e.get_ids().iter().map(|&x| x as i64));
            mask.extend(e.get_attention_mask().iter().map(|&x| x as i64));
        }
        let ids = Tensor::from_vec(ids, (n, len), &self.device)?;
        let mask = Tensor::from_vec(mask, (n, len), &self.device)?;
        let types = ids.zeros_like()?;
        let hidden = self.model.forward(&ids, &types, Some(&mask))?;
        // Mean over real tokens only.
        let mask_f = mask.to_dtype(DType::F32)?.unsqueeze(2)?;
        let summed = hidden.broadcast_mul(&mask_f)?.sum(1)?;
        let counts = mask_f.sum(1)?.clamp(1e-9, f64::INFINITY)?;
        let mean = summed.broadcast_div(&counts)?;
        let norms = mean
            .sqr()?
            .sum_keepdim(1)?
            .sqrt()?
            .clamp(1e-12, f64::INFINITY)?;
        let unit = mean.broadcast_div(&norms)?;
        Ok(unit.to_vec2::<f32>()?)
    }

    /// One text.
    pub fn embed_one(&self, text: &str) -> Result<Vec<f32>, EmbedderError> {
        Ok(self.embed(&[text])?.pop().unwrap_or_default())
    }

    /// The remembered embedding of `text`, if [`Embedder::embed_cached`] computed it: never
    /// runs the model.
    pub fn cached(&self, text: &str) -> Option<Vec<f32>> {
        // A poisoned lock only means another thread panicked mid-insert: the map is still whole.
        self.cache
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(text)
            .cloned()
    }

    /// [`Embedder::embed_one`], remembered: a text met again (an experience, a phrasing) is
    /// not run through the model again. At most [`CACHED_TEXTS`] texts are kept.
    pub fn embed_cached(&self, text: &str) -> Result<Vec<f32>, EmbedderError> {
        if let Some(known) = self.cached(text) {
            return Ok(known);
        }
        let embedded = self.embed_one(text)?;
        let mut cache = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        if cache.len() >= CACHED_TEXTS {
            cache.clear();
        }
        cache.insert(text.to_string(), embedded.clone());
        Ok(embedded)
    }
}
