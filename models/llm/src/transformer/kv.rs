//! The KV cache, each layer's keys and values per KV head in growable buffers, and the
//! attention over it.
//!
//! Appending a position copies only that position (a concatenated tensor would copy the whole
//! cache every step); the positions of a cached prompt prefix sit behind an `Arc`, so a
//! conversation forked from it copies nothing but what it added since. Each KV head's
//! positions are contiguous, so the query heads that share it read its keys once, in order,
//! and the positions are split in chunks across threads (partial softmaxes merged after, as
//! flash-decoding does), so one head's long context still keeps every core busy. Each query's
//! numbers are computed in the same order however the prompt was fed (in one pass, in pieces,
//! token by token), so with weights whose products are per row too (`int8`) a cached prefix
//! answers bit for bit as the whole prompt does.

use std::sync::Arc;

/// Keys and values of every position fed so far, per layer and KV head.
#[derive(Clone, Default)]
pub struct KvCache {
    layers: Vec<Vec<HeadKv>>,
    len: usize,
    head_width: usize,
}

/// One KV head of one layer: `head_width` keys (and as many values) per position.
#[derive(Clone, Default)]
struct HeadKv {
    /// The positions shared with every fork of a cached prefix, read only.
    shared: Arc<Positions>,
    /// The positions fed since.
    own: Positions,
}

#[derive(Clone, Default)]
struct Positions {
    keys: Vec<f32>,
    values: Vec<f32>,
}

/// One layer's KV heads as appended so far.
#[derive(Clone, Copy)]
pub(super) struct LayerView<'a> {
    heads: &'a [HeadKv],
    head_width: usize,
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
    pub fn truncate(&mut self, len: usize) {
        if len < self.len {
            self.cut_layers(len);
            self.len = len;
        }
    }

    /// Cuts every layer to its first `len` positions, whatever it holds.
    pub(super) fn cut_layers(&mut self, len: usize) {
        let width = self.head_width;
        for head in self.layers.iter_mut().flatten() {
            let shared_len = head.shared.keys.len() / width.max(1);
            if len >= shared_len {
                head.own.keys.truncate((len - shared_len) * width);
                head.own.values.truncate((len - shared_len) * width);
            } else {
                head.own = Positions {
                    keys: head.shared.keys[..len * width].to_vec(),
                    values: head.shared.values[..len * width].to_vec(),
                };
                head.shared = Arc::default();
            }
        }
    }

    /// Makes every position held shared, so clones of this cache (the conversations that
    /// continue a cached prefix) copy none of them.
    pub fn share(&mut self) {
        for head in self.layers.iter_mut().flatten() {
            if head.own.keys.is_empty() {
                continue;
            }
            let own = std::mem::take(&mut head.own);
            let shared = if head.shared.keys.is_empty() {
                own
            } else {
                Positions {
                    keys: [head.shared.keys.as_slice(), &own.keys].concat(),
                    values: [head.shared.values.as_slice(), &own.values].concat(),
                }
            };
            head.shared = Arc::new(shared);
        }
    }

    /// Appends new positions to layer `layer`, keys and values head-major
    /// `(kv_heads, positions, head_width)`; the layers are fed in order, and
    /// [`KvCache::advance`] counts the positions once all have them.
    pub(super) fn append(
        &mut self,
        layer: usize,
        keys: &[f32],
        values: &[f32],
        kv_heads: usize,
        head_width: usize,
    ) {
        self.head_width = head_width;
        if layer == self.layers.len() {
            self.layers.push(vec![HeadKv::default(); kv_heads]);
        }
        let per_head = keys.len() / kv_heads;
        for (head, (k, v)) in self.layers[layer].iter_mut().zip(
            keys.chunks_exact(per_head)
                .zip(values.chunks_exact(per_head)),
        ) {
            head.own.keys.extend_from_slice(k);
            head.own.values.extend_from_slice(v);
        }
    }

    pub(super) fn advance(&mut self, positions: usize) {
        self.len += positions;
    }

    pub(super) fn view(&self, layer: usize) -> LayerView<'_> {
        LayerView {
            heads: &self.layers[layer],
            head_width: self.head_width,
        }
    }

    pub(super) fn layers(&self) -> usize {
        self.layers.len()
    }

    /// Forgets a cache written by another model (a different layer count).
    pub(super) fn clear(&mut self) {
        *self = KvCache::default();
    }
}

impl LayerView<'_> {
    /// KV head `head`'s keys (or values) of each position in `range`, in order.
    fn rows(
        &self,
        head: usize,
        values: bool,
        range: std::ops::Range<usize>,
    ) -> impl Iterator<Item = &[f32]> {
        let head = &self.heads[head];
        let width = self.head_width;
        let (shared, own) = if values {
            (&head.shared.values, &head.own.values)
        } else {
            (&head.shared.keys, &head.own.keys)
        };
        let shared_len = shared.len() / width;
        let in_shared = range.start.min(shared_len)..range.end.min(shared_len);
        let in_own =
            range.start.max(shared_len) - shared_len..range.end.max(shared_len) - shared_len;
        shared[in_shared.start * width..in_shared.end * width]
            .chunks_exact(width)
            .chain(own[in_own.start * width..in_own.end * width].chunks_exact(width))
    }
}

/// The heads of one attention.
#[derive(Clone, Copy, Debug)]
pub(super) struct Heads {
    pub heads: usize,
    pub kv_heads: usize,
    pub head_width: usize,
    pub scale: f32,
    /// Positions a query sees, itself included (a sliding-window layer).
    pub window: Option<usize>,
}

/// Positions one work item attends over: long enough to amortize the hand-off, short enough
/// that a decode step over a few hundred positions gives every core work.
const CHUNK_POSITIONS: usize = 128;

/// One chunk's softmax before normalization, per query head: the largest score, the sum of
/// the exponentials, and the values weighted by them.
struct Partial<'a> {
    largest: &'a mut [f32],
    total: &'a mut [f32],
    weighted: &'a mut [f32],
}

/// Causal attention of `seq` queries at positions `start..start + seq` over `view` (which
/// already holds their keys): `queries` head-major `(heads, seq, head_width)`, the result
/// position-major `(seq, heads * head_width)`.
pub(super) fn attend(view: LayerView<'_>, queries: &[f32], start: usize, heads: Heads) -> Vec<f32> {
    let hw = heads.head_width;
    let group = heads.heads / heads.kv_heads;
    let seq = queries.len() / (heads.heads * hw);
    let chunks = (start + seq).div_ceil(CHUNK_POSITIONS);
    let items = heads.kv_heads * seq * chunks;
    // Per item and query head of the group: largest, total, then `hw` weighted values.
    let stride = group * (hw + 2);
    let mut partials = vec![0f32; items * stride];
    let shared = super::SharedOut::new(&mut partials);
    #[cfg(target_arch = "x86_64")]
    let avx2 =
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
    candle_core::utils::barrier_pool().execute_chunked(items, |range| {
        let mut scores = Vec::with_capacity(group * CHUNK_POSITIONS);
        for item in range {
            let (chunk, query, kv_head) = (item % chunks, item / chunks % seq, item / chunks / seq);
            // SAFETY: item `item` alone writes its `stride` values, and `partials` outlives
            // the pool's call.
            let slot = unsafe { std::slice::from_raw_parts_mut(shared.at(item * stride), stride) };
            let (largest, rest) = slot.split_at_mut(group);
            let (total, weighted) = rest.split_at_mut(group);
            let position = start + query;
            let first = heads.window.map_or(0, |w| (position + 1).saturating_sub(w));
            let range = first.max(chunk * CHUNK_POSITIONS)
                ..(position + 1).min((chunk + 1) * CHUNK_POSITIONS);
            let task = Chunk {
                view,
                queries,
                seq,
                query,
                kv_head,
                group,
                range,
                heads,
            };
            let partial = Partial {
                largest,
                total,
                weighted,
            };
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                // SAFETY: AVX2 and FMA were detected.
                unsafe { task.run_avx2(&mut scores, partial) };
                continue;
            }
            task.run(&mut scores, partial);
        }
    });
    merge(&partials, heads, seq, chunks)
}

/// Joins each query head's chunks into its softmax-weighted values.
fn merge(partials: &[f32], heads: Heads, seq: usize, chunks: usize) -> Vec<f32> {
    let hw = heads.head_width;
    let group = heads.heads / heads.kv_heads;
    let stride = group * (hw + 2);
    let mut out = vec![0f32; seq * heads.heads * hw];
    for kv_head in 0..heads.kv_heads {
        for query in 0..seq {
            let slots = |chunk: usize| {
                let item = (kv_head * seq + query) * chunks + chunk;
                &partials[item * stride..(item + 1) * stride]
            };
            for g in 0..group {
                let largest = (0..chunks)
                    .map(|c| slots(c)[g])
                    .fold(f32::NEG_INFINITY, f32::max);
                let head = kv_head * group + g;
                let row = &mut out[(query * heads.heads + head) * hw..][..hw];
                let mut total = 0f32;
                for c in 0..chunks {
                    let slot = slots(c);
                    let factor = (slot[g] - largest).exp();
                    if factor == 0.0 {
                        continue;
                    }
                    total += slot[group + g] * factor;
                    let weighted = &slot[2 * group + g * hw..][..hw];
                    for (o, w) in row.iter_mut().zip(weighted) {
                        *o += w * factor;
                    }
                }
                row.iter_mut().for_each(|o| *o /= total);
            }
        }
    }
    out
}

/// One query's attention over one chunk of positions, for the query heads of one KV head.
struct Chunk<'a> {
    view: LayerView<'a>,
    queries: &'a [f32],
    seq: usize,
    query: usize,
    kv_head: usize,
    group: usize,
    range: std::ops::Range<usize>,
    heads: Heads,
}

impl Chunk<'_> {
    /// The same code compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn run_avx2(&self, scores: &mut Vec<f32>, partial: Partial<'_>) {
        // SAFETY: this function runs only where AVX2 and FMA are.
        self.run_with(|a, b| unsafe { avx2_dot(a, b) }, scores, partial)
    }

    fn run(&self, scores: &mut Vec<f32>, partial: Partial<'_>) {
        self.run_with(dot, scores, partial)
    }

    #[inline(always)]
    fn run_with(
        &self,
        dot: impl Fn(&[f32], &[f32]) -> f32,
        scores: &mut Vec<f32>,
        partial: Partial<'_>,
    ) {
        let hw = self.heads.head_width;
        let positions = self.range.len();
        partial.weighted.fill(0.0);
        if positions == 0 {
            partial.largest.fill(f32::NEG_INFINITY);
            partial.total.fill(0.0);
            return;
        }
        let query_of = |g: usize| {
            let head = self.kv_head * self.group + g;
            &self.queries[(head * self.seq + self.query) * hw..][..hw]
        };
        // scores[g * positions + j]: each key read once for the whole group.
        scores.clear();
        scores.resize(self.group * positions, 0.0);
        let keys = self.view.rows(self.kv_head, false, self.range.clone());
        for (j, key) in keys.enumerate() {
            for g in 0..self.group {
                scores[g * positions + j] = dot(query_of(g), key) * self.heads.scale;
            }
        }
        for g in 0..self.group {
            let row = &mut scores[g * positions..(g + 1) * positions];
            let largest = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let mut total = 0f32;
            for score in row.iter_mut() {
                *score = (*score - largest).exp();
                total += *score;
            }
            partial.largest[g] = largest;
            partial.total[g] = total;
        }
        let values = self.view.rows(self.kv_head, true, self.range.clone());
        for (j, value) in values.enumerate() {
            for g in 0..self.group {
                let weight = scores[g * positions + j];
                let out = &mut partial.weighted[g * hw..(g + 1) * hw];
                for (o, v) in out.iter_mut().zip(value) {
                    *o += weight * v;
                }
            }
        }
    }
}

/// Four independent 8-lane sums (one would chain every addition on the last).
///
/// # Safety
/// AVX2 and FMA present.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn avx2_dot(a: &[f32], b: &[f32]) -> f32 {
    use std::arch::x86_64::*;
    let n = a.len().min(b.len());
    let (pa, pb) = (a.as_ptr(), b.as_ptr());
    let mut sums = [_mm256_setzero_ps(); 4];
    let mut i = 0;
    // SAFETY: every load reads 8 values below `n`.
    unsafe {
        while i + 32 <= n {
            for (lane, sum) in sums.iter_mut().enumerate() {
                let at = i + lane * 8;
                *sum = _mm256_fmadd_ps(
                    _mm256_loadu_ps(pa.add(at)),
                    _mm256_loadu_ps(pb.add(at)),
                    *sum,
                );
            }
            i += 32;
        }
        while i + 8 <= n {
            sums[0] = _mm256_fmadd_ps(
                _mm256_loadu_ps(pa.add(i)),
                _mm256_loadu_ps(pb.add(i)),
                sums[0],
            );
            i += 8;
        }
    }
    let v = _mm256_add_ps(
        _mm256_add_ps(sums[0], sums[1]),
        _mm256_add_ps(sums[2], sums[3]),
    );
    super::int8::avx2::horizontal_sum(v)
        + a[i..n]
            .iter()
            .zip(&b[i..n])
            .map(|(x, y)| x * y)
            .sum::<f32>()
}

/// Eight independent partial sums, so the loop vectorizes without reassociating floats.
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0f32; 8];
    let ((a_blocks, a_tail), (b_blocks, b_tail)) = (a.as_chunks::<8>(), b.as_chunks::<8>());
    for (x, y) in a_blocks.iter().zip(b_blocks) {
        for lane in 0..8 {
            lanes[lane] += x[lane] * y[lane];
        }
    }
    let tail: f32 = a_tail.iter().zip(b_tail).map(|(x, y)| x * y).sum();
    lanes.iter().sum::<f32>() + tail
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transformer::pseudo_random;

    /// Softmax attention written out, head-major inputs as `attend` takes them.
    fn naive(
        keys: &[f32],
        values: &[f32],
        queries: &[f32],
        start: usize,
        heads: Heads,
    ) -> Vec<f32> {
        let (hw, group) = (heads.head_width, heads.heads / heads.kv_heads);
        let seq = queries.len() / (heads.heads * hw);
        let positions = keys.len() / (heads.kv_heads * hw);
        let mut out = vec![0f32; seq * heads.heads * hw];
        for head in 0..heads.heads {
            let kv = head / group;
            for query in 0..seq {
                let position = start + query;
                let first = heads.window.map_or(0, |w| (position + 1).saturating_sub(w));
                let q = &queries[(head * seq + query) * hw..][..hw];
                let at = |j: usize| (kv * positions + j) * hw..(kv * positions + j + 1) * hw;
                let scores: Vec<f32> = (first..=position)
                    .map(|j| {
                        q.iter().zip(&keys[at(j)]).map(|(a, b)| a * b).sum::<f32>() * heads.scale
                    })
                    .collect();
                let largest = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let weights: Vec<f32> = scores.iter().map(|s| (s - largest).exp()).collect();
                let total: f32 = weights.iter().sum();
                let row = &mut out[(query * heads.heads + head) * hw..][..hw];
                for (j, w) in (first..=position).zip(&weights) {
                    for (o, v) in row.iter_mut().zip(&values[at(j)]) {
                        *o += w / total * v;
                    }
                }
            }
        }
        out
    }

    #[test]
    fn chunked_attention_over_shared_and_own_positions_is_softmax_attention() {
        for (heads_n, kv_heads, window) in [(9, 3, None), (4, 1, Some(200)), (2, 2, Some(7))] {
            let hw = 64;
            let (positions, seq) = (300, 3);
            let heads = Heads {
                heads: heads_n,
                kv_heads,
                head_width: hw,
                scale: 0.125,
                window,
            };
            let keys = pseudo_random(kv_heads * positions * hw, 1);
            let values = pseudo_random(kv_heads * positions * hw, 2);
            let queries = pseudo_random(heads_n * seq * hw, 3);
            // The first 150 positions shared (a cached prefix), the rest appended after.
            let mut cache = KvCache::default();
            let head_major = |all: &[f32], range: std::ops::Range<usize>| -> Vec<f32> {
                (0..kv_heads)
                    .flat_map(|h| {
                        all[(h * positions + range.start) * hw..(h * positions + range.end) * hw]
                            .to_vec()
                    })
                    .collect()
            };
            cache.append(
                0,
                &head_major(&keys, 0..150),
                &head_major(&values, 0..150),
                kv_heads,
                hw,
            );
            cache.advance(150);
            cache.share();
            let mut fork = cache.clone();
            let rest = 150..positions;
            fork.append(
                0,
                &head_major(&keys, rest.clone()),
                &head_major(&values, rest),
                kv_heads,
                hw,
            );
            let start = positions - seq;
            let ours = attend(fork.view(0), &queries, start, heads);
            let theirs = naive(&keys, &values, &queries, start, heads);
            let difference = ours
                .iter()
                .zip(&theirs)
                .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(difference < 1e-5, "{heads:?}: {difference}");
        }
    }
}
