//! `actor-reasoner launch`, `demo` and `profile`: the flags; the work is the `launcher`
//! crate's. The services run as this executable's `service NAME`, so they are of one build.

use anyhow::{Context, Result};
use clap::Args;
use std::io::IsTerminal;
use std::path::PathBuf;

/// Where the launcher finds the services: this very executable.
fn this_executable() -> Result<PathBuf> {
    std::env::current_exe().context("locating this executable")
}

#[derive(Args, Debug, Clone)]
pub struct LaunchArgs {
    /// The stack's TOML configuration (default: every key's default; see deploy/config/).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Also run the simulator (`ar-world`); the launch ends when its episodes are done.
    #[arg(long)]
    pub world: bool,
    /// Directory for the services' logs.
    #[arg(long, default_value = "out/launch")]
    pub logs: PathBuf,
    /// Restarts allowed per service before the launch gives up on it.
    #[arg(long, default_value_t = 3)]
    pub max_restarts: u32,
}

pub fn launch(args: LaunchArgs) -> Result<()> {
    let options = launcher::supervisor::LaunchOptions {
        config: args.config,
        world: args.world,
        logs: args.logs,
        max_restarts: args.max_restarts,
        redraw: std::io::stdout().is_terminal(),
    };
    Ok(launcher::supervisor::launch(
        &options,
        &this_executable()?,
        &mut std::io::stdout(),
    )?)
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Episodes the simulator plays through the stack.
    #[arg(long, default_value_t = 3)]
    pub episodes: u64,
    /// Seed of the episodes (the memory's training episodes are drawn from seed + 1000).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Human drivers per episode, 1 to 3 (see `eval --hvs`).
    #[arg(long, default_value_t = 1)]
    pub hvs: usize,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// The simulated humans: `reference` (the reference's) or `mixed` (drawn per human; see
    /// docs/SIMULATION.md).
    #[arg(long, default_value_t = ipc_schema::HumanPopulation::default())]
    pub humans: ipc_schema::HumanPopulation,
    /// The memory the Actor retrieves from; when missing, the shipped memory is copied there
    /// (or one is trained, with --train-episodes).
    #[arg(long, default_value = launcher::demo::DEFAULT_MEMORY)]
    pub memory: PathBuf,
    /// Train a missing memory instead: the Reasoner drives this many intersection episodes
    /// (0: use the shipped memory).
    #[arg(long, default_value_t = 0)]
    pub train_episodes: u64,
    /// Where the run's config, logs and summary go.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Run perception, Actor and actuation at SCHED_FIFO priorities (needs CAP_SYS_NICE).
    #[arg(long)]
    pub realtime: bool,
    /// Play a scripted encounter (a TOML file, e.g. data/encounters/field-case.toml) in every
    /// episode instead of drawn ones: its scenario and humans replace --hvs.
    #[arg(long)]
    pub encounter: Option<PathBuf>,
}

pub fn demo(args: DemoArgs) -> Result<()> {
    let plan = launcher::demo::RunPlan {
        out: args.out,
        memory: args.memory,
        episodes: args.episodes,
        seed: args.seed,
        hvs: args.hvs,
        speed: args.speed,
        humans: args.humans,
        train_episodes: args.train_episodes,
        realtime: args.realtime,
        encounter: args.encounter,
    };
    Ok(launcher::demo::run(
        &plan,
        &this_executable()?,
        &mut std::io::stdout(),
    )?)
}

#[derive(Args, Debug)]
pub struct SoakArgs {
    /// How long the stack runs.
    #[arg(long, default_value_t = 60)]
    pub minutes: u64,
    /// Growth is measured from the first sample after this.
    #[arg(long, default_value_t = 5)]
    pub warm_up_minutes: u64,
    /// Seconds between memory samples.
    #[arg(long, default_value_t = 60)]
    pub sample_every_s: u64,
    /// Human drivers per episode, 1 to 3.
    #[arg(long, default_value_t = 1)]
    pub hvs: usize,
    /// Seed of the simulated episodes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The memory the Actor retrieves from (see `demo --memory`).
    #[arg(long, default_value = launcher::demo::DEFAULT_MEMORY)]
    pub memory: PathBuf,
    /// Where the run's config, logs and samples (soak.csv) go.
    #[arg(long, default_value = "out/soak")]
    pub out: PathBuf,
}

pub fn soak(args: SoakArgs) -> Result<()> {
    anyhow::ensure!(args.minutes > 0, "--minutes must be at least 1");
    anyhow::ensure!(
        args.sample_every_s > 0,
        "--sample-every-s must be at least 1"
    );
    let plan = launcher::soak::SoakPlan {
        csv: args.out.join("soak.csv"),
        run: launcher::demo::RunPlan {
            out: args.out,
            memory: args.memory,
            // Far more than the soak lasts: the simulator must not end first.
            episodes: 1_000_000,
            seed: args.seed,
            hvs: args.hvs,
            speed: 1.0,
            humans: ipc_schema::HumanPopulation::default(),
            train_episodes: 0,
            realtime: false,
            encounter: None,
        },
        minutes: args.minutes,
        warm_up_minutes: args.warm_up_minutes,
        sample_every: std::time::Duration::from_secs(args.sample_every_s),
    };
    Ok(launcher::soak::run(
        &plan,
        &this_executable()?,
        &mut std::io::stdout(),
    )?)
}

#[derive(Args, Debug)]
pub struct ProfileArgs {
    /// The stack's TOML configuration (the running stack's; ignored with --launch).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Start the stack and the simulator first, profile the whole simulated run, stop them.
    #[arg(long)]
    pub launch: bool,
    /// With --launch: simulated episodes.
    #[arg(long, default_value_t = 3)]
    pub episodes: u64,
    /// Without --launch: how long to listen.
    #[arg(long, default_value_t = 30.0)]
    pub seconds: f64,
    /// Latency plot (SVG).
    #[arg(long, default_value = "out/profile/latency.svg")]
    pub plot: PathBuf,
    /// With --launch: perception, Actor and actuation at SCHED_FIFO priorities.
    #[arg(long)]
    pub realtime: bool,
    /// Profile a recording (`record`, best with `--local`) instead of a running stack.
    #[arg(long, conflicts_with = "launch")]
    pub recording: Option<PathBuf>,
    /// With --launch: where the run's config and logs go.
    #[arg(long, default_value = "out/profile")]
    pub out: PathBuf,
}

pub fn profile(args: ProfileArgs) -> Result<()> {
    let options = launcher::profile::ProfileOptions {
        config: args.config,
        launch: args.launch,
        episodes: args.episodes,
        seconds: args.seconds,
        plot: args.plot,
        realtime: args.realtime,
        recording: args.recording,
        out: args.out,
    };
    Ok(launcher::profile::run(
        &options,
        &this_executable()?,
        &mut std::io::stdout(),
    )?)
}
