//! `actor-reasoner train`: the Reasoner drives against simulated humans and its kept decisions
//! become the Actor's memory (the paper's Algorithm 1), on every core, with the decisions of
//! episodes that went wrong reflected on by replay. Resumable.

use crate::ScenarioArg;
use crate::intent_cmd::HumanArgs;
use crate::reason_cmd::ReasonerArgs;
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use evaluation::reflection::ReflectionSettings;
use evaluation::{TrainOptions, TrainProgress, TrainWorker, train};
use indicatif::{ProgressBar, ProgressStyle};
use ipc_schema::{CorpusSplit, HumanPopulation};
use memory_index::MemoryStore;
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// Which human populations training meets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TrainHumans {
    /// The reference's humans and the mixed population, in equal shares.
    Both,
    Reference,
    Mixed,
}

impl TrainHumans {
    fn populations(self) -> Vec<HumanPopulation> {
        match self {
            TrainHumans::Both => vec![HumanPopulation::Reference, HumanPopulation::Mixed],
            TrainHumans::Reference => vec![HumanPopulation::Reference],
            TrainHumans::Mixed => vec![HumanPopulation::Mixed],
        }
    }
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// The scenario to train on, or all three.
    #[arg(long, value_enum, default_value = "all")]
    pub scenario: ScenarioArg,
    /// Episodes per scenario, spread in turn over its human counts, the populations and the
    /// three styles (so every style gets a third).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Seed of the training episodes (keep evaluation seeds apart from it).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The memory file (created, or resumed where an earlier run stopped).
    #[arg(long)]
    pub memory: PathBuf,
    /// The Reasoner decides every this many 0.1 s steps; the AV holds its action in between.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..))]
    pub reason_every_steps: u32,
    /// Only these human counts (comma-separated; default: every count each scenario supports:
    /// 1 and 3 at the intersection, 1 to 3 at the roundabout and the merge).
    #[arg(long, value_delimiter = ',')]
    pub hvs: Option<Vec<usize>>,
    /// The human populations met: both (default), reference or mixed.
    #[arg(long, value_enum, default_value = "both")]
    pub humans: TrainHumans,
    /// The humans' phrasings from this corpus TSV (`default`: the shipped one) instead of each
    /// population's own (the reference's sentences, the shipped corpus for mixed humans).
    #[arg(long)]
    pub phrases: Option<String>,
    /// Which split's phrasings the humans speak (default: train).
    #[arg(long)]
    pub phrases_split: Option<CorpusSplit>,
    /// Skip reflection (replaying the decisions of episodes that went wrong).
    #[arg(long)]
    pub no_reflection: bool,
    /// Decisions replayed per episode that went wrong, the latest first.
    #[arg(long, default_value_t = ReflectionSettings::default().max_decisions)]
    pub reflect_decisions: usize,
    /// Who writes the eHMI text stored in the experiences: `rule` (the action's fixed
    /// sentence, no language-model call in deployment mode) or `model`.
    #[arg(long, default_value = "rule")]
    pub ehmi: ipc_schema::EhmiSource,
    /// Episodes run in parallel on this many workers, each with its own Reasoner (default: one
    /// per core). The memory is the same whatever the count.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub workers: Option<u64>,
    /// Let the Reasoner's actions stand as they are, without the kinematic envelope that
    /// otherwise checks each of them in training (world_model/src/guard.rs).
    #[arg(long)]
    pub no_envelope: bool,
    /// Rounds after the first in which the Actor drives from the memory built so far and the
    /// Reasoner labels what it meets (0: the Reasoner drives every episode).
    #[arg(long, default_value_t = 2)]
    pub actor_rounds: u32,
    /// What the Actor does where layer 1 of its retrieval is empty, in the rounds it drives
    /// (train it as it will be evaluated: the states it reaches depend on it).
    #[arg(long, default_value_t = ipc_schema::EmptyLayerRule::default())]
    pub empty_layer: ipc_schema::EmptyLayerRule,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub reasoner: ReasonerArgs,
}

impl TrainArgs {
    fn options(&self) -> Result<TrainOptions> {
        let mut worlds = Vec::new();
        for humans in self.humans.populations() {
            let speech = HumanArgs {
                humans,
                phrases: self.phrases.clone(),
                phrases_split: self.phrases_split,
            };
            let world = sim::WorldConfig {
                phrase_book: speech.book(CorpusSplit::Train)?,
                humans,
                ..sim::WorldConfig::default()
            };
            worlds.push((humans, world));
        }
        Ok(TrainOptions {
            reason_every_steps: self.reason_every_steps,
            worlds,
            hv_counts: self.hvs.clone(),
            envelope: (!self.no_envelope).then(actor::GuardConfig::default),
            actor_rounds: self.actor_rounds,
            reflection: ReflectionSettings {
                enabled: !self.no_reflection,
                max_decisions: self.reflect_decisions,
            },
            retrieval: memory_index::RetrievalConfig {
                empty_rule: self.empty_layer,
                ..memory_index::RetrievalConfig::default()
            },
            ..TrainOptions::new(self.scenario.kinds(), self.episodes, self.seed)
        })
    }
}

/// One line about the episode just merged and the run so far.
fn progress_line(p: &TrainProgress) -> String {
    let t = &p.totals;
    let done = (p.episodes_done - p.resumed_from).max(1) as f64;
    format!(
        "{} {}hv {} {} ep {}: {:?}; run: success {:.1} %, {} records kept, {} skipped, {} decisions reflected ({} corrected, {} removed)",
        p.scenario,
        p.kind.hv_count,
        p.humans,
        p.kind.style.map_or("drawn", |s| s.as_str()),
        p.episode,
        p.outcome,
        100.0 * t.outcomes[0] as f64 / done,
        t.kept,
        t.skipped,
        t.reflected,
        t.corrected,
        t.removed
    )
}

/// What a finished run did.
fn summary(
    memory: &std::path::Path,
    totals: &evaluation::TrainTotals,
    elapsed_s: f64,
    workers: usize,
) -> String {
    let episodes: u64 = totals.outcomes.iter().sum();
    let [success, collision, deadlock, timeout] = totals.outcomes;
    format!(
        "trained {}: {episodes} episodes in {elapsed_s:.0} s on {workers} workers ({:.2} episodes/s); \
         outcomes {success} success / {collision} collision / {deadlock} deadlock / {timeout} timeout, \
         {} with a dangerous interaction; {} records kept ({:.1} per episode), {} skipped; \
         {} decisions reflected by {} replays, {} corrected, {} left out (every action collided), \
         {} contradicted records removed",
        memory.display(),
        episodes as f64 / elapsed_s.max(1e-9),
        totals.dangerous_episodes,
        totals.kept,
        totals.kept as f64 / episodes.max(1) as f64,
        totals.skipped,
        totals.reflected,
        totals.replays,
        totals.corrected,
        totals.unsalvageable,
        totals.removed,
    )
}

/// One worker per core (or as asked), each with its Reasoner, and a second one for the Actor
/// when the Actor drives in later rounds.
fn load_workers(
    spec: &reasoner::loader::ReasonerSpec,
    count: Option<u64>,
    actor_drives: bool,
) -> Result<Vec<TrainWorker>> {
    let actor_spec = reasoner::loader::ReasonerSpec {
        mode: reasoner::ReasonerMode::Deployment,
        ..spec.clone()
    };
    let count = count.map_or_else(rayon::current_num_threads, |w| w as usize);
    (0..count)
        .into_par_iter()
        .map(|_| -> Result<TrainWorker> {
            let reasoner = reasoner::loader::load_reasoner(spec)?;
            Ok(if actor_drives {
                TrainWorker::with_actor(reasoner, reasoner::loader::load_reasoner(&actor_spec)?)
            } else {
                TrainWorker::new(reasoner)
            })
        })
        .collect()
}

pub fn run(args: TrainArgs) -> Result<()> {
    let options = args.options()?;
    crate::prepare_output(&args.memory)?;
    // Refused now rather than after loading the models if another trainer holds this memory
    // (`train` itself holds the lock for the whole run).
    drop(evaluation::TrainLock::acquire(&args.memory)?);
    let spec = reasoner::loader::ReasonerSpec {
        ehmi: args.ehmi,
        ..args.reasoner.spec()
    };
    let mut workers = load_workers(&spec, args.workers, options.actor_rounds > 0)?;
    let Some(dim) = workers
        .first()
        .and_then(|w| w.reasoner.understanding())
        .map(|u| u.embedder.dim())
    else {
        bail!("training needs the embedder (run `actor-reasoner models fetch`)");
    };
    let mut store = MemoryStore::open_or_create(&args.memory, dim)
        .with_context(|| format!("opening the memory {}", args.memory.display()))?;
    let total = options.episodes * options.scenarios.len() as u64;
    let progress = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    progress.set_style(
        ProgressStyle::with_template("{spinner} [{bar:30}] {pos}/{len} episodes (eta {eta}) {msg}")
            .map_err(|e| anyhow::anyhow!("progress template: {e}"))?
            .progress_chars("=> "),
    );
    let started = Instant::now();
    let mut first = true;
    let mut last_log = Instant::now();
    let totals = train(&mut store, &mut workers, &options, |p| {
        if first {
            progress.set_position(p.resumed_from);
            progress.reset_eta();
            if p.resumed_from > 0 {
                progress.println(format!(
                    "resumed: {} episodes were already done",
                    p.resumed_from
                ));
            }
            first = false;
        }
        progress.set_position(p.episodes_done);
        let line = progress_line(p);
        // Under systemd or nohup there is no bar to look at: a log line every 10 s.
        if !args.quiet
            && !std::io::IsTerminal::is_terminal(&std::io::stderr())
            && (last_log.elapsed().as_secs() >= 10 || p.episodes_done == p.episodes_total)
        {
            tracing::info!("{}/{} episodes; {line}", p.episodes_done, p.episodes_total);
            last_log = Instant::now();
        }
        progress.set_message(line);
    })?;
    progress.finish_and_clear();
    println!(
        "{}",
        summary(
            &args.memory,
            &totals,
            started.elapsed().as_secs_f64(),
            workers.len()
        )
    );
    println!("the memory now holds {} records", store.count()?);
    Ok(())
}
