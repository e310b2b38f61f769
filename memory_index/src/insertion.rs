//! Which of the Reasoner's training decisions become memories (the paper's "filter out
//! inefficient and unsafe experience", with the reference's rule as the default).
//!
//! A decision is kept when the conflict is loose (|delta TTCP| above `loose_conflict_s`) or
//! when the decision did not tighten it (|delta TTCP| one step later is not smaller): it
//! resolves the conflict rather than sharpening it. It is skipped as a duplicate when the
//! block already holds a record with the same action within `duplicate_scenario_distance`
//! (weighted Manhattan) and `duplicate_text_distance` (squared L2 between unit embeddings,
//! the reference's Chroma metric: 0.8 means cosine above 0.6).
//!
//! Reflected decisions (training replayed them and kept the best action) outrank the rest: a
//! reflected candidate is always kept, and the unreflected records it contradicts (the same
//! near-duplicate distances, another action) are what [`InsertionPolicy::contradicted_by`]
//! names for removal; an unreflected candidate that contradicts a reflected record is skipped.

use crate::features::ScenarioFeatures;
use crate::memory::{Memory, dot};
use crate::record::MemoryRecord;
use ipc_schema::{DrivingStyle, MetaAction, ScenarioKind};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct InsertionPolicy {
    pub loose_conflict_s: f64,
    pub duplicate_scenario_distance: f32,
    pub duplicate_text_distance: f32,
}

impl Default for InsertionPolicy {
    fn default() -> Self {
        Self {
            loose_conflict_s: 5.0,
            duplicate_scenario_distance: 4.0,
            duplicate_text_distance: 0.8,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InsertionDecision {
    Keep,
    /// The decision made the conflict tighter.
    SkipTightens,
    /// A record like it (same action) is already stored.
    SkipDuplicate {
        record_id: u64,
    },
    /// A reflected record like it chose another action.
    SkipContradicts {
        record_id: u64,
    },
}

/// A training decision offered to the memory.
#[derive(Clone, Copy, Debug)]
pub struct Candidate<'a> {
    pub scenario: ScenarioKind,
    pub block_style: DrivingStyle,
    pub features: &'a ScenarioFeatures,
    /// Unit embedding of the experience text.
    pub embedding: &'a [f32],
    pub action: MetaAction,
    pub delta_ttcp_now_s: f64,
    pub delta_ttcp_next_s: f64,
    /// Its action was chosen by reflection.
    pub reflected: bool,
}

impl InsertionPolicy {
    pub fn decide(&self, memory: &Memory, c: &Candidate) -> InsertionDecision {
        if c.reflected {
            return InsertionDecision::Keep;
        }
        let loose = c.delta_ttcp_now_s.abs() > self.loose_conflict_s;
        let tightens = c.delta_ttcp_next_s.abs() < c.delta_ttcp_now_s.abs();
        if !loose && tightens {
            return InsertionDecision::SkipTightens;
        }
        let mut duplicate = None;
        for r in self.near_duplicates(memory, c) {
            if r.action == c.action {
                duplicate.get_or_insert(r.id);
            } else if r.provenance.reflection.is_some() {
                return InsertionDecision::SkipContradicts { record_id: r.id };
            }
        }
        match duplicate {
            Some(record_id) => InsertionDecision::SkipDuplicate { record_id },
            None => InsertionDecision::Keep,
        }
    }

    /// The unreflected records a candidate contradicts: near duplicates that chose another
    /// action (what consolidation removes when the candidate is reflected).
    pub fn contradicted_by(&self, memory: &Memory, c: &Candidate) -> Vec<u64> {
        self.near_duplicates(memory, c)
            .filter(|r| r.action != c.action && r.provenance.reflection.is_none())
            .map(|r| r.id)
            .collect()
    }

    /// Records of the candidate's block within both near-duplicate distances.
    fn near_duplicates<'m>(
        &self,
        memory: &'m Memory,
        c: &Candidate<'m>,
    ) -> impl Iterator<Item = &'m MemoryRecord> {
        let weights = memory.config().weights;
        // Training-time only: a scan of the block is fine next to a Reasoner call.
        memory.records().iter().filter(move |r| {
            r.provenance.scenario == c.scenario
                && r.block_style == c.block_style
                && r.features.distance(c.features, &weights) < self.duplicate_scenario_distance
                && 2.0 - 2.0 * dot(memory.embedding(r.experience_index), c.embedding)
                    < self.duplicate_text_distance
        })
    }
}
