//! The in-memory Actor memory: blocks per (scenario kind, style) and two-layer retrieval.

use crate::ann::{HNSW_MIN_BLOCK_RECORDS, HnswParams};
use crate::features::{REFERENCE_WEIGHTS, SCENARIO_DIM, ScenarioFeatures};
use crate::kdtree::{Candidates, KdTree, MAX_CANDIDATES, Point};
pub use crate::record::dot;
use crate::record::{MemoryRecord, NewRecord, normalise};
use ipc_schema::{DrivingStyle, EmptyLayerRule, MetaAction, ScenarioKind};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// How the Actor searches: the paper's full method and its two ablations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RetrievalMode {
    /// Block of the inferred style; layer 1 scenario distance, layer 2 experience cosine.
    TwoLayer,
    /// "Without memory partition": one block for every style, otherwise two-layer.
    NoPartition,
    /// "Without two-layer retrieval": scenario and experience concatenated, one cosine search
    /// in the style's block.
    Concatenated,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RetrievalConfig {
    pub weights: [f32; SCENARIO_DIM],
    /// Layer 1 keeps records with weighted Manhattan distance below this.
    pub radius: f32,
    /// ...and at most this many of the nearest of them (the reference keeps 10).
    pub max_candidates: usize,
    pub empty_rule: EmptyLayerRule,
    /// Weight of the scenario part against the unit embedding in the concatenated ablation.
    pub concatenated_scenario_scale: f32,
    /// Concatenated searches of blocks this large go through HNSW, smaller ones are exact.
    #[serde(default = "default_hnsw_min_block_records")]
    pub hnsw_min_block_records: usize,
    #[serde(default)]
    pub hnsw: HnswParams,
    /// Layer 2's vote margin: candidates whose cosine is within this of the best vote for
    /// their actions (0: the reference's highest cosine alone).
    #[serde(default = "default_layer2_vote_margin")]
    pub layer2_vote_margin: f32,
}

/// Layer 2's default vote margin: of the margins tried on the shipped memory (docs/MEMORY.md,
/// "Layer 2's vote"), the one with the fewest collisions.
pub const LAYER2_VOTE_MARGIN: f32 = 0.08;

fn default_layer2_vote_margin() -> f32 {
    LAYER2_VOTE_MARGIN
}

fn default_hnsw_min_block_records() -> usize {
    HNSW_MIN_BLOCK_RECORDS
}

impl Default for RetrievalConfig {
    fn default() -> Self {
        Self {
            weights: REFERENCE_WEIGHTS,
            radius: 8.0,
            max_candidates: 10,
            empty_rule: EmptyLayerRule::Slower,
            concatenated_scenario_scale: 1.0 / 20.0,
            hnsw_min_block_records: HNSW_MIN_BLOCK_RECORDS,
            hnsw: HnswParams::default(),
            layer2_vote_margin: default_layer2_vote_margin(),
        }
    }
}

/// Which block a retrieval searched.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BlockKey {
    pub scenario: ScenarioKind,
    /// `None`: the block of all styles.
    pub style: Option<DrivingStyle>,
}

/// The outcome of one retrieval, traceable to the memory it used.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Retrieval {
    pub action: MetaAction,
    /// `None` when no memory applied and the fallback action was taken.
    pub record_id: Option<u64>,
    pub scenario_distance: f32,
    pub cosine: f32,
    pub candidates: u32,
    pub block: BlockKey,
}

impl Retrieval {
    pub fn is_fallback(&self) -> bool {
        self.record_id.is_none()
    }

    /// No memory applied in `block`: [`fallback_action`].
    fn fallback(features: &ScenarioFeatures, block: BlockKey) -> Self {
        Self {
            action: fallback_action(features),
            record_id: None,
            scenario_distance: f32::INFINITY,
            cosine: 0.0,
            candidates: 0,
            block,
        }
    }
}

/// The current situation as the Actor describes it.
#[derive(Clone, Copy, Debug)]
pub struct Query<'a> {
    pub scenario: ScenarioKind,
    /// The Reasoner's latest style estimate (General before the first verdict).
    pub style: DrivingStyle,
    pub features: ScenarioFeatures,
    /// Unit embedding of the current experience text (computed when the text changes).
    pub experience_embedding: &'a [f32],
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MemoryError {
    #[error("embedding has {found} dimensions, this memory uses {expected}")]
    DimensionMismatch { expected: usize, found: usize },
    #[error("embedding is zero or not finite")]
    BadEmbedding,
    #[error("scenario features are not finite: {0:?}")]
    BadFeatures([f32; SCENARIO_DIM]),
}

#[derive(Clone, Debug, Default)]
struct Block {
    /// Positions in `Memory::records`, in slot order.
    records: Vec<u32>,
    tree: KdTree,
    /// For the concatenated ablation: 1 / |[weighted scenario * scale, embedding]| per slot
    /// (the rows themselves are never stored: the embedding is shared per experience).
    concatenated_inverse_norm: Vec<f32>,
    /// HNSW over the concatenated rows, built by the first search that needs it.
    #[cfg(feature = "hnsw")]
    concatenated_index: std::sync::OnceLock<std::sync::Arc<crate::ann::UnitIndex>>,
}

const KINDS: usize = 3;
const STYLE_SLOTS: usize = 4; // three styles + "all"

fn block_index(scenario: ScenarioKind, style: Option<DrivingStyle>) -> usize {
    scenario.code() as usize * STYLE_SLOTS + style.map_or(3, |s| s.code() as usize)
}

/// What a silent memory answers: SLOWER (the reference's rule, and the safe one) before the
/// conflict zone; inside it FASTER, out of the human's path: an AV that stops there stands
/// where the human drives.
pub fn fallback_action(features: &ScenarioFeatures) -> MetaAction {
    if features.av_in_zone() {
        MetaAction::Faster
    } else {
        MetaAction::Slower
    }
}

/// Every record plus the indexes over them.
#[derive(Clone, Debug)]
pub struct Memory {
    dim: usize,
    config: RetrievalConfig,
    records: Vec<MemoryRecord>,
    experience_texts: Vec<String>,
    experience_lookup: HashMap<String, u32>,
    /// One unit embedding per distinct experience text, `dim` floats each.
    embeddings: Vec<f32>,
    blocks: Vec<Block>,
}

impl Memory {
    /// An empty memory for embeddings of `dim` dimensions.
    pub fn new(dim: usize, config: RetrievalConfig) -> Self {
        Self {
            dim,
            config,
            records: Vec::new(),
            experience_texts: Vec::new(),
            experience_lookup: HashMap::new(),
            embeddings: Vec::new(),
            blocks: vec![Block::default(); KINDS * STYLE_SLOTS],
        }
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    pub fn config(&self) -> &RetrievalConfig {
        &self.config
    }

    pub fn records(&self) -> &[MemoryRecord] {
        &self.records
    }

    pub fn len(&self) -> usize {
        self.records.len()
    }

    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    pub fn experience_count(&self) -> usize {
        self.experience_texts.len()
    }

    pub fn experience_text(&self, experience_index: u32) -> &str {
        &self.experience_texts[experience_index as usize]
    }

    /// A stored record as a record to store again (export, copies), embedding included.
    pub fn to_new_record(&self, r: &MemoryRecord) -> NewRecord {
        NewRecord {
            block_style: r.block_style,
            features: r.features,
            experience: r.experience.clone(),
            embedding: self.embedding(r.experience_index).to_vec(),
            action: r.action,
            provenance: r.provenance.clone(),
        }
    }

    pub fn embedding(&self, experience_index: u32) -> &[f32] {
        let start = experience_index as usize * self.dim;
        &self.embeddings[start..start + self.dim]
    }

    pub fn block_len(&self, scenario: ScenarioKind, style: Option<DrivingStyle>) -> usize {
        self.blocks[block_index(scenario, style)].records.len()
    }

    /// Adds a record with the id the store gave it. Indexes are stale until [`Memory::rebuild`].
    pub fn push(&mut self, id: u64, record: NewRecord) -> Result<(), MemoryError> {
        if record.embedding.len() != self.dim {
            return Err(MemoryError::DimensionMismatch {
                expected: self.dim,
                found: record.embedding.len(),
            });
        }
        if !record.features.is_finite() {
            return Err(MemoryError::BadFeatures(record.features.0));
        }
        let text = record.experience.text();
        let experience_index = match self.experience_lookup.get(&text) {
            Some(&i) => i,
            None => {
                let mut e = record.embedding.clone();
                if !normalise(&mut e) {
                    return Err(MemoryError::BadEmbedding);
                }
                self.embeddings.extend_from_slice(&e);
                let index = self.experience_texts.len() as u32;
                self.experience_lookup.insert(text.clone(), index);
                self.experience_texts.push(text);
                index
            }
        };
        self.records.push(MemoryRecord {
            id,
            block_style: record.block_style,
            features: record.features,
            experience: record.experience,
            experience_index,
            action: record.action,
            provenance: record.provenance,
        });
        Ok(())
    }

    /// Gives the last `ids.len()` records pushed the ids the store assigned them (they were
    /// pushed with provisional ids so that the records after them could be judged against them).
    pub fn set_last_ids(&mut self, ids: &[u64]) {
        let start = self.records.len().saturating_sub(ids.len());
        for (record, id) in self.records[start..].iter_mut().zip(ids) {
            record.id = *id;
        }
    }

    /// Keeps only the records `keep` accepts and rebuilds the indexes (their experiences stay).
    pub fn retain(&mut self, keep: impl FnMut(&MemoryRecord) -> bool) {
        self.records.retain(keep);
        self.rebuild();
    }

    /// Retrieves with `config` from now on (the indexes are built again).
    pub fn set_config(&mut self, config: RetrievalConfig) {
        self.config = config;
        self.rebuild();
    }

    /// Rebuilds every block's indexes from the records.
    pub fn rebuild(&mut self) {
        let mut blocks = vec![Block::default(); KINDS * STYLE_SLOTS];
        for (pos, r) in self.records.iter().enumerate() {
            blocks[block_index(r.provenance.scenario, Some(r.block_style))]
                .records
                .push(pos as u32);
            blocks[block_index(r.provenance.scenario, None)]
                .records
                .push(pos as u32);
        }
        for block in &mut blocks {
            let points: Vec<Point> = block
                .records
                .iter()
                .map(|&p| {
                    self.records[p as usize]
                        .features
                        .weighted(&self.config.weights)
                })
                .collect();
            block.tree = KdTree::build(&points);
            let scale = self.config.concatenated_scenario_scale;
            block.concatenated_inverse_norm = block
                .records
                .iter()
                .map(|&p| {
                    self.records[p as usize]
                        .features
                        .scaled(&self.config.weights)
                })
                .map(|p| {
                    // Embeddings are unit length.
                    let scenario: f32 = p.iter().map(|x| (x * scale).powi(2)).sum();
                    1.0 / (scenario + 1.0).sqrt()
                })
                .collect();
        }
        self.blocks = blocks;
    }

    /// Finds the action for `query`. Allocation-free but for the concatenated ablation through
    /// HNSW; `linear` scans instead of using the tree or HNSW
    /// (the exact answer, the reference for tests and benchmarks).
    pub fn retrieve(
        &self,
        query: &Query,
        mode: RetrievalMode,
        linear: bool,
    ) -> Result<Retrieval, MemoryError> {
        if query.experience_embedding.len() != self.dim {
            return Err(MemoryError::DimensionMismatch {
                expected: self.dim,
                found: query.experience_embedding.len(),
            });
        }
        if !query.features.is_finite() {
            return Err(MemoryError::BadFeatures(query.features.0));
        }
        let style = match mode {
            RetrievalMode::NoPartition => None,
            _ => Some(query.style),
        };
        let key = BlockKey {
            scenario: query.scenario,
            style,
        };
        if mode == RetrievalMode::Concatenated {
            let block = &self.blocks[block_index(query.scenario, style)];
            if block.records.is_empty() {
                return Ok(Retrieval::fallback(&query.features, key));
            }
            return Ok(self.concatenated_search(block, key, query, linear));
        }
        Ok(self.two_layer(query, key, linear))
    }

    /// Layer 1 in `key`'s block, the empty-layer rule when it is silent, then layer 2.
    fn two_layer(&self, query: &Query, mut key: BlockKey, linear: bool) -> Retrieval {
        let weighted = query.features.weighted(&self.config.weights);
        let mut candidates = Candidates::new(self.config.max_candidates.min(MAX_CANDIDATES));
        let search = |key: BlockKey, radius: f32, out: &mut Candidates| {
            let block = &self.blocks[block_index(key.scenario, key.style)];
            if linear {
                block.tree.nearest_within_linear(&weighted, radius, out);
            } else {
                block.tree.nearest_within(&weighted, radius, out);
            }
        };
        search(key, self.config.radius, &mut candidates);
        if candidates.as_slice().is_empty() {
            match self.config.empty_rule {
                // What a silent memory near the conflict means is the Actor's to decide.
                EmptyLayerRule::Nearest => search(key, f32::INFINITY, &mut candidates),
                EmptyLayerRule::AllStyles if key.style.is_some() => {
                    key.style = None;
                    search(key, self.config.radius, &mut candidates);
                }
                // The fallback; all-styles too when the block searched was the all-styles one.
                EmptyLayerRule::Slower
                | EmptyLayerRule::SlowerWhenNeeded
                | EmptyLayerRule::AllStyles => {}
            }
        }
        let block = &self.blocks[block_index(key.scenario, key.style)];
        let Some((cosine, distance, slot)) = self.layer_two(block, query, candidates.as_slice())
        else {
            return Retrieval::fallback(&query.features, key);
        };
        let record = &self.records[block.records[slot as usize] as usize];
        Retrieval {
            action: record.action,
            record_id: Some(record.id),
            scenario_distance: distance,
            cosine,
            candidates: candidates.as_slice().len() as u32,
            block: key,
        }
    }

    /// Layer 2 over layer 1's candidates (nearest first): the highest cosine, ties to the
    /// nearer scenario; with a vote margin, the candidates within that margin of the best
    /// cosine vote for their actions, each weighted by how near its scenario is and how far
    /// into the margin its cosine reaches, and the winning action's best record answers (one
    /// record whose phrasing happens to match best no longer outvotes several of the same
    /// situation and meaning that chose otherwise, nor do phrasings that barely make the margin
    /// outvote the query's own words).
    fn layer_two(
        &self,
        block: &Block,
        query: &Query,
        candidates: &[(f32, u32)],
    ) -> Option<(f32, f32, u32)> {
        let mut cosines = [0.0f32; MAX_CANDIDATES];
        let mut best: Option<(f32, f32, u32)> = None;
        for (k, &(distance, slot)) in candidates.iter().enumerate() {
            let record = &self.records[block.records[slot as usize] as usize];
            let cosine = dot(
                self.embedding(record.experience_index),
                query.experience_embedding,
            );
            cosines[k] = cosine;
            if best.is_none_or(|(c, _, _)| cosine > c) {
                best = Some((cosine, distance, slot));
            }
        }
        let margin = self.config.layer2_vote_margin;
        let (best_cosine, _, _) = best?;
        if margin <= 0.0 {
            return best;
        }
        let mut votes = [0.0f32; 3];
        for (k, &(distance, slot)) in candidates.iter().enumerate() {
            if cosines[k] >= best_cosine - margin {
                let action = self.records[block.records[slot as usize] as usize].action;
                let nearness = if self.config.radius.is_finite() {
                    (1.0 - distance / self.config.radius).max(0.05)
                } else {
                    1.0
                };
                // Within the margin a phrasing counts by how well it matches: one that barely
                // makes the margin no longer weighs as much as the query's own words.
                let matching = ((cosines[k] - (best_cosine - margin)) / margin).max(0.05);
                votes[action as usize] += nearness * matching;
            }
        }
        let winner = (0..3).fold(0, |w, a| if votes[a] > votes[w] { a } else { w });
        let mut answer: Option<(f32, f32, u32)> = None;
        for (k, &(distance, slot)) in candidates.iter().enumerate() {
            let action = self.records[block.records[slot as usize] as usize].action;
            if action as usize == winner
                && cosines[k] >= best_cosine - margin
                && answer.is_none_or(|(c, _, _)| cosines[k] > c)
            {
                answer = Some((cosines[k], distance, slot));
            }
        }
        answer.or(best)
    }

    /// The unit row `[weighted S * scale, embedding]` of the record in `slot` of `block`.
    #[cfg(feature = "hnsw")]
    fn concatenated_row(&self, block: &Block, slot: usize) -> Vec<f32> {
        let record = &self.records[block.records[slot] as usize];
        let inverse_norm = block.concatenated_inverse_norm[slot];
        self.concatenated_vector(&record.features, self.embedding(record.experience_index))
            .into_iter()
            .map(|x| x * inverse_norm)
            .collect()
    }

    /// `[weighted S * scale, embedding]`, not normalised.
    #[cfg(feature = "hnsw")]
    fn concatenated_vector(&self, features: &ScenarioFeatures, embedding: &[f32]) -> Vec<f32> {
        let scale = self.config.concatenated_scenario_scale;
        let weighted = features.scaled(&self.config.weights);
        weighted
            .iter()
            .map(|x| x * scale)
            .chain(embedding.iter().copied())
            .collect()
    }

    /// The block's HNSW index, built on first use.
    #[cfg(feature = "hnsw")]
    fn concatenated_index<'b>(&self, block: &'b Block) -> &'b crate::ann::UnitIndex {
        block.concatenated_index.get_or_init(|| {
            let rows: Vec<Vec<f32>> = (0..block.records.len())
                .map(|slot| self.concatenated_row(block, slot))
                .collect();
            tracing::info!(
                records = rows.len(),
                "building the HNSW index of a memory block for concatenated retrieval"
            );
            std::sync::Arc::new(crate::ann::UnitIndex::build(&rows, self.config.hnsw))
        })
    }

    /// The best slot and cosine by HNSW, for blocks at the configured size (`None`: search
    /// exactly).
    #[cfg(feature = "hnsw")]
    fn approximate_best(
        &self,
        block: &Block,
        query: &Query,
        inverse_query_norm: f32,
        linear: bool,
    ) -> Option<(usize, f32)> {
        if linear || block.records.len() < self.config.hnsw_min_block_records {
            return None;
        }
        let unit_query: Vec<f32> = self
            .concatenated_vector(&query.features, query.experience_embedding)
            .into_iter()
            .map(|x| x * inverse_query_norm)
            .collect();
        self.concatenated_index(block).best(&unit_query)
    }

    #[cfg(not(feature = "hnsw"))]
    fn approximate_best(&self, _: &Block, _: &Query, _: f32, _: bool) -> Option<(usize, f32)> {
        None
    }

    fn concatenated_search(
        &self,
        block: &Block,
        key: BlockKey,
        query: &Query,
        linear: bool,
    ) -> Retrieval {
        let scale = self.config.concatenated_scenario_scale;
        let weighted = query.features.scaled(&self.config.weights);
        let embedding = query.experience_embedding;
        let scenario_part: f32 = weighted.iter().map(|x| (x * scale).powi(2)).sum();
        let inverse_query_norm = 1.0
            / (scenario_part + dot(embedding, embedding))
                .sqrt()
                .max(1e-12);
        let found = self.approximate_best(block, query, inverse_query_norm, linear);
        let (slot, cosine) = found.unwrap_or_else(|| {
            let mut best = (0usize, f32::NEG_INFINITY);
            for (slot, &position) in block.records.iter().enumerate() {
                let record = &self.records[position as usize];
                let row = record.features.scaled(&self.config.weights);
                let mut d = 0.0;
                for k in 0..SCENARIO_DIM {
                    d += row[k] * weighted[k] * scale * scale;
                }
                d += dot(self.embedding(record.experience_index), embedding);
                let cosine = d * block.concatenated_inverse_norm[slot] * inverse_query_norm;
                if cosine > best.1 {
                    best = (slot, cosine);
                }
            }
            best
        });
        let record = &self.records[block.records[slot] as usize];
        Retrieval {
            action: record.action,
            record_id: Some(record.id),
            scenario_distance: record
                .features
                .distance(&query.features, &self.config.weights),
            cosine,
            candidates: block.records.len() as u32,
            block: key,
        }
    }
}
