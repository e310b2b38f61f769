//! The memory shipped in the repository (`memory_index/shipped/memory.jsonl.gz`): its records
//! without embeddings, gzip-compressed JSON lines, checked against its SHA-256 before it is
//! imported and embedded again ([`import_shipped`]).

use crate::transfer::{Embed, TransferError, import_records};
use sha2::{Digest, Sha256};
use std::path::Path;

pub const SHIPPED_MEMORY: &[u8] = include_bytes!("../shipped/memory.jsonl.gz");
/// SHA-256 of [`SHIPPED_MEMORY`].
pub const SHIPPED_SHA256: &str = "314b06f915cf1caecd23a89c59ede552b9e64382f3f41a0b8656a7971081a6f2";
/// How the shipped memory was made (docs/MEMORY.md).
pub const SHIPPED_RECIPE: &str = "actor-reasoner train --memory M --episodes 300 --weights f32 --workers 2 \
(seed 1: 900 episodes, every scenario and human count, both populations, the envelope, two Actor rounds, reflection; \
scenario features version 2), then actor-reasoner memory export M --out memory_index/shipped/memory.jsonl.gz --compact";

#[derive(Debug, thiserror::Error)]
pub enum ShippedError {
    #[error(
        "the shipped memory's SHA-256 is {found}, {SHIPPED_SHA256} was expected (a damaged checkout?)"
    )]
    Checksum { found: String },
    #[error("{path} exists already: the shipped memory is imported into a new file")]
    Exists { path: std::path::PathBuf },
    #[error(transparent)]
    Transfer(#[from] TransferError),
}

/// The SHA-256 of the shipped bytes, in hex.
pub fn shipped_sha256() -> String {
    Sha256::digest(SHIPPED_MEMORY)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Imports the shipped memory into the new file `file`, embedding its experience texts with
/// `embed`; written beside it and renamed, so `file` exists only once it is whole. Returns the
/// records imported.
pub fn import_shipped(file: &Path, embed: Embed<'_>) -> Result<u64, ShippedError> {
    let found = shipped_sha256();
    if found != SHIPPED_SHA256 {
        return Err(ShippedError::Checksum { found });
    }
    if file.exists() {
        return Err(ShippedError::Exists {
            path: file.to_path_buf(),
        });
    }
    // One partial file per process: two processes importing at once each finish their own.
    let mut partial = file.as_os_str().to_os_string();
    partial.push(format!(".importing-{}", std::process::id()));
    let partial = std::path::PathBuf::from(partial);
    for stale in [
        partial.clone(),
        sidecar(&partial, "-wal"),
        sidecar(&partial, "-shm"),
    ] {
        let _ = std::fs::remove_file(stale);
    }
    let records = import_records(
        std::io::Cursor::new(SHIPPED_MEMORY),
        Path::new("the shipped memory"),
        &partial,
        10_000,
        Some(embed),
        |_| {},
    )?;
    // Closed by now: the WAL is checkpointed into the file, which moves as one.
    std::fs::rename(&partial, file).map_err(|source| TransferError::Io {
        path: file.to_path_buf(),
        source,
    })?;
    Ok(records)
}

fn sidecar(path: &Path, suffix: &str) -> std::path::PathBuf {
    let mut name = path.as_os_str().to_os_string();
    name.push(suffix);
    std::path::PathBuf::from(name)
}
