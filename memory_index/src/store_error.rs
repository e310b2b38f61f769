//! What can go wrong with a memory file, each case naming the file.

use crate::store::OLDEST_READABLE_VERSION;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: no such memory file")]
    Missing { path: PathBuf },
    #[error("{path}: already exists; refusing to overwrite it")]
    Exists { path: PathBuf },
    #[error("{path}: not an Actor-Reasoner memory file ({reason})")]
    NotAMemory { path: PathBuf, reason: String },
    #[error(
        "{path}: memory schema version {found}, this build reads versions {OLDEST_READABLE_VERSION} to {supported}"
    )]
    UnsupportedVersion {
        path: PathBuf,
        found: i32,
        supported: i32,
    },
    #[error(
        "{path}: its records hold scenario features of version {found}, this build computes version {expected}: train a new memory (actor-reasoner train)"
    )]
    FeaturesVersion {
        path: PathBuf,
        found: u32,
        expected: u32,
    },
    #[error("{path}: corrupt memory file: {detail}")]
    Corrupt { path: PathBuf, detail: String },
    #[error("{path}: record rejected: {detail}")]
    BadRecord { path: PathBuf, detail: String },
    #[error("{path}: {source}")]
    Sqlite {
        path: PathBuf,
        #[source]
        source: rusqlite::Error,
    },
}

/// Turns SQLite's answers about a bad file into errors that say so.
pub(crate) fn classify(path: &Path, source: rusqlite::Error) -> StoreError {
    use rusqlite::ErrorCode;
    if let rusqlite::Error::SqliteFailure(e, ref message) = source {
        match e.code {
            ErrorCode::NotADatabase => {
                return StoreError::NotAMemory {
                    path: path.to_path_buf(),
                    reason: "not an SQLite database".into(),
                };
            }
            ErrorCode::DatabaseCorrupt => {
                return StoreError::Corrupt {
                    path: path.to_path_buf(),
                    detail: message
                        .clone()
                        .unwrap_or_else(|| "database disk image is malformed".into()),
                };
            }
            _ => {}
        }
    }
    StoreError::Sqlite {
        path: path.to_path_buf(),
        source,
    }
}
