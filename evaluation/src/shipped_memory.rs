//! The memory shipped in the repository as a memory file: imported once into the model cache
//! (its experience texts embedded with the fetched MiniLM) and reused by every later run.

use crate::EvalError;
use memory_index::shipped::{SHIPPED_SHA256, import_shipped};
use std::path::PathBuf;

/// Where the shipped memory lives once imported (named by its checksum, so a new shipped
/// memory gets a new file).
pub fn shipped_memory_path() -> PathBuf {
    model_fetch::default_cache_dir()
        .join("memory")
        .join(format!("shipped-{}.sqlite", &SHIPPED_SHA256[..16]))
}

/// The shipped memory's file, imported now if this is the first use (a few seconds).
pub fn ensure_shipped_memory() -> Result<PathBuf, EvalError> {
    let path = shipped_memory_path();
    if path.exists() {
        return Ok(path);
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(EvalError::io(dir))?;
    }
    let dir = model_fetch::default_cache_dir().join(model_fetch::MINILM_DIR);
    let embedder = embedder::Embedder::load(&dir)
        .map_err(|e| EvalError::invalid(format!("the shipped memory needs the embedder: {e}")))?;
    let records = import_shipped(&path, &|text| {
        embedder.embed_cached(text).map_err(|e| e.to_string())
    })
    .map_err(|e| EvalError::invalid(format!("importing the shipped memory: {e}")))?;
    tracing::info!(path = %path.display(), records, "the shipped memory imported");
    Ok(path)
}
