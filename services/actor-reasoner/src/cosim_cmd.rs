//! `actor-reasoner cosim`: SUMO drives the humans, our policies drive the AV.

use crate::eval::{AgentArgs, EvalPolicy};
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use cosim::{CosimEpisode, CosimPlan, SumoInstall};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use sim::{Policy, Summary, WorldConfig};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The SUMO scenarios the repository ships (data/sumo).
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum ShippedScenario {
    /// Four-arm intersection, the AV on the main road of a priority junction.
    IntersectionPriority,
    /// The same intersection as right before left (the AV comes from the human's right).
    IntersectionRbl,
    /// Single-lane roundabout, the AV on the ring.
    Roundabout,
    /// Motorway-style on-ramp, the AV on the main road.
    Merge,
    /// All four.
    All,
}

impl ShippedScenario {
    fn configs(self) -> Vec<&'static str> {
        match self {
            ShippedScenario::IntersectionPriority => {
                vec!["intersection/intersection-priority.sumocfg"]
            }
            ShippedScenario::IntersectionRbl => vec!["intersection/intersection-rbl.sumocfg"],
            ShippedScenario::Roundabout => vec!["roundabout/roundabout.sumocfg"],
            ShippedScenario::Merge => vec!["merge/merge.sumocfg"],
            ShippedScenario::All => [
                ShippedScenario::IntersectionPriority,
                ShippedScenario::IntersectionRbl,
                ShippedScenario::Roundabout,
                ShippedScenario::Merge,
            ]
            .iter()
            .flat_map(|s| s.configs())
            .collect(),
        }
    }
}

/// Which of the paper's scenarios a network plays.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum KindArg {
    Intersection,
    Roundabout,
    Merge,
}

#[derive(Args, Debug)]
pub struct CosimArgs {
    /// A SUMO configuration (.sumocfg) with unsignalised junctions and the AV in its route
    /// files; its network is built with netconvert from a `.netccfg` beside it when missing.
    #[arg(long, conflicts_with = "shipped", required_unless_present = "shipped")]
    pub sumo_config: Option<PathBuf>,
    /// One of the shipped SUMO scenarios (data/sumo of the working directory, else of the
    /// source tree the binary was built from), or all of them, instead of --sumo-config.
    #[arg(long, value_enum)]
    pub shipped: Option<ShippedScenario>,
    /// The id of the SUMO vehicle our policy drives.
    #[arg(long, default_value = "AV")]
    pub av: String,
    /// Which of the paper's scenarios the AV's route plays (the Actor's memory block); by
    /// default read from the network: a roundabout when the route drives on one, a merge
    /// when it passes a junction where two roads become one, else an intersection.
    #[arg(long, value_enum)]
    pub kind: Option<KindArg>,
    /// One or more policies, comma separated: baselines, and the Actor-Reasoner with its
    /// ablations and the Reasoner-only driver.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "idm")]
    pub policy: Vec<EvalPolicy>,
    #[command(flatten)]
    pub agent: AgentArgs,
    /// Episodes per scenario and policy.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Seed of the episodes (SUMO's --seed per episode comes from it): episode i of seed S is
    /// the same for every policy.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Every vehicle's departure is delayed by a random time up to this many seconds (SUMO's
    /// --random-depart-offset), so that the AV meets the humans at every phase.
    #[arg(long, default_value_t = 6.0)]
    pub depart_offset_s: f64,
    /// Episode length in seconds from the AV's departure.
    #[arg(long, default_value_t = 40.0)]
    pub max_s: f64,
    /// Stop each episode once it is decided and its encounters' PETs are known up to the
    /// simulator's horizon, instead of driving on until every encounter has its PET.
    #[arg(long)]
    pub fast: bool,
    /// Write one JSON line per episode here (our record, SSM's conflicts, the PET pairs).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the routes the episodes' vehicles drove as a map file here, for the deployed
    /// stack against SUMO (`[map] routes_file` beside `[world] sumo_config`); one
    /// configuration only.
    #[arg(long)]
    pub write_map: Option<PathBuf>,
    /// Where SUMO's per-episode logs and SSM output go (default: a directory under the
    /// system's temporary directory).
    #[arg(long)]
    pub work_dir: Option<PathBuf>,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The shipped SUMO scenarios: `data/sumo` of the working directory (the repository root, as
/// the README runs commands), else of the source tree this binary was built from.
fn data_dir() -> PathBuf {
    let here = PathBuf::from("data/sumo");
    if here.join("humans.rou.xml").exists() {
        return here;
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/sumo")
}

/// One policy ready to drive, per worker.
fn policies_for(
    policy: EvalPolicy,
    setup: &mut Option<evaluation::agent_runs::AgentSetup>,
    workers: usize,
) -> Result<Vec<Box<dyn Policy + '_>>> {
    if let Some(kind) = policy.baseline() {
        return (0..workers)
            .map(|_| kind.build().map_err(|e| anyhow::anyhow!("{e}")))
            .collect();
    }
    let variant = policy
        .variant()
        .context("a policy that is neither a baseline nor an Actor-Reasoner variant")?;
    let setup = setup
        .as_mut()
        .context("the Actor-Reasoner was not loaded")?;
    Ok(setup
        .policies(variant)?
        .into_iter()
        .map(|p| Box::new(p) as Box<dyn Policy>)
        .collect())
}

#[derive(serde::Serialize)]
struct EpisodeLine<'a> {
    sumo_config: &'a str,
    record: &'a sim::EpisodeRecord,
    humans: &'a [String],
    pets: &'a [cosim::PetPair],
    ssm: Vec<(String, String, Option<f64>, Option<f64>)>,
    sumo_steps: u64,
    wall_s: f64,
}

/// The configurations a run plays, checked before any SUMO starts.
fn configs_of(args: &CosimArgs) -> Result<Vec<PathBuf>> {
    let configs: Vec<PathBuf> = match (&args.sumo_config, args.shipped) {
        (Some(path), _) => vec![path.clone()],
        (None, Some(shipped)) => shipped
            .configs()
            .iter()
            .map(|c| data_dir().join(c))
            .collect(),
        (None, None) => bail!("give --sumo-config FILE.sumocfg or --shipped NAME"),
    };
    if args.write_map.is_some() && configs.len() != 1 {
        bail!(
            "--write-map needs one SUMO configuration, not {}",
            configs.len()
        );
    }
    for config in &configs {
        if !config.exists() {
            bail!("{}: no such SUMO configuration", config.display());
        }
    }
    if !(args.max_s > 0.0 && args.depart_offset_s >= 0.0) {
        bail!("--max-s must be positive and --depart-offset-s at least 0");
    }
    Ok(configs)
}

fn plan_for(args: &CosimArgs, config: &Path, work_dir: PathBuf) -> CosimPlan {
    let world = WorldConfig::default();
    CosimPlan {
        sumo_config: config.to_path_buf(),
        av_id: args.av.clone(),
        kind: args.kind.map(|k| match k {
            KindArg::Intersection => ipc_schema::ScenarioKind::Intersection,
            KindArg::Roundabout => ipc_schema::ScenarioKind::Roundabout,
            KindArg::Merge => ipc_schema::ScenarioKind::Merge,
        }),
        seed: args.seed,
        depart_offset_s: args.depart_offset_s,
        world: WorldConfig {
            max_steps: (args.max_s / world.dt_s).round() as u32,
            ..world
        },
        work_dir,
        av_wait_s: 60.0,
        every_pet: !args.fast,
    }
}

/// What one configuration's episodes add up to.
#[derive(Default)]
struct Tally {
    summaries: Vec<Summary>,
    pets_within: usize,
    pets: usize,
    sumo_steps: u64,
    wall_s: f64,
}

impl Tally {
    fn add(&mut self, e: &CosimEpisode) {
        self.pets_within += e
            .pets
            .iter()
            .filter(|p| (p.ours_s - p.sumo_s).abs() <= 0.2)
            .count();
        self.pets += e.pets.len();
        self.sumo_steps += e.sumo_steps;
        self.wall_s += e.wall.as_secs_f64();
    }

    fn print(&self, name: &str, config: &Path) {
        println!("\n{} ({})", name, config.display());
        print!("{}", evaluation::tables::summary_table(&self.summaries));
        if let Some(paired) = evaluation::tables::paired_table(&self.summaries) {
            print!("{paired}");
        }
        println!(
            "PET against SUMO's SSM device: {} of {} encounters within 0.2 s; {:.0} SUMO steps/s per episode",
            self.pets_within,
            self.pets,
            self.sumo_steps as f64 / self.wall_s.max(1e-9)
        );
    }
}

/// The routes the episodes' vehicles drove, merged by name, for `--write-map`.
#[derive(Default)]
struct MapRoutes {
    kind: Option<ipc_schema::ScenarioKind>,
    routes: std::collections::BTreeMap<String, world_model::scenario::Route>,
}

impl MapRoutes {
    fn add(&mut self, e: &CosimEpisode) {
        self.kind = Some(e.record.scenario);
        for route in &e.scenario.routes {
            self.routes
                .entry(route.name.clone())
                .or_insert_with(|| route.clone());
        }
    }

    fn write(self, path: &Path) -> Result<()> {
        let Some(kind) = self.kind else {
            bail!("no episode ran: no routes for {}", path.display());
        };
        let count = self.routes.len();
        let routes: Vec<_> = self.routes.into_values().collect();
        let scenario = world_model::scenario::Scenario::from_routes(kind, routes);
        world_model::map_file::MapFile::of(&scenario)
            .save(path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        println!("map of {count} route(s), a {kind}: {}", path.display());
        Ok(())
    }
}

pub fn run(args: CosimArgs) -> Result<()> {
    let install = SumoInstall::locate()?;
    let configs = configs_of(&args)?;
    let variants: Vec<evaluation::Variant> =
        args.policy.iter().filter_map(|p| p.variant()).collect();
    let mut setup = if variants.is_empty() {
        None
    } else {
        let options = args.agent.options(ipc_schema::HumanPopulation::Reference);
        Some(evaluation::agent_runs::AgentSetup::load(
            &options, &variants, 1,
        )?)
    };
    let workers = args
        .agent
        .workers
        .unwrap_or_else(rayon::current_num_threads)
        .max(1);
    let work_root = args.work_dir.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("actor-reasoner-cosim-{}", std::process::id()))
    });
    let mut out = args
        .out
        .as_deref()
        .map(|p| {
            std::fs::File::create(p)
                .map(std::io::BufWriter::new)
                .with_context(|| format!("cannot create {}", p.display()))
        })
        .transpose()?;
    let progress = progress_bar(
        args.quiet,
        args.episodes * (configs.len() * args.policy.len()) as u64,
    )?;
    println!(
        "SUMO {} at {}; {} episode(s) per scenario and policy, seed {}",
        install.version(),
        install.home().display(),
        args.episodes,
        args.seed
    );
    let mut map = MapRoutes::default();
    for config in &configs {
        let name = config
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        let plan = plan_for(&args, config, work_root.join(&name));
        let mut tally = Tally::default();
        for policy in &args.policy {
            progress.set_message(format!("{name}/{policy:?}"));
            let mut drivers = policies_for(*policy, &mut setup, workers)?;
            let episodes = run_group(&install, &plan, args.episodes, &mut drivers, &progress)?;
            drop(drivers);
            for e in &episodes {
                tally.add(e);
                map.add(e);
                if let Some(out) = out.as_mut() {
                    write_line(out, config, e)?;
                }
            }
            let records: Vec<&sim::EpisodeRecord> = episodes.iter().map(|e| &e.record).collect();
            tally.summaries.extend(Summary::of(&records));
        }
        progress.suspend(|| tally.print(&name, config));
    }
    progress.finish_and_clear();
    if let Some(out) = out.as_mut() {
        out.flush()?;
    }
    if let Some(path) = &args.write_map {
        map.write(path)?;
    }
    Ok(())
}

fn progress_bar(quiet: bool, total: u64) -> Result<ProgressBar> {
    let progress = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    progress.set_style(
        ProgressStyle::with_template(
            "{spinner} {msg:<32} [{bar:40}] {pos}/{len} episodes ({per_sec}, eta {eta})",
        )
        .map_err(|e| anyhow::anyhow!("progress template: {e}"))?
        .progress_chars("=> "),
    );
    Ok(progress)
}

/// The episodes of one scenario under one policy, spread over the drivers (one SUMO process
/// each at a time), in episode order.
fn run_group(
    install: &SumoInstall,
    plan: &CosimPlan,
    episodes: u64,
    drivers: &mut [Box<dyn Policy + '_>],
    progress: &ProgressBar,
) -> Result<Vec<CosimEpisode>> {
    let workers = drivers.len() as u64;
    let runs: Vec<Vec<(u64, CosimEpisode)>> = drivers
        .par_iter_mut()
        .enumerate()
        .map(|(w, driver)| {
            (w as u64..episodes)
                .step_by(workers as usize)
                .map(|episode| {
                    let run = cosim::run_episode(install, plan, episode, driver.as_mut())
                        .with_context(|| {
                            format!("{} episode {episode}", plan.sumo_config.display())
                        });
                    progress.inc(1);
                    run.map(|r| (episode, r))
                })
                .collect::<Result<Vec<_>>>()
        })
        .collect::<Result<_>>()?;
    let mut all: Vec<(u64, CosimEpisode)> = runs.into_iter().flatten().collect();
    all.sort_by_key(|(episode, _)| *episode);
    Ok(all.into_iter().map(|(_, e)| e).collect())
}

fn write_line(out: &mut impl Write, config: &Path, e: &CosimEpisode) -> Result<()> {
    let line = EpisodeLine {
        sumo_config: &config.display().to_string(),
        record: &e.record,
        humans: &e.humans,
        pets: &e.pets,
        ssm: e
            .ssm
            .iter()
            .map(|c| (c.ego.clone(), c.foe.clone(), c.pet_s, c.min_ttc_s))
            .collect(),
        sumo_steps: e.sumo_steps,
        wall_s: e.wall.as_secs_f64(),
    };
    serde_json::to_writer(&mut *out, &line)?;
    writeln!(out)?;
    Ok(())
}
