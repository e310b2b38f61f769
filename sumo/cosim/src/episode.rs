//! One co-simulated episode: SUMO from its configuration, seeded; the AV named by the plan
//! under our policy from its departure until our metrics call the episode decided.

use crate::CosimError;
use crate::files::{NetworkFacts, SsmConflict, read_ssm};
use crate::session::{Session, Tracked};
use crate::sumo::{SumoInstall, SumoProcess};
use ipc_schema::{DrivingStyle, ScenarioKind};
use sim::metrics::{EpisodeMonitor, EpisodeRecord};
use sim::world::{EpisodeSpec, VehicleSpec};
use sim::{AvCommand, Policy, World, WorldConfig};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// SUMO time run after an episode is decided, before SSM's log is read.
const SSM_TAIL_S: f64 = 1.0;

/// What a co-simulation runs.
#[derive(Clone, Debug)]
pub struct CosimPlan {
    pub sumo_config: PathBuf,
    /// The SUMO vehicle our policy drives.
    pub av_id: String,
    /// Which of the paper's scenarios the AV's route plays; `None`: from the network.
    pub kind: Option<ScenarioKind>,
    pub seed: u64,
    /// Every vehicle's departure is shifted by a random time up to this (SUMO's
    /// `--random-depart-offset`), drawn from the episode's seed.
    pub depart_offset_s: f64,
    /// Step length, the AV's limits and the episode's length (`max_steps` from the AV's
    /// departure), as in the simulator.
    pub world: WorldConfig,
    /// Where each episode's SUMO output goes.
    pub work_dir: PathBuf,
    /// How long (SUMO time) the AV may take to depart.
    pub av_wait_s: f64,
    /// Keep the episode going after the AV's exit until every encounter has its PET.
    pub every_pet: bool,
}

/// Our PET and SSM's for one encounter.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PetPair {
    pub foe: String,
    pub ours_s: f64,
    pub sumo_s: f64,
}

/// One finished co-simulated episode.
#[derive(Clone, Debug)]
pub struct CosimEpisode {
    pub record: EpisodeRecord,
    pub ssm: Vec<SsmConflict>,
    /// Encounters with a PET in both our metrics and SSM's log.
    pub pets: Vec<PetPair>,
    /// Our index of each human, and its SUMO id.
    pub humans: Vec<String>,
    /// SUMO steps run (from SUMO's start) and the wall time of the episode.
    pub sumo_steps: u64,
    pub wall: Duration,
    /// The routes the episode's vehicles drove, as a map (`cosim --write-map`).
    pub scenario: std::sync::Arc<world_model::scenario::Scenario>,
}

/// The SUMO options every episode runs with besides its configuration's.
fn sumo_args(plan: &CosimPlan, seed: u64, ssm: &std::path::Path) -> Vec<String> {
    let mut args: Vec<String> = [
        "--step-length",
        &plan.world.dt_s.to_string(),
        "--seed",
        &(seed % (i32::MAX as u64)).to_string(),
        "--collision.action",
        "warn",
        "--collision.check-junctions",
        "true",
        "--time-to-teleport",
        "-1",
        "--no-step-log",
        "true",
        "--no-warnings",
        "true",
        "--device.ssm.probability",
        "1",
        "--device.ssm.measures",
        "TTC PET",
        // Log every encounter, not only those below SUMO's default thresholds.
        "--device.ssm.thresholds",
        "1000 1000",
        "--device.ssm.file",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.push(ssm.display().to_string());
    if plan.depart_offset_s > 0.0 {
        args.push("--random-depart-offset".into());
        args.push(plan.depart_offset_s.to_string());
    }
    args
}

/// One co-simulated episode in progress: SUMO started, the AV departed, the world and our
/// metrics following SUMO step by step. [`run_episode`] drives it with a policy; `ar-world`
/// can drive it with the deployed stack's actuation.
pub struct CosimRun {
    session: Session,
    world: World,
    monitor: EpisodeMonitor,
    every_pet: bool,
    episode: u64,
    seed: u64,
    ssm_path: PathBuf,
    started: Instant,
}

impl CosimRun {
    /// Starts SUMO for episode `episode` of `plan` and runs it until the AV departs.
    pub fn start(
        install: &SumoInstall,
        plan: &CosimPlan,
        episode: u64,
    ) -> Result<CosimRun, CosimError> {
        let started = Instant::now();
        let seed = sim::episode_seed(plan.seed, episode);
        std::fs::create_dir_all(&plan.work_dir).map_err(CosimError::io(&plan.work_dir))?;
        let ssm_path = plan.work_dir.join(format!("ssm-{episode}.xml"));
        let log = plan.work_dir.join(format!("sumo-{episode}.log"));
        let (net, built) = crate::sumo::network_for(install, &plan.sumo_config, &plan.work_dir)?;
        let facts = NetworkFacts::read(&net)?;
        let mut args = sumo_args(plan, seed, &ssm_path);
        if built {
            args.extend(["--net-file".to_string(), net.display().to_string()]);
        }
        let (process, client) = SumoProcess::start(install, &plan.sumo_config, &args, &log)?;
        let mut session = Session::open(process, client, facts, plan)?;
        let wait_steps = (plan.av_wait_s / plan.world.dt_s).ceil() as u64;
        while session.av.is_none() {
            if session.steps >= wait_steps || session.ended {
                return Err(CosimError::NoAv {
                    av: plan.av_id.clone(),
                    waited_s: plan.av_wait_s,
                });
            }
            session.step()?;
        }
        let world = World::external(
            session.scenario.clone(),
            plan.world.clone(),
            session.vehicles(),
        )?;
        let monitor = EpisodeMonitor::new(&world);
        Ok(CosimRun {
            session,
            world,
            monitor,
            every_pet: plan.every_pet,
            episode,
            seed,
            ssm_path,
            started,
        })
    }

    /// The world as SUMO last left it (the AV first).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// One step: the AV follows `command`, SUMO moves everyone, the world and the metrics
    /// follow.
    pub fn step(&mut self, command: AvCommand) -> Result<(), CosimError> {
        self.session
            .drive_av(self.world.av_acceleration_mps2(command))?;
        let mut collisions = self.session.step()?;
        let time_s = self.world.time_s() + self.world.config().dt_s;
        for c in &mut collisions {
            c.time_s = time_s;
        }
        self.world.sync_external(
            self.session.scenario.clone(),
            self.session.vehicles(),
            collisions,
        );
        self.monitor.observe(&self.world);
        Ok(())
    }

    /// Whether the episode is over: decided (a collision, a deadlock, the AV's exit with no
    /// PET pending; with `every_pet`, every encounter's PET known) or at its step limit.
    pub fn done(&self) -> bool {
        let open = self.monitor.pending_interactions(&self.world)
            || (self.every_pet && self.monitor.encounters_without_pet(&self.world));
        self.monitor.terminal()
            || (self.monitor.exited() && !open)
            || self.session.ended
            || self.world.step_count() >= self.world.config().max_steps
    }

    /// Ends the episode: SUMO runs on a moment (its SSM device judges an encounter a step or
    /// more after our metrics do), is closed and writes its log, which is read beside ours.
    pub fn finish(self, policy: &str) -> Result<CosimEpisode, CosimError> {
        let CosimRun {
            mut session,
            world,
            monitor,
            episode,
            seed,
            ssm_path,
            started,
            ..
        } = self;
        let metrics = monitor.finish(&world);
        let humans: Vec<String> = session.humans.iter().map(|h| h.sumo_id.clone()).collect();
        let spec = spec_of(&session, seed);
        let sumo_steps = session.steps;
        let scenario = session.scenario.clone();
        for _ in 0..(SSM_TAIL_S / world.config().dt_s).ceil() as u64 {
            session.step()?;
        }
        let av_id = session
            .av
            .as_ref()
            .map(|t| t.sumo_id.clone())
            .unwrap_or_default();
        let Session {
            client, process, ..
        } = session;
        client.close()?;
        process.wait(Duration::from_secs(30))?;
        let ssm = read_ssm(&ssm_path)?;
        let pets = pet_pairs(&metrics, &humans, &av_id, &ssm);
        Ok(CosimEpisode {
            record: EpisodeRecord {
                scenario: spec.scenario,
                hv_count: humans.len(),
                policy: policy.to_string(),
                episode,
                seed,
                spec,
                metrics,
                instructions: Vec::new(),
            },
            ssm,
            pets,
            humans,
            sumo_steps,
            wall: started.elapsed(),
            scenario,
        })
    }
}

/// Runs episode `episode` of `plan` with `policy` driving the AV.
pub fn run_episode(
    install: &SumoInstall,
    plan: &CosimPlan,
    episode: u64,
    policy: &mut dyn Policy,
) -> Result<CosimEpisode, CosimError> {
    let mut run = CosimRun::start(install, plan, episode)?;
    policy.reset(run.world());
    while !run.done() {
        let command = policy.act(run.world());
        run.step(command)?;
    }
    run.finish(policy.name())
}

/// What the episode was, as far as our records go: each vehicle's route and its state when
/// the AV departed is not kept by SUMO's seed alone, so the routes and styles are named.
fn spec_of(session: &Session, seed: u64) -> EpisodeSpec {
    let vehicle_spec = |t: &Tracked| VehicleSpec {
        route: session.routes[t.route].name.clone(),
        start_s_m: 0.0,
        start_speed_mps: 0.0,
        enter_after_s: 0.0,
        script: None,
    };
    EpisodeSpec {
        scenario: session.kind.unwrap_or(ScenarioKind::Intersection),
        seed,
        av: session
            .av
            .as_ref()
            .map(vehicle_spec)
            .unwrap_or(VehicleSpec {
                route: String::new(),
                start_s_m: 0.0,
                start_speed_mps: 0.0,
                enter_after_s: 0.0,
                script: None,
            }),
        hvs: session
            .humans
            .iter()
            .map(|h| {
                (
                    vehicle_spec(h),
                    h.vehicle.style.unwrap_or(DrivingStyle::General),
                )
            })
            .collect(),
    }
}

/// Our PET beside SSM's for each encounter both measured (SSM's conflicts with the AV as
/// ego; one per foe, the one with a PET).
fn pet_pairs(
    metrics: &sim::EpisodeMetrics,
    humans: &[String],
    av: &str,
    ssm: &[SsmConflict],
) -> Vec<PetPair> {
    metrics
        .interactions
        .iter()
        .filter_map(|i| {
            let ours = i.pet_s?;
            let foe = humans.get((i.hv_id as usize).checked_sub(1)?)?;
            let sumo = ssm
                .iter()
                .filter(|c| (c.ego == av && &c.foe == foe) || (&c.ego == foe && c.foe == av))
                .find_map(|c| c.pet_s)?;
            Some(PetPair {
                foe: foe.clone(),
                ours_s: ours,
                sumo_s: sumo,
            })
        })
        .collect()
}
