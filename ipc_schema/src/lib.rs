//! Payloads shared by every process of the Actor-Reasoner stack, defined once.
//!
//! Each payload is `#[repr(C)]`, fixed size, pointer-free and implements iceoryx2's
//! `ZeroCopySend`, so it can be loaned from shared memory and sent without copies. The
//! [`mirror`] module holds serde twins of each payload for JSON logs and remote monitors;
//! [`topics`] lists the topics that carry them, once.
//!
//! Data read from shared memory is not trusted: enum codes, counts and text are validated by
//! the accessors, which return [`SchemaError`] rather than panicking.

mod enums;
pub mod mirror;
mod payloads;
pub mod settings;
mod text;
pub mod topics;
mod trace;

pub use enums::*;
pub use payloads::*;
pub use settings::{CorpusSplit, EhmiSource, EmptyLayerRule, HumanPopulation, WeightChoice};
pub use text::BoundedText;
pub use topics::{TopicId, TopicPayload};
pub use trace::{Hop, HopTrace, MAX_HOPS, monotonic_ns};

/// Everything that can be wrong with a payload.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SchemaError {
    #[error("field `{field}` holds unknown code {code}")]
    UnknownCode { field: &'static str, code: u8 },
    #[error("field `{field}`: unknown value {name:?} (allowed: {allowed:?})")]
    UnknownName {
        field: &'static str,
        name: String,
        allowed: &'static [&'static str],
    },
    #[error("text is not valid UTF-8 (valid up to byte {valid_up_to})")]
    InvalidUtf8 { valid_up_to: usize },
    #[error("text length {len} exceeds its capacity of {capacity} bytes")]
    TextLengthOutOfBounds { len: usize, capacity: usize },
    #[error("{count} other vehicles in a scene, at most {max} fit")]
    TooManyVehicles { count: usize, max: usize },
    #[error("JSON schema version {found} is not supported (this build reads {supported})")]
    UnsupportedJsonVersion { found: u32, supported: u32 },
}
