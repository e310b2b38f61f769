//! A llama forward pass on candle ops, with the KV cache kept outside the weights.
//!
//! candle's `quantized_llama` keeps each layer's cache inside the model and returns the logits
//! of the last position only. Here the weights are immutable (one copy, shared by every
//! conversation) and a [`KvCache`] is a value: forking a conversation after a cached prompt
//! prefix is a clone of a few reference-counted tensors, rolling it back after a rejected
//! draft is a view. A forward returns the logits of as many trailing positions as asked, which
//! is what checking a drafted continuation in one pass needs.

use candle_core::quantized::{QMatMul, gguf_file};
use candle_core::{D, DType, Device, Module, Result, Tensor};

/// Hyper-parameters read from the GGUF metadata (`llama.*`).
#[derive(Clone, Debug)]
pub struct LlamaConfig {
    pub layers: usize,
    pub width: usize,
    pub heads: usize,
    pub kv_heads: usize,
    pub head_width: usize,
    pub rms_eps: f32,
    pub rope_base: f32,
    pub context: usize,
}

struct Layer {
    attn_norm: Tensor,
    wq: QMatMul,
    wk: QMatMul,
    wv: QMatMul,
    wo: QMatMul,
    ffn_norm: Tensor,
    w_gate: QMatMul,
    w_up: QMatMul,
    w_down: QMatMul,
}

/// The weights of a llama-architecture model.
pub struct Llama {
    config: LlamaConfig,
    embedding: Tensor,
    layers: Vec<Layer>,
    norm: Tensor,
    output: QMatMul,
    cos: Tensor,
    sin: Tensor,
    device: Device,
}

/// Keys and values of every position fed so far, per layer: `(1, kv_heads, len, head_width)`.
#[derive(Clone, Default)]
pub struct KvCache {
    layers: Vec<(Tensor, Tensor)>,
    len: usize,
}

impl KvCache {
    /// Positions held.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Forgets every position from `len` on (a rejected draft).
    pub fn truncate(&mut self, len: usize) -> Result<()> {
        if len >= self.len {
            return Ok(());
        }
        for (k, v) in &mut self.layers {
            *k = k.narrow(2, 0, len)?;
            *v = v.narrow(2, 0, len)?;
        }
        self.len = len;
        Ok(())
    }
}

fn metadata_u32(content: &gguf_file::Content, key: &str) -> Result<usize> {
    match content.metadata.get(key) {
        Some(v) => Ok(v.to_u32()? as usize),
        None => candle_core::bail!("no {key} in the file's metadata"),
    }
}

impl LlamaConfig {
    /// The hyper-parameters a `llama` GGUF declares, refusing mixture-of-experts files,
    /// inconsistent head counts and partial rotary embeddings.
    fn from_metadata(content: &gguf_file::Content) -> Result<Self> {
        if metadata_u32(content, "llama.expert_count").unwrap_or(0) > 1 {
            candle_core::bail!("mixture-of-experts llama files are not supported");
        }
        let heads = metadata_u32(content, "llama.attention.head_count")?;
        let kv_heads = metadata_u32(content, "llama.attention.head_count_kv")?;
        let width = metadata_u32(content, "llama.embedding_length")?;
        let layers_n = metadata_u32(content, "llama.block_count")?;
        if heads == 0 || kv_heads == 0 || heads % kv_heads != 0 || width % heads != 0 {
            candle_core::bail!(
                "inconsistent heads: {heads} heads, {kv_heads} kv heads, width {width}"
            );
        }
        let head_width = width / heads;
        let rope_width = metadata_u32(content, "llama.rope.dimension_count").unwrap_or(head_width);
        if rope_width != head_width {
            candle_core::bail!(
                "partial rotary embeddings ({rope_width} of {head_width}) are not supported"
            );
        }
        let rms_eps = match content
            .metadata
            .get("llama.attention.layer_norm_rms_epsilon")
        {
            Some(v) => v.to_f32()?,
            None => 1e-5,
        };
        let rope_base = content
            .metadata
            .get("llama.rope.freq_base")
            .and_then(|v| v.to_f32().ok())
            .unwrap_or(10_000.0);
        // Bounded: the rotary tables are computed for the whole context up front.
        let context = metadata_u32(content, "llama.context_length")
            .unwrap_or(4096)
            .clamp(256, 8192);
        Ok(LlamaConfig {
            layers: layers_n,
            width,
            heads,
            kv_heads,
            head_width,
            rms_eps,
            rope_base,
            context,
        })
    }
}

impl Llama {
    /// Reads the weights of a `llama` GGUF (any of candle's tensor formats).
    pub fn from_gguf<R: std::io::Seek + std::io::Read>(
        content: &gguf_file::Content,
        reader: &mut R,
        device: &Device,
    ) -> Result<Self> {
        let config = LlamaConfig::from_metadata(content)?;
        let layers_n = config.layers;
        let mut tensor = |name: &str| content.tensor(reader, name, device);
        let embedding_q = tensor("token_embd.weight")?;
        let embedding = embedding_q.dequantize(device)?;
        let norm = tensor("output_norm.weight")?.dequantize(device)?;
        let output = match tensor("output.weight") {
            Ok(t) => QMatMul::from_qtensor(t)?,
            // Tied embeddings (SmolLM2).
            Err(_) => QMatMul::from_qtensor(embedding_q)?,
        };
        let mut layers = Vec::with_capacity(layers_n);
        for i in 0..layers_n {
            let mut q = |part: &str| -> Result<QMatMul> {
                QMatMul::from_qtensor(tensor(&format!("blk.{i}.{part}.weight"))?)
            };
            let (wq, wk, wv, wo) = (q("attn_q")?, q("attn_k")?, q("attn_v")?, q("attn_output")?);
            let (w_gate, w_up, w_down) = (q("ffn_gate")?, q("ffn_up")?, q("ffn_down")?);
            let attn_norm = tensor(&format!("blk.{i}.attn_norm.weight"))?.dequantize(device)?;
            let ffn_norm = tensor(&format!("blk.{i}.ffn_norm.weight"))?.dequantize(device)?;
            layers.push(Layer {
                attn_norm,
                wq,
                wk,
                wv,
                wo,
                ffn_norm,
                w_gate,
                w_up,
                w_down,
            });
        }
        let (cos, sin) = rotary_tables(&config, device)?;
        Ok(Self {
            config,
            embedding,
            layers,
            norm,
            output,
            cos,
            sin,
            device: device.clone(),
        })
    }

    pub fn config(&self) -> &LlamaConfig {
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
        let start = cache.len;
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
        let input = Tensor::new(ids, &self.device)?;
        let mut x = self.embedding.embedding(&input)?.unsqueeze(0)?;
        let mask = if seq > 1 {
            Some(causal_mask(seq, start, &self.device)?)
        } else {
            None
        };
        let cos = self.cos.narrow(0, start, seq)?;
        let sin = self.sin.narrow(0, start, seq)?;
        if cache.layers.len() != self.layers.len() {
            cache.layers.clear();
        }
        for (i, layer) in self.layers.iter().enumerate() {
            let h = candle_nn::ops::rms_norm(&x, &layer.attn_norm, self.config.rms_eps)?;
            let past = cache.layers.get(i);
            let (attn, k, v) = self.attention(layer, &h, past, mask.as_ref(), &cos, &sin)?;
            if i < cache.layers.len() {
                cache.layers[i] = (k, v);
            } else {
                cache.layers.push((k, v));
            }
            x = (x + attn)?;
            let h = candle_nn::ops::rms_norm(&x, &layer.ffn_norm, self.config.rms_eps)?;
            let gate = candle_nn::ops::silu(&layer.w_gate.forward(&h)?)?;
            let up = layer.w_up.forward(&h)?;
            x = (x + layer.w_down.forward(&(gate * up)?)?)?;
        }
        cache.len = start + seq;
        let last = x.narrow(1, seq - logit_positions, logit_positions)?;
        let last = candle_nn::ops::rms_norm(&last, &self.norm, self.config.rms_eps)?;
        self.output.forward(&last)?.squeeze(0)
    }

    fn attention(
        &self,
        layer: &Layer,
        h: &Tensor,
        past: Option<&(Tensor, Tensor)>,
        mask: Option<&Tensor>,
        cos: &Tensor,
        sin: &Tensor,
    ) -> Result<(Tensor, Tensor, Tensor)> {
        let c = &self.config;
        let (_, seq, _) = h.dims3()?;
        let split = |t: Tensor, heads: usize| -> Result<Tensor> {
            t.reshape((1, seq, heads, c.head_width))?
                .transpose(1, 2)?
                .contiguous()
        };
        let q = split(layer.wq.forward(h)?, c.heads)?;
        let k = split(layer.wk.forward(h)?, c.kv_heads)?;
        let v = split(layer.wv.forward(h)?, c.kv_heads)?;
        // GGUF llama stores q and k for the interleaved rotary convention.
        let q = candle_nn::rotary_emb::rope_i(&q, cos, sin)?;
        let k = candle_nn::rotary_emb::rope_i(&k, cos, sin)?;
        let (k, v) = match past {
            Some((pk, pv)) if pk.dim(2)? > 0 => {
                (Tensor::cat(&[pk, &k], 2)?, Tensor::cat(&[pv, &v], 2)?)
            }
            _ => (k, v),
        };
        let group = c.heads / c.kv_heads;
        let kr = candle_transformers::utils::repeat_kv(k.clone(), group)?;
        let vr = candle_transformers::utils::repeat_kv(v.clone(), group)?;
        let scale = 1.0 / (c.head_width as f64).sqrt();
        let mut att = (q.matmul(&kr.t()?)? * scale)?;
        if let Some(mask) = mask {
            att = att.broadcast_add(mask)?;
        }
        let att = candle_nn::ops::softmax_last_dim(&att)?;
        let y = att.matmul(&vr.contiguous()?)?;
        let y = y.transpose(1, 2)?.reshape((1, seq, c.width))?;
        Ok((layer.wo.forward(&y)?, k, v))
    }
}

fn rotary_tables(config: &LlamaConfig, device: &Device) -> Result<(Tensor, Tensor)> {
    let half: Vec<f32> = (0..config.head_width)
        .step_by(2)
        .map(|i| 1.0 / config.rope_base.powf(i as f32 / config.head_width as f32))
        .collect();
    let inverse = Tensor::new(half.as_slice(), device)?.reshape((1, half.len()))?;
    let positions = Tensor::arange(0, config.context as u32, device)?
        .to_dtype(DType::F32)?
        .reshape((config.context, 1))?;
    let angles = positions.matmul(&inverse)?;
    Ok((angles.cos()?, angles.sin()?))
}

/// Additive mask `(seq, start + seq)`: position `start + i` sees keys up to itself.
fn causal_mask(seq: usize, start: usize, device: &Device) -> Result<Tensor> {
    let keys = start + seq;
    let values: Vec<f32> = (0..seq)
        .flat_map(|i| {
            (0..keys).map(move |j| {
                if j > start + i {
                    f32::NEG_INFINITY
                } else {
                    0.0
                }
            })
        })
        .collect();
    Tensor::from_vec(values, (seq, keys), device)
}

/// Index of the largest value of each row of `(rows, vocab)` logits.
pub fn argmax_rows(logits: &Tensor) -> Result<Vec<u32>> {
    logits.argmax(D::Minus1)?.to_vec1::<u32>()
}
