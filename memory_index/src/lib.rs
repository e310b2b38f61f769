//! The Actor's memory: what the Reasoner decided in simulation, partitioned by the human's
//! style, searched in two layers, kept safe on disk.
//!
//! - [`features`]: the numeric scenario description S (relative to the conflict point).
//! - [`record`]: experience E, action, provenance.
//! - [`kdtree`]: exact, allocation-free layer-1 search (k nearest within a weighted-Manhattan
//!   radius).
//! - [`ann`]: HNSW for the concatenated ablation on large blocks (feature `hnsw`).
//! - [`memory`]: blocks per (scenario kind, style), two-layer retrieval and the paper's two
//!   ablations as modes of the same code.
//! - [`store`]: the SQLite file (WAL, checksummed rows, versioned schema).
//! - [`insertion`]: which training decisions are kept.
//! - [`transfer`]: JSON lines out and in (compact: without embeddings, gzip); [`shipped`]: the
//!   memory the repository ships in that form.

#![forbid(unsafe_code)]

pub mod ann;
pub mod features;
pub mod insertion;
pub mod kdtree;
pub mod memory;
pub mod record;
mod row_codec;
mod schema;
pub mod shipped;
pub mod store;
mod store_error;
pub mod transfer;

pub use features::{REFERENCE_WEIGHTS, SCENARIO_DIM, ScenarioFeatures, ZONE_SIDE_SEPARATION};
pub use insertion::{InsertionDecision, InsertionPolicy};
pub use memory::{
    LAYER2_VOTE_MARGIN, Memory, MemoryError, Query, Retrieval, RetrievalConfig, RetrievalMode,
    fallback_action,
};
pub use record::{
    Experience, MemoryRecord, NewRecord, Provenance, RecordJson, Reflection, ReplayOutcome,
};
pub use store::{MemoryStore, StoreError};
pub use transfer::{TransferError, export_compact, export_jsonl, import_jsonl, import_records};
