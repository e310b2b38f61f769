//! `actor-reasoner ppo train|eval`: the learned baseline, trained on the simulator and
//! evaluated on seeds it never saw.

use crate::ScenarioArg;
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use ipc_schema::HumanPopulation;
use ppo::{PpoSettings, TRAINING_SEEDS_BELOW};
use sim::learned::ActorCritic;
use sim::{EpisodeKind, EpisodeRecord, Summary, WorldConfig};
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum PpoCommand {
    /// Train the actor-critic with PPO on every scenario, human count and both populations.
    Train(TrainArgs),
    /// Evaluate a trained policy file (the shipped one by default) on held-out seeds.
    Eval(EvalArgs),
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Where the policy, its learning curve (CSV and SVG) and its settings go.
    #[arg(long, default_value = "out/ppo")]
    pub out: PathBuf,
    /// PPO iterations (each: sample episodes, then 4 epochs of updates).
    #[arg(long, default_value_t = PpoSettings::default().iterations)]
    pub iterations: usize,
    /// Episodes sampled per iteration, in equal shares of scenario, human count and population.
    #[arg(long, default_value_t = PpoSettings::default().episodes_per_iteration)]
    pub episodes_per_iteration: usize,
    /// Adam's learning rate.
    #[arg(long, default_value_t = PpoSettings::default().learning_rate)]
    pub learning_rate: f64,
    /// Units in each of the two hidden layers of the actor and of the critic.
    #[arg(long, default_value_t = PpoSettings::default().hidden)]
    pub hidden: usize,
    /// Run seed of the training episodes (below 100; evaluation uses the others).
    #[arg(long, default_value_t = PpoSettings::default().seed)]
    pub seed: u64,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A policy written by `ppo train` (default: the one shipped in this build).
    #[arg(long)]
    pub policy_file: Option<PathBuf>,
    /// Which scenario to evaluate in.
    #[arg(long, value_enum, default_value_t = ScenarioArg::All)]
    pub scenario: ScenarioArg,
    /// Human drivers per episode (1 to 3).
    #[arg(long, default_value_t = 1)]
    pub hvs: usize,
    /// The human population: reference or mixed (docs/SIMULATION.md).
    #[arg(long, default_value_t = HumanPopulation::default())]
    pub humans: HumanPopulation,
    /// Episodes per scenario.
    #[arg(long, default_value_t = 1000)]
    pub episodes: u64,
    /// Run seed (100 or more: seeds below are the training seeds).
    #[arg(long, default_value_t = 9001)]
    pub seed: u64,
}

pub fn run(what: PpoCommand) -> Result<()> {
    match what {
        PpoCommand::Train(args) => train(args),
        PpoCommand::Eval(args) => eval(args),
    }
}

fn train(args: TrainArgs) -> Result<()> {
    let settings = PpoSettings {
        iterations: args.iterations,
        episodes_per_iteration: args.episodes_per_iteration,
        learning_rate: args.learning_rate,
        hidden: args.hidden,
        seed: args.seed,
        ..PpoSettings::default()
    };
    settings.check()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let bar = ProgressBar::new(settings.iterations as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} iterations {msg}")
            .context("progress style")?,
    );
    let started = std::time::Instant::now();
    let trained = ppo::train(&settings, &mut |r| {
        bar.set_message(format!(
            "success {:.0}% collision {:.0}% return {:.2}",
            100.0 * r.success_rate,
            100.0 * r.collision_rate,
            r.mean_return
        ));
        bar.inc(1);
    })?;
    bar.finish();
    let policy_path = args.out.join("ppo.safetensors");
    trained.policy.save(&policy_path)?;
    ppo::curve::write_csv(&trained.curve, &args.out.join("learning-curve.csv"))
        .context("writing the learning curve")?;
    ppo::curve::plot_svg(&trained.curve, &args.out.join("learning-curve.svg"))
        .map_err(|e| anyhow::anyhow!("plotting the learning curve: {e}"))?;
    let about = serde_json::json!({
        "settings": settings,
        "wall_s": started.elapsed().as_secs_f64(),
        "threads": rayon::current_num_threads(),
        "transitions": trained.curve.iter().map(|r| r.transitions).sum::<usize>(),
    });
    std::fs::write(
        args.out.join("ppo.json"),
        serde_json::to_string_pretty(&about)?,
    )?;
    println!(
        "trained in {:.0} s: {} (learning curve: {})",
        started.elapsed().as_secs_f64(),
        policy_path.display(),
        args.out.join("learning-curve.svg").display()
    );
    Ok(())
}

fn eval(args: EvalArgs) -> Result<()> {
    if args.seed < TRAINING_SEEDS_BELOW {
        bail!(
            "--seed {}: seeds below {TRAINING_SEEDS_BELOW} are the policy's training seeds; evaluate on others",
            args.seed
        );
    }
    let policy = match &args.policy_file {
        Some(path) => ActorCritic::load(path)?,
        None => ActorCritic::shipped()?,
    };
    let config = WorldConfig {
        humans: args.humans,
        ..WorldConfig::default()
    };
    let mut summaries: Vec<Summary> = Vec::new();
    for scenario in args.scenario.kinds() {
        let kind = EpisodeKind {
            scenario,
            hv_count: args.hvs,
            style: None,
        };
        let records: Vec<EpisodeRecord> =
            ppo::evaluate(&policy, kind, &config, args.seed, args.episodes)?;
        let refs: Vec<&EpisodeRecord> = records.iter().collect();
        summaries.extend(Summary::of(&refs));
    }
    print!("{}", evaluation::tables::summary_table(&summaries));
    Ok(())
}
