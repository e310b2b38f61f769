//! Training a memory: the Reasoner drives seeded episodes of every scenario, human count and
//! population asked for, balanced by the humans' style, on parallel workers; each episode that
//! went wrong is reflected on (`reflection`). Episodes are merged into the memory in their
//! order, one transaction each, by the insertion filter, so a run on several workers writes the
//! same memory as on one; a progress file next to the memory says which episodes are done, so
//! an interrupted run resumes without losing or duplicating records.

use crate::reasoner_driver::DriverStats;
use crate::reflection::ReflectionSettings;
pub use crate::train_lock::{TrainLock, lock_path};
use crate::training_episode::{Driving, EpisodePlan, EpisodeTraining, TrainingCells};
use ipc_schema::{EmptyLayerRule, HumanPopulation, ScenarioKind};
use memory_index::{
    InsertionDecision, InsertionPolicy, Memory, MemoryStore, NewRecord, RetrievalConfig,
    StoreError, insertion::Candidate,
};
use rayon::prelude::*;
use reasoner::Reasoner;
use serde::{Deserialize, Serialize};
use sim::metrics::Outcome;
use sim::{EpisodeKind, WorldConfig, episode_seed};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub scenarios: Vec<ScenarioKind>,
    /// Episodes per scenario, spread over its kinds in turn ([`TrainingCells`]).
    pub episodes: u64,
    pub seed: u64,
    /// The Reasoner decides every this many 0.1 s steps (the action is held in between).
    pub reason_every_steps: u32,
    pub insertion: InsertionPolicy,
    /// The world of each population trained against (its phrase book among the rest).
    pub worlds: Vec<(HumanPopulation, WorldConfig)>,
    /// Human counts to train with (`None`: every count each scenario supports).
    pub hv_counts: Option<Vec<usize>>,
    pub reflection: ReflectionSettings,
    /// The kinematic envelope around the Reasoner's actions while it trains.
    pub envelope: Option<actor::GuardConfig>,
    /// Rounds after the first in which the Actor drives from the memory as it stood when the
    /// round began, the Reasoner labelling the states it reaches (0: the Reasoner drives
    /// throughout). A scenario's episodes are split evenly between the rounds.
    pub actor_rounds: u32,
    pub retrieval: RetrievalConfig,
}

impl TrainOptions {
    /// `episodes` per scenario of `scenarios` against the reference's humans, every human
    /// count, a Reasoner call every 0.5 s, reflection on, the default filter and retrieval.
    pub fn new(scenarios: Vec<ScenarioKind>, episodes: u64, seed: u64) -> Self {
        Self {
            scenarios,
            episodes,
            seed,
            reason_every_steps: 5,
            insertion: InsertionPolicy::default(),
            worlds: vec![(HumanPopulation::Reference, WorldConfig::default())],
            hv_counts: None,
            reflection: ReflectionSettings::default(),
            envelope: Some(actor::GuardConfig::default()),
            actor_rounds: 2,
            retrieval: RetrievalConfig::default(),
        }
    }

    /// What a resumed run must share with the run that began the memory, besides the seed.
    fn settings_text(&self) -> String {
        let populations: Vec<&str> = self.worlds.iter().map(|(p, _)| p.as_str()).collect();
        let counts = self.hv_counts.as_ref().map_or_else(
            || "all".to_string(),
            |c| {
                c.iter()
                    .map(|n| n.to_string())
                    .collect::<Vec<_>>()
                    .join(",")
            },
        );
        let reflection = match self.reflection.enabled {
            true => format!("on, {} decisions", self.reflection.max_decisions),
            false => "off".to_string(),
        };
        // Named only when not the default, so that progress files of earlier runs resume.
        let empty_layer = match self.retrieval.empty_rule {
            EmptyLayerRule::Slower => String::new(),
            rule => format!("; empty layer {rule}"),
        };
        format!(
            "humans {}; human counts {counts}; envelope {}; actor rounds {}; reflection {reflection}{empty_layer}",
            populations.join(","),
            if self.envelope.is_some() { "on" } else { "off" },
            self.actor_rounds,
        )
    }

    fn cells(&self, scenario: ScenarioKind) -> TrainingCells {
        let populations: Vec<HumanPopulation> = self.worlds.iter().map(|(p, _)| *p).collect();
        TrainingCells::new(scenario, self.hv_counts.as_deref(), &populations)
    }

    /// The round episode `episode` of a scenario belongs to (0: the Reasoner drives).
    fn round_of(&self, episode: u64) -> u64 {
        let rounds = u64::from(self.actor_rounds) + 1;
        (episode * rounds / self.episodes.max(1)).min(rounds - 1)
    }

    fn world(&self, humans: HumanPopulation) -> Option<&WorldConfig> {
        self.worlds
            .iter()
            .find(|(p, _)| *p == humans)
            .map(|(_, w)| w)
    }
}

/// A Reasoner of its own per parallel worker, with the experience embeddings it computed.
pub struct TrainWorker {
    pub reasoner: Reasoner,
    /// The Reasoner beside the Actor when the Actor drives (rounds after the first).
    pub actor_reasoner: Option<Reasoner>,
}

impl TrainWorker {
    /// A worker for runs where only the Reasoner drives.
    pub fn new(reasoner: Reasoner) -> Self {
        Self {
            reasoner,
            actor_reasoner: None,
        }
    }

    /// A worker for runs where the Actor drives in later rounds.
    pub fn with_actor(reasoner: Reasoner, actor_reasoner: Reasoner) -> Self {
        Self {
            actor_reasoner: Some(actor_reasoner),
            ..Self::new(reasoner)
        }
    }
}

/// What the progress file records (checked on resume against the options).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct ProgressFile {
    seed: u64,
    reason_every_steps: u32,
    model_tag: String,
    /// [`TrainOptions::settings_text`]; absent from files of earlier versions.
    #[serde(default)]
    settings: Option<String>,
    /// Episodes done per scenario (always a prefix 0..n).
    done: BTreeMap<String, u64>,
}

/// Counts over a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrainTotals {
    pub kept: u64,
    pub skipped: u64,
    /// Episodes per outcome: success, collision, deadlock, timeout.
    pub outcomes: [u64; 4],
    pub dangerous_episodes: u64,
    pub reflected: u64,
    pub corrected: u64,
    pub replays: u64,
    /// Decisions left out because every action replayed in their place collided.
    pub unsalvageable: u64,
    /// Unreflected records removed because a reflected one contradicted them.
    pub removed: u64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct TrainProgress {
    pub scenario: ScenarioKind,
    pub episode: u64,
    pub kind: EpisodeKind,
    pub humans: HumanPopulation,
    pub outcome: Outcome,
    pub episodes_done: u64,
    pub episodes_total: u64,
    pub totals: TrainTotals,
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
    #[error("{0}")]
    Invalid(String),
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
            let settings = options.settings_text();
            if p.settings.as_ref().is_some_and(|s| *s != settings) {
                return Err(TrainError::Progress {
                    path: progress_file.to_path_buf(),
                    detail: format!(
                        "this memory was trained with {}, this run asks for {settings}; \
                         resume with the same settings or train into a new file",
                        p.settings.unwrap_or_default()
                    ),
                });
            }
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
            settings: Some(options.settings_text()),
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

/// Offers an episode's candidates to the memory in their order and writes the kept ones in one
/// transaction; a reflected record first removes the unreflected ones it contradicts.
fn merge_episode(
    store: &mut MemoryStore,
    memory: &mut Memory,
    policy: &InsertionPolicy,
    episode: &EpisodeTraining,
    totals: &mut TrainTotals,
) -> Result<(), TrainError> {
    // Provisional ids for this episode's records until the store numbers them.
    const PROVISIONAL: u64 = u64::MAX / 2;
    let mut kept: Vec<NewRecord> = Vec::new();
    let mut removed: Vec<u64> = Vec::new();
    for c in &episode.candidates {
        let candidate = Candidate {
            scenario: c.record.provenance.scenario,
            block_style: c.record.block_style,
            features: &c.record.features,
            embedding: &c.record.embedding,
            action: c.record.action,
            delta_ttcp_now_s: c.delta_ttcp_now_s,
            // The human left or the conflict is gone: the decision resolved it.
            delta_ttcp_next_s: c.delta_ttcp_next_s.unwrap_or(f64::INFINITY),
            reflected: c.record.provenance.reflection.is_some(),
        };
        match policy.decide(memory, &candidate) {
            InsertionDecision::Keep => {}
            _ => {
                totals.skipped += 1;
                continue;
            }
        }
        if candidate.reflected {
            let contradicted = policy.contradicted_by(memory, &candidate);
            if !contradicted.is_empty() {
                memory.retain(|r| !contradicted.contains(&r.id));
                let provisional: Vec<u64> = contradicted
                    .iter()
                    .filter(|id| **id >= PROVISIONAL)
                    .map(|id| id - PROVISIONAL)
                    .collect();
                // This episode's own records are dropped before they are written.
                let mut position = 0u64;
                kept.retain(|_| {
                    position += 1;
                    !provisional.contains(&(position - 1))
                });
                removed.extend(contradicted.iter().filter(|id| **id < PROVISIONAL));
                renumber_provisional(memory, kept.len(), PROVISIONAL);
            }
        }
        memory
            .push(PROVISIONAL + kept.len() as u64, c.record.clone())
            .map_err(|e| TrainError::Invalid(format!("a trained record was refused: {e}")))?;
        kept.push(c.record.clone());
    }
    if !removed.is_empty() {
        totals.removed += store.remove(&removed)? as u64;
    }
    let ids = store.append(&kept)?;
    memory.set_last_ids(&ids);
    totals.kept += kept.len() as u64;
    Ok(())
}

/// After records of this episode were dropped, numbers its remaining provisional records again
/// 0, 1, ... in their order (they are the memory's last `count`).
fn renumber_provisional(memory: &mut Memory, count: usize, base: u64) {
    let ids: Vec<u64> = (0..count as u64).map(|i| base + i).collect();
    memory.set_last_ids(&ids);
}

fn add_episode(totals: &mut TrainTotals, episode: &EpisodeTraining) {
    let slot = match episode.metrics.outcome {
        Outcome::Success => 0,
        Outcome::Collision => 1,
        Outcome::Deadlock => 2,
        Outcome::Timeout => 3,
    };
    totals.outcomes[slot] += 1;
    totals.dangerous_episodes +=
        u64::from(episode.metrics.interactions.iter().any(|i| i.dangerous));
    totals.reflected += u64::from(episode.reflected);
    totals.corrected += u64::from(episode.corrected);
    totals.replays += u64::from(episode.replays);
    totals.unsalvageable += u64::from(episode.dropped);
}

/// The episodes still to run, scenario by scenario interleaved: (scenario, episode).
fn remaining_episodes(progress: &ProgressFile, options: &TrainOptions) -> Vec<(ScenarioKind, u64)> {
    let mut jobs = Vec::new();
    for episode in 0..options.episodes {
        for scenario in &options.scenarios {
            let done = progress.done.get(scenario.as_str()).copied().unwrap_or(0);
            if episode >= done {
                jobs.push((*scenario, episode));
            }
        }
    }
    jobs
}

/// Trains into `store` on `workers` (one Reasoner each), resuming from its progress file;
/// `on_episode` is called after each episode is merged (progress bars).
pub fn train(
    store: &mut MemoryStore,
    workers: &mut [TrainWorker],
    options: &TrainOptions,
    mut on_episode: impl FnMut(&TrainProgress),
) -> Result<TrainTotals, TrainError> {
    let cells = checked_cells(workers, options)?;
    let Some(first) = workers.first() else {
        return Err(TrainError::Invalid(
            "training needs at least one worker".into(),
        ));
    };
    let _lock = TrainLock::acquire(store.path())?;
    let progress_file = progress_path(store.path());
    let mut progress = resumed_progress(&progress_file, options, &first.reasoner)?;
    let mut memory = store.load(options.retrieval)?;
    count_written_episodes(&mut progress, &memory, options);
    // Written now, so that the settings are bound to this memory even before an episode ends.
    write_progress(&progress_file, &progress)?;
    let jobs = remaining_episodes(&progress, options);
    let total = options.episodes * options.scenarios.len() as u64;
    let resumed_from = total - jobs.len() as u64;
    let mut episodes_done = resumed_from;
    let mut totals = TrainTotals::default();
    // Enough episodes per batch to keep every worker busy; merged in order after each batch.
    let batch = workers.len() * 8;
    let mut jobs = jobs.as_slice();
    while !jobs.is_empty() {
        // One round at a time: the Actor of a round drives from the memory as it began.
        let round = options.round_of(jobs[0].1);
        let in_round = jobs
            .iter()
            .take_while(|(_, e)| options.round_of(*e) == round)
            .count();
        let (this_round, later) = jobs.split_at(in_round);
        jobs = later;
        let snapshot = (round > 0).then(|| {
            let mut m = memory.clone();
            m.rebuild();
            m
        });
        for chunk in this_round.chunks(batch) {
            let trained = run_batch(workers, chunk, &cells, options, snapshot.as_ref())?;
            for ((scenario, episode), result) in chunk.iter().zip(trained) {
                merge_episode(store, &mut memory, &options.insertion, &result, &mut totals)?;
                progress
                    .done
                    .insert(scenario.as_str().to_string(), episode + 1);
                write_progress(&progress_file, &progress)?;
                add_episode(&mut totals, &result);
                episodes_done += 1;
                on_episode(&TrainProgress {
                    scenario: *scenario,
                    episode: *episode,
                    kind: result.kind,
                    humans: result.humans,
                    outcome: result.metrics.outcome,
                    episodes_done,
                    episodes_total: total,
                    totals: totals.clone(),
                    last: result.stats,
                    resumed_from,
                });
            }
        }
    }
    Ok(totals)
}

/// Each scenario's training cells, after checking the options and the workers fit them.
fn checked_cells(
    workers: &[TrainWorker],
    options: &TrainOptions,
) -> Result<Vec<(ScenarioKind, TrainingCells)>, TrainError> {
    if workers.is_empty() {
        return Err(TrainError::Invalid(
            "training needs at least one worker".into(),
        ));
    }
    if options.actor_rounds > 0 && workers.iter().any(|w| w.actor_reasoner.is_none()) {
        return Err(TrainError::Invalid(
            "the Actor drives in later rounds: every worker needs a Reasoner for it".into(),
        ));
    }
    for (humans, _) in &options.worlds {
        if options.worlds.iter().filter(|(p, _)| p == humans).count() > 1 {
            return Err(TrainError::Invalid(format!(
                "population {humans} given twice"
            )));
        }
    }
    let cells: Vec<(ScenarioKind, TrainingCells)> = options
        .scenarios
        .iter()
        .map(|s| (*s, options.cells(*s)))
        .collect();
    for (scenario, c) in &cells {
        if c.is_empty() {
            return Err(TrainError::Invalid(format!(
                "no episodes of {scenario} match the human counts and populations asked for"
            )));
        }
    }
    Ok(cells)
}

/// Runs `chunk` on the workers, each taking the next free episode (one with replays takes many
/// times longer than one without); the results in `chunk`'s order, whoever ran them.
fn run_batch(
    workers: &mut [TrainWorker],
    chunk: &[(ScenarioKind, u64)],
    cells: &[(ScenarioKind, TrainingCells)],
    options: &TrainOptions,
    actor_memory: Option<&Memory>,
) -> Result<Vec<EpisodeTraining>, TrainError> {
    let next = AtomicUsize::new(0);
    let per_worker: Vec<Vec<(usize, EpisodeTraining)>> = workers
        .par_iter_mut()
        .map(|worker| {
            let mut done = Vec::new();
            loop {
                let j = next.fetch_add(1, Ordering::Relaxed);
                let Some((scenario, episode)) = chunk.get(j) else {
                    break;
                };
                let scenario_cells = cells
                    .iter()
                    .find(|(s, _)| s == scenario)
                    .map(|(_, c)| c)
                    .ok_or_else(|| TrainError::Invalid(format!("{scenario} has no cells")))?;
                let (_, humans) = scenario_cells.of(*episode);
                let world = options.world(humans).ok_or_else(|| {
                    TrainError::Invalid(format!("no world for the {humans} population"))
                })?;
                let plan = EpisodePlan {
                    scenario: *scenario,
                    episode: *episode,
                    run_seed: options.seed,
                    cells: scenario_cells,
                    world,
                    reason_every_steps: options.reason_every_steps,
                    reflection: options.reflection,
                    imposed: Vec::new(),
                    envelope: options.envelope,
                };
                let driving = match (actor_memory, worker.actor_reasoner.as_mut()) {
                    (Some(memory), Some(reasoner)) => Driving::Actor { memory, reasoner },
                    _ => Driving::Reasoner,
                };
                done.push((j, plan.train(&mut worker.reasoner, driving)?));
            }
            Ok(done)
        })
        .collect::<Result<_, TrainError>>()?;
    let mut all: Vec<(usize, EpisodeTraining)> = per_worker.into_iter().flatten().collect();
    all.sort_by_key(|(j, _)| *j);
    Ok(all.into_iter().map(|(_, t)| t).collect())
}
