//! Training a memory: the Reasoner drives seeded episodes against one human of random style;
//! the kept decisions go to the store one episode per transaction, and a progress file next to
//! the memory says which episodes are done, so an interrupted run resumes without losing or
//! duplicating records.

use crate::reasoner_driver::{DriverStats, ReasonerDriver};
use ipc_schema::ScenarioKind;
use memory_index::{InsertionPolicy, Memory, MemoryStore, RetrievalConfig, StoreError};
use reasoner::Reasoner;
use serde::{Deserialize, Serialize};
use sim::{EpisodeKind, EpisodeSpec, RunOptions, WorldConfig, episode_seed, run_episode};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub scenarios: Vec<ScenarioKind>,
    /// Episodes per scenario.
    pub episodes: u64,
    pub seed: u64,
    /// The Reasoner decides every this many 0.1 s steps (the action is held in between).
    pub reason_every_steps: u32,
    pub insertion: InsertionPolicy,
    pub world: WorldConfig,
    pub retrieval: RetrievalConfig,
}

/// What the progress file records (checked on resume against the options).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct ProgressFile {
    seed: u64,
    reason_every_steps: u32,
    model_tag: String,
    /// Episodes done per scenario (always a prefix 0..n).
    done: BTreeMap<String, u64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct TrainProgress {
    pub scenario: ScenarioKind,
    pub episode: u64,
    pub episodes_done: u64,
    pub episodes_total: u64,
    pub kept: u64,
    pub skipped: u64,
    pub last: DriverStats,
    /// Episodes found already done when the run started.
    pub resumed_from: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("memory store: {0}")]
    Store(#[from] StoreError),
    #[error("progress file {path}: {detail}")]
    Progress { path: PathBuf, detail: String },
    #[error("episode: {0}")]
    Episode(#[from] sim::EpisodeError),
    #[error("simulator: {0}")]
    Sim(#[from] sim::world::SimError),
    #[error(
        "{path}: another `train` is writing this memory (its lock {lock} is held); wait for it or stop it first"
    )]
    Busy { path: PathBuf, lock: PathBuf },
    #[error("lock file {path}: {detail}")]
    Lock { path: PathBuf, detail: String },
}

/// The lock file of a memory file under training.
pub fn lock_path(memory: &Path) -> PathBuf {
    let mut name = memory.file_name().unwrap_or_default().to_os_string();
    name.push(".train.lock");
    memory.with_file_name(name)
}

/// Holds the memory's training lock until dropped. Two trainers on one file would both run
/// the next episode and write its records twice; the operating system releases the lock when
/// the holder exits, however it exits.
#[derive(Debug)]
pub struct TrainLock {
    _file: std::fs::File,
}

impl TrainLock {
    pub fn acquire(memory: &Path) -> Result<Self, TrainError> {
        let lock = lock_path(memory);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock)
            .map_err(|e| TrainError::Lock {
                path: lock.clone(),
                detail: e.to_string(),
            })?;
        match file.try_lock() {
            Ok(()) => Ok(Self { _file: file }),
            Err(std::fs::TryLockError::WouldBlock) => Err(TrainError::Busy {
                path: memory.to_path_buf(),
                lock,
            }),
            Err(std::fs::TryLockError::Error(e)) => Err(TrainError::Lock {
                path: lock,
                detail: e.to_string(),
            }),
        }
    }
}

/// The progress file of a memory file.
pub fn progress_path(memory: &Path) -> PathBuf {
    let mut name = memory.file_name().unwrap_or_default().to_os_string();
    name.push(".progress.json");
    memory.with_file_name(name)
}

fn read_progress(path: &Path) -> Result<Option<ProgressFile>, TrainError> {
    match std::fs::read_to_string(path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| TrainError::Progress {
                path: path.to_path_buf(),
                detail: e.to_string(),
            }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(TrainError::Progress {
            path: path.to_path_buf(),
            detail: e.to_string(),
        }),
    }
}

fn write_progress(path: &Path, p: &ProgressFile) -> Result<(), TrainError> {
    let bad = |e: String| TrainError::Progress {
        path: path.to_path_buf(),
        detail: e,
    };
    let tmp = path.with_extension("tmp");
    let text = serde_json::to_string_pretty(p).map_err(|e| bad(e.to_string()))?;
    std::fs::write(&tmp, text).map_err(|e| bad(e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|e| bad(e.to_string()))
}

/// The progress file's state, checked against this run's settings, or a fresh one.
fn resumed_progress(
    progress_file: &Path,
    options: &TrainOptions,
    reasoner: &Reasoner,
) -> Result<ProgressFile, TrainError> {
    Ok(match read_progress(progress_file)? {
        Some(p) => {
            if p.seed != options.seed || p.reason_every_steps != options.reason_every_steps {
                return Err(TrainError::Progress {
                    path: progress_file.to_path_buf(),
                    detail: format!(
                        "this memory was trained with --seed {} and a Reasoner call every {} steps; \
                         resume with the same settings or train into a new file",
                        p.seed, p.reason_every_steps
                    ),
                });
            }
            p
        }
        None => ProgressFile {
            seed: options.seed,
            reason_every_steps: options.reason_every_steps,
            model_tag: reasoner.model_tag(),
            done: BTreeMap::new(),
        },
    })
}

/// A crash after the records were written but before the progress file was: the records name
/// their episode, so that episode counts as done.
fn count_written_episodes(progress: &mut ProgressFile, memory: &Memory, options: &TrainOptions) {
    for scenario in &options.scenarios {
        let key = scenario.as_str().to_string();
        let mut done = progress.done.get(&key).copied().unwrap_or(0);
        loop {
            let seed = episode_seed(options.seed, done);
            let written = memory
                .records()
                .iter()
                .any(|r| r.provenance.scenario == *scenario && r.provenance.episode_seed == seed);
            if !written {
                break;
            }
            done += 1;
        }
        progress.done.insert(key, done);
    }
}

/// One training episode: the records the insertion filter kept, and the driver's counts.
fn train_episode(
    reasoner: &mut Reasoner,
    memory: &mut Memory,
    options: &TrainOptions,
    scenario: ScenarioKind,
    episode: u64,
) -> Result<(Vec<memory_index::NewRecord>, DriverStats), TrainError> {
    let seed = episode_seed(options.seed, episode);
    let kind = EpisodeKind {
        scenario,
        hv_count: 1,
        style: None,
    };
    let spec = EpisodeSpec::draw(kind, seed).map_err(sim::EpisodeError::from)?;
    let mut driver = ReasonerDriver::new(
        reasoner,
        memory,
        options.insertion,
        options.reason_every_steps,
        seed,
    );
    run_episode(
        &spec,
        episode,
        1,
        &mut driver,
        RunOptions {
            on_step: None,
            config: &options.world,
            full_length: false,
            record_trajectory: false,
            speech: Box::new(sim::speech::ReferenceSpeech::from_book(
                options.world.phrase_book.as_ref(),
            )),
        },
    )?;
    Ok((std::mem::take(&mut driver.kept), driver.stats.clone()))
}

/// Trains into `store`, resuming from its progress file; `on_episode` is called after each
/// episode (progress bars).
pub fn train(
    store: &mut MemoryStore,
    reasoner: &mut Reasoner,
    options: &TrainOptions,
    mut on_episode: impl FnMut(&TrainProgress),
) -> Result<u64, TrainError> {
    let _lock = TrainLock::acquire(store.path())?;
    let progress_file = progress_path(store.path());
    let mut progress = resumed_progress(&progress_file, options, reasoner)?;
    let mut memory = store.load(options.retrieval)?;
    count_written_episodes(&mut progress, &memory, options);
    // Written now, so that the settings are bound to this memory even before an episode ends.
    write_progress(&progress_file, &progress)?;
    // Only this run's scenarios count: a memory may hold others trained by earlier runs.
    let resumed_from: u64 = options
        .scenarios
        .iter()
        .map(|s| {
            let done = progress.done.get(s.as_str()).copied().unwrap_or(0);
            done.min(options.episodes)
        })
        .sum();
    let total = options.episodes * options.scenarios.len() as u64;
    let mut episodes_done = resumed_from;
    let (mut kept, mut skipped) = (0u64, 0u64);
    for scenario in &options.scenarios {
        let key = scenario.as_str().to_string();
        let start = progress.done.get(&key).copied().unwrap_or(0);
        for episode in start..options.episodes {
            let (records, stats) =
                train_episode(reasoner, &mut memory, options, *scenario, episode)?;
            store.append(&records)?;
            progress.done.insert(key.clone(), episode + 1);
            write_progress(&progress_file, &progress)?;
            // Reload so the in-memory ids are the store's (the driver used provisional ones).
            memory = store.load(options.retrieval)?;
            kept += u64::from(stats.kept);
            skipped += u64::from(stats.skipped_tightens + stats.skipped_duplicate);
            episodes_done += 1;
            on_episode(&TrainProgress {
                scenario: *scenario,
                episode,
                episodes_done,
                episodes_total: total,
                kept,
                skipped,
                last: stats,
                resumed_from,
            });
        }
    }
    Ok(kept)
}
