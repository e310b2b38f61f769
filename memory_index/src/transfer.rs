//! A memory as JSON lines (one [`RecordJson`] per line, embedding included): what `memory
//! export` writes and `memory import` reads, to move records between files and versions.

use crate::features::FEATURES_VERSION;
use crate::record::{NewRecord, RecordJson};
use crate::store::{MemoryStore, StoreError};
use crate::{Memory, RetrievalConfig};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum TransferError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} line {line}: not a memory record: {detail}")]
    BadLine {
        path: PathBuf,
        line: usize,
        detail: String,
    },
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// Writes every record of the memory file `file` to `out`; returns how many.
pub fn export_jsonl(file: &Path, out: &Path) -> Result<usize, TransferError> {
    let memory = MemoryStore::open_read_only(file)?.load(RetrievalConfig::default())?;
    let io = |source| TransferError::Io {
        path: out.to_path_buf(),
        source,
    };
    let mut w = std::io::BufWriter::new(std::fs::File::create(out).map_err(io)?);
    write_records(&memory, &mut w).map_err(io)?;
    w.flush().map_err(io)?;
    Ok(memory.len())
}

/// Writes every record of `file` to `out` as gzip-compressed JSON lines without embeddings
/// (they are computed again at import: a few hundred distinct texts against megabytes of
/// floats); returns how many.
pub fn export_compact(file: &Path, out: &Path) -> Result<usize, TransferError> {
    let memory = MemoryStore::open_read_only(file)?.load(RetrievalConfig::default())?;
    let io = |source| TransferError::Io {
        path: out.to_path_buf(),
        source,
    };
    let w = std::io::BufWriter::new(std::fs::File::create(out).map_err(io)?);
    let mut gz = flate2::write::GzEncoder::new(w, flate2::Compression::best());
    write_lines(&memory, &mut gz, false).map_err(io)?;
    gz.finish().map_err(io)?.flush().map_err(io)?;
    Ok(memory.len())
}

fn write_records(memory: &Memory, w: &mut impl Write) -> std::io::Result<()> {
    write_lines(memory, w, true)
}

fn write_lines(memory: &Memory, w: &mut impl Write, embeddings: bool) -> std::io::Result<()> {
    for r in memory.records() {
        let mut record = memory.to_new_record(r);
        if !embeddings {
            record.embedding.clear();
        }
        let line = RecordJson {
            id: Some(r.id),
            features_version: FEATURES_VERSION,
            record,
        };
        serde_json::to_writer(&mut *w, &line)?;
        w.write_all(b"\n")?;
    }
    Ok(())
}

/// Appends the records of the JSON-lines file `from` to the memory file `file` (created with
/// the first record's embedding size if missing), one transaction per `batch` records, so an
/// interrupted import keeps every finished batch; `on_commit` hears the running total after
/// each. Blank lines are skipped; a bad line stops the import with its number named.
pub fn import_jsonl(
    from: &Path,
    file: &Path,
    batch: usize,
    on_commit: impl FnMut(u64),
) -> Result<u64, TransferError> {
    let input = std::fs::File::open(from).map_err(|source| TransferError::Io {
        path: from.to_path_buf(),
        source,
    })?;
    import_records(
        std::io::BufReader::new(input),
        from,
        file,
        batch,
        None,
        on_commit,
    )
}

/// Embeds an experience text for an import of records written without their embeddings.
pub type Embed<'a> = &'a dyn Fn(&str) -> Result<Vec<f32>, String>;

/// [`import_jsonl`] from any reader (`source` names it in errors), gzip-compressed or not;
/// records without an embedding are embedded with `embed` (each distinct text once).
pub fn import_records(
    reader: impl BufRead,
    source: &Path,
    file: &Path,
    batch: usize,
    embed: Option<Embed<'_>>,
    on_commit: impl FnMut(u64),
) -> Result<u64, TransferError> {
    let mut reader = reader;
    let gzip = reader
        .fill_buf()
        .map_err(|e| TransferError::Io {
            path: source.to_path_buf(),
            source: e,
        })?
        .starts_with(&[0x1f, 0x8b]);
    if gzip {
        let decoded = std::io::BufReader::new(flate2::bufread::GzDecoder::new(reader));
        import_lines(decoded, source, file, batch, embed, on_commit)
    } else {
        import_lines(reader, source, file, batch, embed, on_commit)
    }
}

/// One JSON line's record, if it is one and its features follow this build's definition.
fn parse_line(line: &str) -> Result<NewRecord, String> {
    let record: RecordJson = serde_json::from_str(line).map_err(|e| e.to_string())?;
    if record.features_version != FEATURES_VERSION {
        return Err(format!(
            "scenario features of version {}, this build computes version {FEATURES_VERSION}: \
             the record describes another state; train a new memory",
            record.features_version
        ));
    }
    Ok(record.record)
}

fn import_lines(
    input: impl BufRead,
    from: &Path,
    file: &Path,
    batch: usize,
    embed: Option<Embed<'_>>,
    mut on_commit: impl FnMut(u64),
) -> Result<u64, TransferError> {
    let io = |source| TransferError::Io {
        path: from.to_path_buf(),
        source,
    };
    let mut embedded: std::collections::HashMap<String, Vec<f32>> = Default::default();
    let mut store: Option<MemoryStore> = if file.exists() {
        Some(MemoryStore::open(file)?)
    } else {
        None
    };
    let batch_size = batch.max(1);
    let mut pending: Vec<NewRecord> = Vec::with_capacity(batch_size);
    let mut committed = 0u64;
    let mut flush = |store: &mut Option<MemoryStore>,
                     pending: &mut Vec<NewRecord>|
     -> Result<(), TransferError> {
        if pending.is_empty() {
            return Ok(());
        }
        let s = match store {
            Some(s) => s,
            None => store.insert(MemoryStore::create(file, pending[0].embedding.len())?),
        };
        s.append(pending)?;
        committed += pending.len() as u64;
        pending.clear();
        on_commit(committed);
        Ok(())
    };
    for (line_no, line) in input.lines().enumerate() {
        let line = line.map_err(io)?;
        if line.trim().is_empty() {
            continue;
        }
        let mut record = parse_line(&line).map_err(|detail| TransferError::BadLine {
            path: from.to_path_buf(),
            line: line_no + 1,
            detail,
        })?;
        if record.embedding.is_empty() {
            let bad = |detail: String| TransferError::BadLine {
                path: from.to_path_buf(),
                line: line_no + 1,
                detail,
            };
            let Some(embed) = embed else {
                return Err(bad(
                    "a record without its embedding (a compact export): import it with the \
                     embedder (`actor-reasoner memory import` does)"
                        .into(),
                ));
            };
            let text = record.experience.text();
            record.embedding = match embedded.get(&text) {
                Some(e) => e.clone(),
                None => {
                    let e = embed(&text).map_err(|e| bad(format!("embedding: {e}")))?;
                    embedded.insert(text, e.clone());
                    e
                }
            };
        }
        pending.push(record);
        if pending.len() >= batch_size {
            flush(&mut store, &mut pending)?;
        }
    }
    flush(&mut store, &mut pending)?;
    Ok(committed)
}
