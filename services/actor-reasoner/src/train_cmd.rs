//! `actor-reasoner train`: the Reasoner drives against simulated humans and its kept decisions
//! become the Actor's memory (the paper's Algorithm 1). Resumable.

use crate::ScenarioArg;
use crate::reason_cmd::ReasonerArgs;
use anyhow::{Context, Result, bail};
use clap::Args;
use evaluation::{TrainOptions, train};
use indicatif::{ProgressBar, ProgressStyle};
use memory_index::{InsertionPolicy, MemoryStore, RetrievalConfig};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// The scenario to train on, or all three.
    #[arg(long, value_enum, default_value = "all")]
    pub scenario: ScenarioArg,
    /// Episodes per scenario.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Seed of the training episodes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The memory file (created, or resumed where an earlier run stopped).
    #[arg(long)]
    pub memory: PathBuf,
    /// The Reasoner decides every this many 0.1 s steps; the AV holds its action in between.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..))]
    pub reason_every_steps: u32,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub reasoner: ReasonerArgs,
    #[command(flatten)]
    pub humans: crate::intent_cmd::HumanArgs,
}

pub fn run(mut args: TrainArgs) -> Result<()> {
    // Training asks the model for its reasoning and scores every field.
    args.reasoner.mode = reasoner::ReasonerMode::Training;
    let phrase_book = args.humans.book(ipc_schema::CorpusSplit::Train)?;
    crate::prepare_output(&args.memory)?;
    // Refused now rather than after loading the models if another trainer holds this memory
    // (`train` itself holds the lock for the whole run).
    drop(evaluation::TrainLock::acquire(&args.memory)?);
    let spec = reasoner::loader::ReasonerSpec {
        humans: args.humans.humans,
        ..args.reasoner.spec()
    };
    let mut reasoner = reasoner::loader::load_reasoner(&spec)?;
    let Some(dim) = reasoner.understanding().map(|u| u.embedder.dim()) else {
        bail!("training needs the embedder (run `actor-reasoner models fetch`)");
    };
    let mut store = MemoryStore::open_or_create(&args.memory, dim)
        .with_context(|| format!("opening the memory {}", args.memory.display()))?;
    let options = TrainOptions {
        scenarios: args.scenario.kinds(),
        episodes: args.episodes,
        seed: args.seed,
        reason_every_steps: args.reason_every_steps,
        insertion: InsertionPolicy::default(),
        world: sim::WorldConfig {
            phrase_book,
            humans: args.humans.humans,
            ..sim::WorldConfig::default()
        },
        retrieval: RetrievalConfig::default(),
    };
    let total = options.episodes * options.scenarios.len() as u64;
    let progress = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    progress.set_style(
        ProgressStyle::with_template("{spinner} {msg} [{bar:30}] {pos}/{len} episodes (eta {eta})")
            .map_err(|e| anyhow::anyhow!("progress template: {e}"))?
            .progress_chars("=> "),
    );
    let mut first = true;
    let kept = train(&mut store, &mut reasoner, &options, |p| {
        if first {
            progress.set_position(p.episodes_done - 1);
            if p.resumed_from > 0 {
                progress.println(format!(
                    "resumed: {} episodes were already done",
                    p.resumed_from
                ));
            }
            first = false;
        }
        let mean_ms = if p.last.reasoner_ns.is_empty() {
            0.0
        } else {
            p.last.reasoner_ns.iter().sum::<u64>() as f64 / p.last.reasoner_ns.len() as f64 / 1e6
        };
        progress.set_position(p.episodes_done);
        let line = format!(
            "{} ep {}: kept {} skipped {} (this episode: {} decisions, Reasoner {:.0} ms mean)",
            p.scenario, p.episode, p.kept, p.skipped, p.last.decisions, mean_ms
        );
        // Under systemd or nohup there is no bar to look at: one log line per episode.
        if !args.quiet && !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            tracing::info!("{}/{} episodes; {line}", p.episodes_done, p.episodes_total);
        }
        progress.set_message(line);
    })?;
    progress.finish_and_clear();
    println!(
        "trained {}: {kept} records kept in this run; the memory now holds {} records",
        args.memory.display(),
        store.count()?
    );
    Ok(())
}
