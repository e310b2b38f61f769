//! A decoder-only transformer forward pass on candle ops (the `llama`, `qwen2` and `gemma3`
//! GGUF architectures), with the KV cache kept outside the weights.
//!
//! candle's quantized models keep each layer's cache inside the model and return the logits
//! of the last position only. Here the weights are immutable (one copy, shared by every
//! conversation) and a [`KvCache`] is a value: forking a conversation after a shared prompt
//! prefix copies only what it adds, rolling it back after a rejected draft is a truncation
//! (`kv.rs`). A forward returns the logits of as many trailing positions as asked, which
//! is what checking a drafted continuation in one pass needs.

use candle_core::quantized::{QMatMul, QTensor, gguf_file};
use candle_core::{D, DType, Device, Module, Result, Tensor};

mod config;
mod int8;
mod kv;

pub use config::{Architecture, ModelConfig, SlidingWindow};
use int8::Int8Matrix;
pub use kv::KvCache;

/// The start of an output buffer that the pool's threads write at disjoint places.
#[derive(Clone, Copy)]
struct SharedOut(*mut f32);

impl SharedOut {
    fn new(out: &mut [f32]) -> Self {
        SharedOut(out.as_mut_ptr())
    }

    /// # Safety
    /// `offset` within the buffer, which outlives every use; no two threads write one place.
    unsafe fn at(self, offset: usize) -> *mut f32 {
        unsafe { self.0.add(offset) }
    }
}
// SAFETY: the users write disjoint places (see `at`).
unsafe impl Sync for SharedOut {}
unsafe impl Send for SharedOut {}

/// A weight matrix on the kernel that multiplies its format fastest here: Q8_0 on ours
/// (`int8`), every other format on candle's.
enum Linear {
    Candle(QMatMul),
    Int8(Int8Matrix),
}

impl Linear {
    fn new(tensor: QTensor) -> Result<Self> {
        if let Some(matrix) = Int8Matrix::from_qtensor(&tensor)? {
            return Ok(Linear::Int8(matrix));
        }
        Ok(Linear::Candle(QMatMul::from_qtensor(tensor)?))
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match self {
            Linear::Candle(matrix) => matrix.forward(x),
            Linear::Int8(matrix) => matrix.forward(x),
        }
    }
}

struct Layer {
    attn_norm: Tensor,
    wq: Linear,
    wk: Linear,
    wv: Linear,
    /// Biases of q, k and v (Qwen2's).
    qkv_bias: Option<(Tensor, Tensor, Tensor)>,
    /// Gemma 3's per-head norms of q and k.
    qk_norm: Option<(Tensor, Tensor)>,
    wo: Linear,
    /// Gemma 3's norms of the attention's and the feed-forward's outputs.
    post_norms: Option<(Tensor, Tensor)>,
    ffn_norm: Tensor,
    w_gate: Linear,
    w_up: Linear,
    w_down: Linear,
}

impl Layer {
    /// Block `i`'s weights; the tensors an architecture adds are required for it.
    fn read<R: std::io::Seek + std::io::Read>(
        content: &gguf_file::Content,
        reader: &mut R,
        i: usize,
        architecture: Architecture,
        device: &Device,
    ) -> Result<Self> {
        let mut tensor = |name: &str| content.tensor(reader, &format!("blk.{i}.{name}"), device);
        let mut matrix =
            |part: &str| -> Result<Linear> { Linear::new(tensor(&format!("{part}.weight"))?) };
        let (wq, wk, wv, wo) = (
            matrix("attn_q")?,
            matrix("attn_k")?,
            matrix("attn_v")?,
            matrix("attn_output")?,
        );
        let (w_gate, w_up, w_down) = (matrix("ffn_gate")?, matrix("ffn_up")?, matrix("ffn_down")?);
        let mut vector = |name: &str| -> Result<Tensor> { tensor(name)?.dequantize(device) };
        let attn_norm = vector("attn_norm.weight")?;
        let ffn_norm = vector("ffn_norm.weight")?;
        let qkv_bias = if architecture == Architecture::Qwen2 {
            Some((
                vector("attn_q.bias")?,
                vector("attn_k.bias")?,
                vector("attn_v.bias")?,
            ))
        } else {
            None
        };
        let (qk_norm, post_norms) = if architecture == Architecture::Gemma3 {
            (
                Some((vector("attn_q_norm.weight")?, vector("attn_k_norm.weight")?)),
                Some((
                    vector("post_attention_norm.weight")?,
                    vector("post_ffw_norm.weight")?,
                )),
            )
        } else {
            (None, None)
        };
        Ok(Layer {
            attn_norm,
            wq,
            wk,
            wv,
            qkv_bias,
            qk_norm,
            wo,
            post_norms,
            ffn_norm,
            w_gate,
            w_up,
            w_down,
        })
    }
}

/// The weights of a model.
pub struct Transformer {
    config: ModelConfig,
    embedding: Tensor,
    layers: Vec<Layer>,
    norm: Tensor,
    output: Linear,
    /// Rotary tables `(cos, sin)` of the global layers and, with a sliding window, of the
    /// sliding ones.
    rotary: (Tensor, Tensor),
    sliding_rotary: Option<(Tensor, Tensor)>,
    device: Device,
}

impl Transformer {
    /// Reads the weights of a GGUF of `architecture` (any of candle's tensor formats).
    pub fn from_gguf<R: std::io::Seek + std::io::Read>(
        content: &gguf_file::Content,
        reader: &mut R,
        architecture: Architecture,
        device: &Device,
    ) -> Result<Self> {
        let config = ModelConfig::from_metadata(content, architecture)?;
        let layers_n = config.layers;
        let mut tensor = |name: &str| content.tensor(reader, name, device);
        let embedding_q = tensor("token_embd.weight")?;
        let embedding = embedding_q.dequantize(device)?;
        let norm = tensor("output_norm.weight")?.dequantize(device)?;
        let output = match tensor("output.weight") {
            Ok(t) => Linear::new(t)?,
            // Tied embeddings (SmolLM2, small Qwen2).
            Err(_) => Linear::new(embedding_q)?,
        };
        // Llama 3.1's rope scaling, as llama.cpp's converter stores it: one divisor per
        // rotary frequency.
        let frequency_factors = match tensor("rope_freqs.weight") {
            Ok(t) => Some(t.dequantize(device)?),
            Err(_) => None,
        };
        let layers = (0..layers_n)
            .map(|i| Layer::read(content, reader, i, architecture, device))
            .collect::<Result<Vec<_>>>()?;
        let rotary = rotary_tables(
            &config,
            config.rope_base,
            config.rope_linear_factor,
            frequency_factors.as_ref(),
            device,
        )?;
        let sliding_rotary = match &config.sliding_window {
            Some(sliding) => Some(rotary_tables(
                &config,
                sliding.rope_base,
                1.0,
                None,
                device,
            )?),
            None => None,
        };
        // Gemma scales its embeddings by the width's square root.
        let embedding = if architecture == Architecture::Gemma3 {
            (embedding * (config.width as f64).sqrt())?
        } else {
            embedding
        };
        Ok(Self {
            config,
            embedding,
            layers,
            norm,
            output,
            rotary,
            sliding_rotary,
            device: device.clone(),
        })
    }

    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// Feeds `ids` after what `cache` holds, appends them to it and returns the next-token
    /// logits after each of the last `logit_positions` of them: `(logit_positions, vocab)`.
    pub fn forward(
        &self,
        ids: &[u32],
        cache: &mut KvCache,
        logit_positions: usize,
    ) -> Result<Tensor> {
        let seq = ids.len();
        if cache.layers() != self.layers.len() {
            // A cache another model wrote (or a fresh one).
            cache.clear();
        }
        let start = cache.len();
        if seq == 0 || logit_positions == 0 || logit_positions > seq {
            candle_core::bail!("forward of {seq} tokens asked for {logit_positions} logit rows");
        }
        if start + seq > self.config.context {
            candle_core::bail!(
                "context of {} tokens exceeds the model's {}",
                start + seq,
                self.config.context
            );
        }
        let x = match self.layers_forward(ids, cache) {
            Ok(x) => x,
            Err(e) => {
                // Layers fed before the failure hold positions the others lack.
                cache.cut_layers(start);
                return Err(e);
            }
        };
        cache.advance(seq);
        let last = x.narrow(1, seq - logit_positions, logit_positions)?;
        let last = candle_nn::ops::rms_norm(&last, &self.norm, self.config.rms_eps)?;
        self.output.forward(&last)?.squeeze(0)
    }

    /// Every block over `ids` after what `cache` holds, appending each block's keys and
    /// values to it: the last block's output `(1, seq, width)`.
    fn layers_forward(&self, ids: &[u32], cache: &mut KvCache) -> Result<Tensor> {
        let (seq, start) = (ids.len(), cache.len());
        let input = Tensor::new(ids, &self.device)?;
        let mut x = self.embedding.embedding(&input)?.unsqueeze(0)?;
        let narrow = |(cos, sin): &(Tensor, Tensor)| -> Result<(Tensor, Tensor)> {
            Ok((cos.narrow(0, start, seq)?, sin.narrow(0, start, seq)?))
        };
        let rotary = narrow(&self.rotary)?;
        let sliding_rotary = match &self.sliding_rotary {
            Some(tables) => Some(narrow(tables)?),
            None => None,
        };
        let eps = self.config.rms_eps;
        for (i, layer) in self.layers.iter().enumerate() {
            let sliding = self.config.sliding_window.filter(|s| s.is_sliding(i));
            let rotary = match (sliding, &sliding_rotary) {
                (Some(_), Some(tables)) => tables,
                _ => &rotary,
            };
            let h = candle_nn::ops::rms_norm(&x, &layer.attn_norm, eps)?;
            let seen = Seen {
                cache: &mut *cache,
                layer: i,
                window: sliding.map(|s| s.window),
            };
            let mut attn = self.attention(layer, &h, seen, rotary)?;
            if let Some((after_attention, _)) = &layer.post_norms {
                attn = candle_nn::ops::rms_norm(&attn, after_attention, eps)?;
            }
            x = (x + attn)?;
            let h = candle_nn::ops::rms_norm(&x, &layer.ffn_norm, eps)?;
            let gate = layer.w_gate.forward(&h)?;
            // Gemma's feed-forward gates with GELU (tanh approximation), the others with SiLU.
            let gate = if self.config.architecture == Architecture::Gemma3 {
                gate.gelu()?
            } else {
                candle_nn::ops::silu(&gate)?
            };
            let up = layer.w_up.forward(&h)?;
            let mut ffn = layer.w_down.forward(&(gate * up)?)?;
            if let Some((_, after_ffn)) = &layer.post_norms {
                ffn = candle_nn::ops::rms_norm(&ffn, after_ffn, eps)?;
            }
            x = (x + ffn)?;
        }
        Ok(x)
    }

    fn attention(
        &self,
        layer: &Layer,
        h: &Tensor,
        seen: Seen<'_>,
        (cos, sin): &(Tensor, Tensor),
    ) -> Result<Tensor> {
        let c = &self.config;
        let (_, seq, _) = h.dims3()?;
        let start = seen.cache.len();
        let split = |t: Tensor, heads: usize| -> Result<Tensor> {
            t.reshape((1, seq, heads, c.head_width))?
                .transpose(1, 2)?
                .contiguous()
        };
        let (mut q, mut k, mut v) = (
            layer.wq.forward(h)?,
            layer.wk.forward(h)?,
            layer.wv.forward(h)?,
        );
        if let Some((bq, bk, bv)) = &layer.qkv_bias {
            q = q.broadcast_add(bq)?;
            k = k.broadcast_add(bk)?;
            v = v.broadcast_add(bv)?;
        }
        let (mut q, mut k, v) = (
            split(q, c.heads)?,
            split(k, c.kv_heads)?,
            split(v, c.kv_heads)?,
        );
        if let Some((q_norm, k_norm)) = &layer.qk_norm {
            q = candle_nn::ops::rms_norm(&q, q_norm, c.rms_eps)?;
            k = candle_nn::ops::rms_norm(&k, k_norm, c.rms_eps)?;
        }
        // GGUF llama stores q and k for the interleaved rotary convention, the others for
        // halves.
        let rotate = if c.architecture.rotates_halves() {
            candle_nn::rotary_emb::rope
        } else {
            candle_nn::rotary_emb::rope_i
        };
        let q = rotate(&q, cos, sin)?;
        let k = rotate(&k, cos, sin)?;
        let flat = |t: &Tensor| -> Result<Vec<f32>> { t.flatten_all()?.to_vec1::<f32>() };
        // (1, kv_heads, seq, head_width): each KV head's new positions in a row.
        seen.cache
            .append(seen.layer, &flat(&k)?, &flat(&v)?, c.kv_heads, c.head_width);
        let view = seen.cache.view(seen.layer);
        let heads = kv::Heads {
            heads: c.heads,
            kv_heads: c.kv_heads,
            head_width: c.head_width,
            scale: c.attention_scale as f32,
            window: seen.window,
        };
        let y = kv::attend(view, &flat(&q)?, start, heads);
        let y = Tensor::from_vec(y, (1, seq, c.heads * c.head_width), &self.device)?;
        layer.wo.forward(&y)
    }
}

/// What one layer's attention sees: the cache (which it extends) and, for a sliding layer,
/// its window.
struct Seen<'a> {
    cache: &'a mut KvCache,
    layer: usize,
    window: Option<usize>,
}

/// `(cos, sin)` for every position: rotary base `base`, positions divided by
/// `linear_factor`, each frequency divided by its factor in `frequency_factors`.
fn rotary_tables(
    config: &ModelConfig,
    base: f32,
    linear_factor: f32,
    frequency_factors: Option<&Tensor>,
    device: &Device,
) -> Result<(Tensor, Tensor)> {
    let half: Vec<f32> = (0..config.head_width)
        .step_by(2)
        .map(|i| 1.0 / base.powf(i as f32 / config.head_width as f32) / linear_factor)
        .collect();
    let mut inverse = Tensor::new(half.as_slice(), device)?.reshape((1, half.len()))?;
    if let Some(factors) = frequency_factors {
        if factors.elem_count() != half.len() {
            candle_core::bail!(
                "rope_freqs has {} factors for {} rotary frequencies",
                factors.elem_count(),
                half.len()
            );
        }
        inverse = inverse.broadcast_div(&factors.reshape((1, half.len()))?)?;
    }
    let positions = Tensor::arange(0, config.context as u32, device)?
        .to_dtype(DType::F32)?
        .reshape((config.context, 1))?;
    let angles = positions.matmul(&inverse)?;
    Ok((angles.cos()?, angles.sin()?))
}

/// `n` values in [-1, 1) from a fixed seed (the kernels' tests).
#[cfg(test)]
fn pseudo_random(n: usize, seed: u64) -> Vec<f32> {
    let mut state = seed;
    (0..n)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// Index of the largest value of each row of `(rows, vocab)` logits.
pub fn argmax_rows(logits: &Tensor) -> Result<Vec<u32>> {
    logits.argmax(D::Minus1)?.to_vec1::<u32>()
}
