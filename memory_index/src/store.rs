//! The memory on disk: one SQLite file in WAL mode.
//!
//! - Appends are transactions (one per batch) with `synchronous = FULL`: a crash or power loss
//!   loses at most the batch being written, never what was committed, and readers can open the
//!   file while a trainer appends.
//! - The file says what it is: `application_id` = "ARME" and `user_version` = schema version;
//!   a foreign SQLite file or another format is refused by name.
//! - Schema 2 added each record's understood intent of the human's words (`said_intent`).
//!   Version-1 files are read as they are (their records without it); opening one to append
//!   upgrades it in place in one transaction (a nullable column; old rows keep their checksums).
//! - Schema 3 added what training's reflection found for a record (`reflection`, JSON: the
//!   original action and each replayed action's outcome), upgraded the same way.
//! - Every row carries a CRC-32 of its content, checked on load, and `PRAGMA quick_check` runs
//!   at open, so a flipped byte or a truncated file is an error naming the file, never a panic
//!   or a silently smaller memory.

use crate::features::{FEATURES_VERSION, SCENARIO_DIM, ScenarioFeatures};
use crate::memory::{Memory, RetrievalConfig};
use crate::record::{Experience, NewRecord, Provenance};
use crate::row_codec::{RecordRow, bytes_f32, experience_crc, f32_bytes};
use crate::schema::{SCHEMA, UPGRADE_1_TO_2, UPGRADE_2_TO_3};
use ipc_schema::{DrivingStyle, HvIntent, MetaAction, ScenarioKind};
use rusqlite::{Connection, OpenFlags, OptionalExtension, params};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

pub use crate::store_error::StoreError;
use crate::store_error::classify;

/// "ARME": Actor-Reasoner MEmory.
pub const APPLICATION_ID: i32 = 0x4152_4D45;
pub const SCHEMA_VERSION: i32 = 3;
/// The oldest schema this build still reads.
pub const OLDEST_READABLE_VERSION: i32 = 1;

pub struct MemoryStore {
    conn: Connection,
    path: PathBuf,
    dim: usize,
    experience_ids: HashMap<String, i64>,
    /// The file's schema version (an old file opened read-only stays old).
    version: i32,
    /// The definition its records' scenario features follow (`features::FEATURES_VERSION`).
    features_version: u32,
}

impl MemoryStore {
    fn sqlite(&self) -> impl Fn(rusqlite::Error) -> StoreError + '_ {
        |source| classify(&self.path, source)
    }

    /// Creates a new memory file for embeddings of `dim` dimensions.
    pub fn create(path: &Path, dim: usize) -> Result<Self, StoreError> {
        if path.exists() {
            return Err(StoreError::Exists {
                path: path.to_path_buf(),
            });
        }
        let conn = Connection::open(path).map_err(|e| classify(path, e))?;
        let setup = || -> rusqlite::Result<()> {
            conn.pragma_update(None, "journal_mode", "WAL")?;
            conn.pragma_update(None, "synchronous", "FULL")?;
            conn.pragma_update(None, "application_id", APPLICATION_ID)?;
            conn.pragma_update(None, "user_version", SCHEMA_VERSION)?;
            conn.execute_batch(SCHEMA)?;
            conn.execute(
                "INSERT INTO meta (key, value) VALUES ('embedding_dim', ?1)",
                params![dim.to_string()],
            )?;
            conn.execute(
                "INSERT INTO meta (key, value) VALUES ('scenario_features', ?1)",
                params![FEATURES_VERSION.to_string()],
            )?;
            Ok(())
        };
        setup().map_err(|e| classify(path, e))?;
        Ok(Self {
            conn,
            path: path.to_path_buf(),
            dim,
            experience_ids: HashMap::new(),
            version: SCHEMA_VERSION,
            features_version: FEATURES_VERSION,
        })
    }

    /// Opens an existing memory for appending.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        Self::open_with(
            path,
            OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
    }

    /// Opens an existing memory read-only (a trainer may be appending meanwhile).
    pub fn open_read_only(path: &Path) -> Result<Self, StoreError> {
        Self::open_with(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
    }

    pub fn open_or_create(path: &Path, dim: usize) -> Result<Self, StoreError> {
        if path.exists() {
            let store = Self::open(path)?;
            store.check_features_version()?;
            if store.dim != dim {
                return Err(StoreError::BadRecord {
                    path: path.to_path_buf(),
                    detail: format!(
                        "the file holds {}-d embeddings, {dim}-d were given",
                        store.dim
                    ),
                });
            }
            Ok(store)
        } else {
            Self::create(path, dim)
        }
    }

    // Kept whole: the open-time checks run in a fixed order (id, version, integrity, upgrade) before any use.
    fn open_with(path: &Path, flags: OpenFlags) -> Result<Self, StoreError> {
        if !path.exists() {
            return Err(StoreError::Missing {
                path: path.to_path_buf(),
            });
        }
        let conn = Connection::open_with_flags(path, flags).map_err(|e| classify(path, e))?;
        let not_memory = |reason: String| StoreError::NotAMemory {
            path: path.to_path_buf(),
            reason,
        };
        let app: i32 = conn
            .query_row("PRAGMA application_id", [], |r| r.get(0))
            .map_err(|e| classify(path, e))?;
        if app != APPLICATION_ID {
            return Err(not_memory(format!(
                "application id {app:#x}, expected {APPLICATION_ID:#x}"
            )));
        }
        let version: i32 = conn
            .query_row("PRAGMA user_version", [], |r| r.get(0))
            .map_err(|e| classify(path, e))?;
        if !(OLDEST_READABLE_VERSION..=SCHEMA_VERSION).contains(&version) {
            return Err(StoreError::UnsupportedVersion {
                path: path.to_path_buf(),
                found: version,
                supported: SCHEMA_VERSION,
            });
        }
        let check: String = conn
            .query_row("PRAGMA quick_check", [], |r| r.get(0))
            .map_err(|e| classify(path, e))?;
        if check != "ok" {
            return Err(StoreError::Corrupt {
                path: path.to_path_buf(),
                detail: format!("integrity check: {check}"),
            });
        }
        let mut version = version;
        if !flags.contains(OpenFlags::SQLITE_OPEN_READ_ONLY) {
            conn.pragma_update(None, "synchronous", "FULL")
                .map_err(|e| classify(path, e))?;
            for (from, upgrade) in [(1, UPGRADE_1_TO_2), (2, UPGRADE_2_TO_3)] {
                if version != from {
                    continue;
                }
                let to = from + 1;
                conn.execute_batch(&format!(
                    "BEGIN IMMEDIATE; {upgrade} PRAGMA user_version = {to}; COMMIT;"
                ))
                .map_err(|e| classify(path, e))?;
                tracing::info!(path = %path.display(), "memory schema upgraded from version {from} to {to}");
                version = to;
            }
        }
        let dim_text: String = conn
            .query_row(
                "SELECT value FROM meta WHERE key = 'embedding_dim'",
                [],
                |r| r.get(0),
            )
            .map_err(|e| classify(path, e))?;
        let dim = dim_text.parse::<usize>().map_err(|_| StoreError::Corrupt {
            path: path.to_path_buf(),
            detail: format!("embedding_dim is {dim_text:?}"),
        })?;
        // Files written before the key existed hold the reference's features.
        let features_text: Option<String> = conn
            .query_row(
                "SELECT value FROM meta WHERE key = 'scenario_features'",
                [],
                |r| r.get(0),
            )
            .optional()
            .map_err(|e| classify(path, e))?;
        let features_version = match features_text {
            None => 1,
            Some(text) => text.parse::<u32>().map_err(|_| StoreError::Corrupt {
                path: path.to_path_buf(),
                detail: format!("scenario_features is {text:?}"),
            })?,
        };
        let mut store = Self {
            conn,
            path: path.to_path_buf(),
            dim,
            experience_ids: HashMap::new(),
            version,
            features_version,
        };
        store.experience_ids = {
            let mut stmt = store
                .conn
                .prepare("SELECT id, text FROM experiences")
                .map_err(store.sqlite())?;
            let rows = stmt
                .query_map([], |r| Ok((r.get::<_, String>(1)?, r.get::<_, i64>(0)?)))
                .map_err(store.sqlite())?;
            rows.collect::<rusqlite::Result<HashMap<_, _>>>()
                .map_err(store.sqlite())?
        };
        Ok(store)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The definition the file's scenario features follow.
    pub fn features_version(&self) -> u32 {
        self.features_version
    }

    fn check_features_version(&self) -> Result<(), StoreError> {
        if self.features_version == FEATURES_VERSION {
            return Ok(());
        }
        Err(StoreError::FeaturesVersion {
            path: self.path.clone(),
            found: self.features_version,
            expected: FEATURES_VERSION,
        })
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The file's schema version.
    pub fn version(&self) -> i32 {
        self.version
    }

    pub fn count(&self) -> Result<u64, StoreError> {
        self.conn
            .query_row("SELECT COUNT(*) FROM records", [], |r| r.get::<_, i64>(0))
            .map(|n| n as u64)
            .map_err(self.sqlite())
    }

    fn bad(&self, detail: String) -> StoreError {
        StoreError::BadRecord {
            path: self.path.clone(),
            detail,
        }
    }

    // Kept whole: one transaction: checks, experience dedup and record inserts commit or fail together.
    /// Appends `records` in one transaction; returns their ids. Nothing is written when any
    /// record is invalid.
    pub fn append(&mut self, records: &[NewRecord]) -> Result<Vec<u64>, StoreError> {
        for (i, r) in records.iter().enumerate() {
            if r.embedding.len() != self.dim {
                return Err(self.bad(format!(
                    "record {i}: {}-d embedding, the file holds {}-d",
                    r.embedding.len(),
                    self.dim
                )));
            }
            if !r.features.is_finite() || r.embedding.iter().any(|x| !x.is_finite()) {
                return Err(self.bad(format!("record {i}: features or embedding not finite")));
            }
        }
        let path = self.path.clone();
        let tx = self.conn.transaction().map_err(|e| classify(&path, e))?;
        let mut ids = Vec::with_capacity(records.len());
        let mut new_experiences: Vec<(String, i64)> = Vec::new();
        {
            let mut insert_exp = tx
                .prepare_cached(
                    "INSERT INTO experiences (text, embedding, crc) VALUES (?1, ?2, ?3)",
                )
                .map_err(|e| classify(&path, e))?;
            let mut insert_rec = tx
                .prepare_cached(
                    "INSERT INTO records (scenario, block_style, features, experience_id, intent, style, instruction, ehmi, action, episode_seed, step, model_tag, crc, said_intent, reflection)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15)",
                )
                .map_err(|e| classify(&path, e))?;
            for r in records {
                let text = r.experience.text();
                let known = self.experience_ids.get(&text).copied().or_else(|| {
                    new_experiences
                        .iter()
                        .find(|(t, _)| *t == text)
                        .map(|(_, id)| *id)
                });
                let experience_id = match known {
                    Some(id) => id,
                    None => {
                        let mut unit = r.embedding.clone();
                        if !crate::record::normalise(&mut unit) {
                            return Err(StoreError::BadRecord {
                                path,
                                detail: "zero embedding".into(),
                            });
                        }
                        let blob = f32_bytes(&unit);
                        insert_exp
                            .execute(params![text, blob, experience_crc(&text, &blob)])
                            .map_err(|e| classify(&path, e))?;
                        let id = tx.last_insert_rowid();
                        new_experiences.push((text, id));
                        id
                    }
                };
                let features = f32_bytes(&r.features.0);
                let reflection = match &r.provenance.reflection {
                    None => None,
                    Some(reflection) => Some(serde_json::to_string(reflection).map_err(|e| {
                        StoreError::BadRecord {
                            path: path.clone(),
                            detail: format!("reflection: {e}"),
                        }
                    })?),
                };
                let row = RecordRow {
                    scenario: r.provenance.scenario.code(),
                    block_style: r.block_style.code(),
                    features: &features,
                    experience_id,
                    intent: r.experience.intent.code(),
                    style: r.experience.style.code(),
                    instruction: &r.experience.instruction,
                    ehmi: &r.experience.ehmi,
                    action: r.action.code(),
                    episode_seed: r.provenance.episode_seed as i64,
                    step: r.provenance.step as i64,
                    model_tag: &r.provenance.model_tag,
                    said_intent: r.experience.said_intent.map(HvIntent::code),
                    reflection: reflection.as_deref(),
                };
                insert_rec
                    .execute(params![
                        row.scenario,
                        row.block_style,
                        row.features,
                        row.experience_id,
                        row.intent,
                        row.style,
                        row.instruction,
                        row.ehmi,
                        row.action,
                        row.episode_seed,
                        row.step,
                        row.model_tag,
                        row.crc(),
                        row.said_intent,
                        row.reflection
                    ])
                    .map_err(|e| classify(&path, e))?;
                ids.push(tx.last_insert_rowid() as u64);
            }
        }
        tx.commit().map_err(|e| classify(&path, e))?;
        self.experience_ids.extend(new_experiences);
        Ok(ids)
    }

    /// Deletes the records with these ids in one transaction (consolidation); ids not in the
    /// file are ignored. Returns how many were deleted.
    pub fn remove(&mut self, ids: &[u64]) -> Result<usize, StoreError> {
        let path = self.path.clone();
        let tx = self.conn.transaction().map_err(|e| classify(&path, e))?;
        let mut deleted = 0;
        {
            let mut delete = tx
                .prepare_cached("DELETE FROM records WHERE id = ?1")
                .map_err(|e| classify(&path, e))?;
            for &id in ids {
                let id = i64::try_from(id).map_err(|_| StoreError::BadRecord {
                    path: path.clone(),
                    detail: format!("record id {id} is out of range"),
                })?;
                deleted += delete
                    .execute(params![id])
                    .map_err(|e| classify(&path, e))?;
            }
        }
        tx.commit().map_err(|e| classify(&path, e))?;
        Ok(deleted)
    }

    /// Reads every record, checks it, and builds the in-memory indexes.
    pub fn load(&self, config: RetrievalConfig) -> Result<Memory, StoreError> {
        self.check_features_version()?;
        let embeddings = self.load_embeddings()?;
        let mut memory = Memory::new(self.dim, config);
        let said_intent_column = if self.version >= 2 {
            "said_intent"
        } else {
            "NULL"
        };
        let reflection_column = if self.version >= 3 {
            "reflection"
        } else {
            "NULL"
        };
        let mut stmt = self
            .conn
            .prepare(&format!("SELECT id, scenario, block_style, features, experience_id, intent, style, instruction, ehmi, action, episode_seed, step, model_tag, crc, {said_intent_column}, {reflection_column} FROM records ORDER BY id"))
            .map_err(self.sqlite())?;
        let mut rows = stmt.query([]).map_err(self.sqlite())?;
        while let Some(row) = rows.next().map_err(self.sqlite())? {
            let (id, record) = self.record_of(row, &embeddings)?;
            memory
                .push(id as u64, record)
                .map_err(|e| self.corrupt(format!("record {id}: {e}")))?;
        }
        memory.rebuild();
        Ok(memory)
    }

    fn corrupt(&self, detail: String) -> StoreError {
        StoreError::Corrupt {
            path: self.path.clone(),
            detail,
        }
    }

    /// Every experience's embedding by id, each checked against its checksum and dimension.
    fn load_embeddings(&self) -> Result<HashMap<i64, Vec<f32>>, StoreError> {
        let corrupt = |detail: String| self.corrupt(detail);
        let mut embeddings: HashMap<i64, Vec<f32>> = HashMap::new();
        let mut stmt = self
            .conn
            .prepare("SELECT id, text, embedding, crc FROM experiences")
            .map_err(self.sqlite())?;
        let mut rows = stmt.query([]).map_err(self.sqlite())?;
        while let Some(row) = rows.next().map_err(self.sqlite())? {
            let id: i64 = row.get(0).map_err(self.sqlite())?;
            let text: String = row.get(1).map_err(self.sqlite())?;
            let blob: Vec<u8> = row.get(2).map_err(self.sqlite())?;
            let crc: i64 = row.get(3).map_err(self.sqlite())?;
            if experience_crc(&text, &blob) != crc {
                return Err(corrupt(format!("experience {id}: checksum mismatch")));
            }
            let e = bytes_f32(&blob)
                .filter(|e| e.len() == self.dim)
                .ok_or_else(|| {
                    corrupt(format!(
                        "experience {id}: embedding of {} bytes",
                        blob.len()
                    ))
                })?;
            embeddings.insert(id, e);
        }
        Ok(embeddings)
    }

    /// One row of `records` (columns in `load`'s order), checked, with its embedding.
    // Kept whole: decodes one row's columns in the SELECT's order, then checks checksum and codes.
    fn record_of(
        &self,
        row: &rusqlite::Row<'_>,
        embeddings: &HashMap<i64, Vec<f32>>,
    ) -> Result<(i64, NewRecord), StoreError> {
        let corrupt = |detail: String| self.corrupt(detail);
        let id: i64 = row.get(0).map_err(self.sqlite())?;
        let get_u8 = |i: usize| -> Result<u8, StoreError> {
            let v: i64 = row.get(i).map_err(self.sqlite())?;
            u8::try_from(v).map_err(|_| corrupt(format!("record {id}: column {i} holds {v}")))
        };
        let (scenario, block_style, intent, style, action) =
            (get_u8(1)?, get_u8(2)?, get_u8(5)?, get_u8(6)?, get_u8(9)?);
        let features_blob: Vec<u8> = row.get(3).map_err(self.sqlite())?;
        let experience_id: i64 = row.get(4).map_err(self.sqlite())?;
        let instruction: String = row.get(7).map_err(self.sqlite())?;
        let ehmi: String = row.get(8).map_err(self.sqlite())?;
        let episode_seed: i64 = row.get(10).map_err(self.sqlite())?;
        let step: i64 = row.get(11).map_err(self.sqlite())?;
        let model_tag: String = row.get(12).map_err(self.sqlite())?;
        let crc: i64 = row.get(13).map_err(self.sqlite())?;
        let said_intent = match row.get::<_, Option<i64>>(14).map_err(self.sqlite())? {
            None => None,
            Some(v) => Some(
                u8::try_from(v)
                    .map_err(|_| corrupt(format!("record {id}: said_intent holds {v}")))?,
            ),
        };
        let reflection_text: Option<String> = row.get(15).map_err(self.sqlite())?;
        let check = RecordRow {
            scenario,
            block_style,
            features: &features_blob,
            experience_id,
            intent,
            style,
            instruction: &instruction,
            ehmi: &ehmi,
            action,
            episode_seed,
            step,
            model_tag: &model_tag,
            said_intent,
            reflection: reflection_text.as_deref(),
        };
        if check.crc() != crc {
            return Err(corrupt(format!("record {id}: checksum mismatch")));
        }
        let bad_code = |e: ipc_schema::SchemaError| corrupt(format!("record {id}: {e}"));
        let reflection = reflection_text
            .map(|text| serde_json::from_str(&text))
            .transpose()
            .map_err(|e| corrupt(format!("record {id}: reflection: {e}")))?;
        let features = bytes_f32(&features_blob)
            .filter(|f| f.len() == SCENARIO_DIM)
            .map(|f| ScenarioFeatures(std::array::from_fn(|k| f[k])))
            .ok_or_else(|| {
                corrupt(format!(
                    "record {id}: features of {} bytes",
                    features_blob.len()
                ))
            })?;
        let embedding = embeddings.get(&experience_id).cloned().ok_or_else(|| {
            corrupt(format!(
                "record {id}: experience {experience_id} is missing"
            ))
        })?;
        let record = NewRecord {
            block_style: DrivingStyle::try_from(block_style).map_err(bad_code)?,
            features,
            experience: Experience {
                intent: HvIntent::try_from(intent).map_err(bad_code)?,
                style: DrivingStyle::try_from(style).map_err(bad_code)?,
                instruction,
                ehmi,
                said_intent: said_intent
                    .map(HvIntent::try_from)
                    .transpose()
                    .map_err(bad_code)?,
            },
            embedding,
            action: MetaAction::try_from(action).map_err(bad_code)?,
            provenance: Provenance {
                scenario: ScenarioKind::try_from(scenario).map_err(bad_code)?,
                episode_seed: episode_seed as u64,
                step: u32::try_from(step)
                    .map_err(|_| corrupt(format!("record {id}: step {step}")))?,
                model_tag,
                reflection,
            },
        };
        Ok((id, record))
    }
}
