//! Episodes: drawn from a seed, run under a policy, measured.

use crate::config::WorldConfig;
use crate::metrics::{EpisodeMonitor, EpisodeRecord};
use crate::policy::Policy;
use crate::rng::{Rng, derive_seed};
use crate::speech::InstructionSource;
use crate::world::{EpisodeSpec, SimError, VehicleSpec, World};
use ipc_schema::{DrivingStyle, HumanPopulation, ScenarioKind};
use serde::{Deserialize, Serialize};
use world_model::scenario::Scenario;

/// Initial speeds are drawn from [6, 9) m/s, as in the reference.
pub const START_SPEED_RANGE_MPS: (f64, f64) = (6.0, 9.0);
/// At the intersection vehicles start 60 m from the centre plus 0..30 m (the reference).
pub const INTERSECTION_START_FROM_CENTRE_M: (f64, f64) = (60.0, 90.0);
/// At the roundabout 25 m closer: the way round the ring is up to 64 m longer than the way
/// across the intersection, and an episode still has to fit in 200 steps.
pub const ROUNDABOUT_START_FROM_CENTRE_M: (f64, f64) = (35.0, 65.0);
const ARM_LENGTH_M: f64 = 100.0;

/// What kind of episode to draw.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeKind {
    pub scenario: ScenarioKind,
    pub hv_count: usize,
    /// Force every human's style instead of drawing it.
    pub style: Option<DrivingStyle>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecError {
    #[error("{scenario} supports {supported} human drivers, not {requested}")]
    UnsupportedHvCount {
        scenario: ScenarioKind,
        requested: usize,
        supported: &'static str,
    },
    #[error(
        "no drawing of routes for {scenario} with {hv_count} humans put a human in conflict with the AV"
    )]
    NoConflictingRoutes {
        scenario: ScenarioKind,
        hv_count: usize,
    },
}

/// Rejection sampling of routes gives up after this many draws.
const MAX_ROUTE_DRAWS: usize = 10_000;

/// Episode `episode` of a run seeded with `run_seed`: drawn, or the world's scripted
/// encounter when it has one.
pub fn episode_spec(
    kind: EpisodeKind,
    run_seed: u64,
    episode: u64,
    config: &WorldConfig,
) -> Result<EpisodeSpec, SpecError> {
    match &config.encounter {
        Some(spec) => Ok((**spec).clone()),
        None => EpisodeSpec::draw(kind, episode_seed(run_seed, episode)),
    }
}

/// The episodes training draws from (the PPO baseline's and the memory's): every scenario with
/// each human count it supports, both human populations, in equal shares.
pub fn training_mixture() -> Vec<(EpisodeKind, HumanPopulation)> {
    let mut out = Vec::new();
    for (scenario, counts) in [
        (ScenarioKind::Intersection, &[1usize, 3][..]),
        (ScenarioKind::Roundabout, &[1, 2, 3][..]),
        (ScenarioKind::Merge, &[1, 2, 3][..]),
    ] {
        for &hv_count in counts {
            for humans in [HumanPopulation::Reference, HumanPopulation::Mixed] {
                out.push((
                    EpisodeKind {
                        scenario,
                        hv_count,
                        style: None,
                    },
                    humans,
                ));
            }
        }
    }
    out
}

/// Seed of episode `index` of a run seeded with `run_seed`.
pub fn episode_seed(run_seed: u64, index: u64) -> u64 {
    derive_seed(&[run_seed, index])
}

impl EpisodeSpec {
    /// Draws an episode. One human: its route always conflicts with the AV's (the training
    /// setting). Several humans: at the intersection (the paper's 3-human case) every vehicle
    /// on its own arm and at least one human in conflict with the AV; at the roundabout the
    /// humans a stream from the other entry, entering at random times ([`draw_ring_stream`]);
    /// at the merge the AV on the ramp and the humans a platoon on the main road
    /// ([`draw_platoon`]).
    pub fn draw(kind: EpisodeKind, seed: u64) -> Result<EpisodeSpec, SpecError> {
        let scenario = Scenario::get(kind.scenario);
        if kind.hv_count == 0 || kind.hv_count > MAX_HUMANS {
            return Err(SpecError::UnsupportedHvCount {
                scenario: kind.scenario,
                requested: kind.hv_count,
                supported: "1 to 3",
            });
        }
        let mut rng = Rng::seed_from_u64(derive_seed(&[
            seed,
            kind.scenario.code() as u64,
            kind.hv_count as u64,
        ]));
        match kind.scenario {
            ScenarioKind::Merge if kind.hv_count > 1 => {
                return draw_platoon(&scenario, kind, seed, &mut rng);
            }
            ScenarioKind::Roundabout if kind.hv_count > 1 => {
                return draw_ring_stream(&scenario, kind, seed, &mut rng);
            }
            _ => {}
        }
        let routes = draw_routes(&scenario, kind, &mut rng)?;
        let vehicle = |route: usize, rng: &mut Rng| {
            let start_s_m = match kind.scenario {
                ScenarioKind::Merge => 0.0,
                ScenarioKind::Intersection => {
                    let (near, far) = INTERSECTION_START_FROM_CENTRE_M;
                    ARM_LENGTH_M - rng.uniform(near, far)
                }
                ScenarioKind::Roundabout => {
                    let (near, far) = ROUNDABOUT_START_FROM_CENTRE_M;
                    ARM_LENGTH_M - rng.uniform(near, far)
                }
            };
            VehicleSpec {
                route: scenario.routes[route].name.clone(),
                start_s_m,
                start_speed_mps: rng.uniform(START_SPEED_RANGE_MPS.0, START_SPEED_RANGE_MPS.1),
                enter_after_s: 0.0,
                script: None,
            }
        };
        let av = vehicle(routes[0], &mut rng);
        let mut hvs = Vec::with_capacity(kind.hv_count);
        for &route in &routes[1..] {
            let spec = vehicle(route, &mut rng);
            let drawn = *rng.choose(DrivingStyle::ALL);
            hvs.push((spec, kind.style.unwrap_or(drawn)));
        }
        Ok(EpisodeSpec {
            scenario: kind.scenario,
            seed,
            av,
            hvs,
        })
    }
}

/// Humans per episode, at most.
pub const MAX_HUMANS: usize = 3;
/// With several humans at the roundabout the first enters this many seconds after the start
/// and each next one this many seconds after the one before (uniform), so the AV meets the
/// stream at every phase of its approach.
pub const RING_FIRST_ENTRY_S: (f64, f64) = (0.0, 3.0);
pub const RING_ENTRY_GAP_S: (f64, f64) = (1.5, 4.0);
/// A platoon at the merge: its front starts this far along the main road (m), its members
/// this many seconds apart (time headway at the platoon's speed, uniform), and the whole
/// platoon enters this many seconds after the start (uniform).
pub const PLATOON_FRONT_M: (f64, f64) = (0.0, 15.0);
pub const PLATOON_HEADWAY_S: (f64, f64) = (1.0, 2.5);
pub const PLATOON_ENTRY_S: (f64, f64) = (0.0, 3.0);

/// The merge with several humans: the AV on the ramp, the humans a platoon on the main road
/// at one speed, front first, the gaps between them drawn.
fn draw_platoon(
    scenario: &Scenario,
    kind: EpisodeKind,
    seed: u64,
    rng: &mut Rng,
) -> Result<EpisodeSpec, SpecError> {
    let route = |name: &str| -> Result<String, SpecError> {
        scenario
            .route_index(name)
            .map(|i| scenario.routes[i].name.clone())
            .ok_or(SpecError::NoConflictingRoutes {
                scenario: kind.scenario,
                hv_count: kind.hv_count,
            })
    };
    let (ramp, main) = (route("ramp")?, route("main")?);
    let av = VehicleSpec {
        route: ramp,
        start_s_m: 0.0,
        start_speed_mps: rng.uniform(START_SPEED_RANGE_MPS.0, START_SPEED_RANGE_MPS.1),
        enter_after_s: 0.0,
        script: None,
    };
    let speed = rng.uniform(START_SPEED_RANGE_MPS.0, START_SPEED_RANGE_MPS.1);
    // Offsets behind the front, front first.
    let mut behind_m = vec![0.0];
    for _ in 1..kind.hv_count {
        let gap = speed * rng.uniform(PLATOON_HEADWAY_S.0, PLATOON_HEADWAY_S.1);
        let last = behind_m.last().copied().unwrap_or(0.0);
        behind_m.push(last + gap + world_model::kinematics::VEHICLE_LENGTH_M);
    }
    let front_m =
        rng.uniform(PLATOON_FRONT_M.0, PLATOON_FRONT_M.1) + behind_m.last().copied().unwrap_or(0.0);
    let entry_s = rng.uniform(PLATOON_ENTRY_S.0, PLATOON_ENTRY_S.1);
    let hvs = behind_m
        .iter()
        .map(|behind| {
            let drawn = *rng.choose(DrivingStyle::ALL);
            let spec = VehicleSpec {
                route: main.clone(),
                start_s_m: front_m - behind,
                start_speed_mps: speed,
                enter_after_s: entry_s,
                script: None,
            };
            (spec, kind.style.unwrap_or(drawn))
        })
        .collect();
    Ok(EpisodeSpec {
        scenario: kind.scenario,
        seed,
        av,
        hvs,
    })
}

/// The roundabout with several humans (its map has two entries): the AV on one route, the
/// humans a stream from the other entry, one start point, entering one after another, each
/// to its own exit; at least one of them in conflict with the AV.
fn draw_ring_stream(
    scenario: &Scenario,
    kind: EpisodeKind,
    seed: u64,
    rng: &mut Rng,
) -> Result<EpisodeSpec, SpecError> {
    let n_routes = scenario.routes.len();
    let conflicts = |a: usize, b: usize| !scenario.pair(a, b).conflicts.is_empty();
    let (av, humans) = (0..MAX_ROUTE_DRAWS)
        .find_map(|_| {
            let av = rng.below(n_routes);
            let other_entry: Vec<usize> = (0..n_routes)
                .filter(|&r| scenario.routes[r].entry != scenario.routes[av].entry)
                .collect();
            if other_entry.is_empty() {
                return None;
            }
            let humans: Vec<usize> = (0..kind.hv_count)
                .map(|_| *rng.choose(&other_entry))
                .collect();
            humans
                .iter()
                .any(|&h| conflicts(av, h))
                .then_some((av, humans))
        })
        .ok_or(SpecError::NoConflictingRoutes {
            scenario: kind.scenario,
            hv_count: kind.hv_count,
        })?;
    let start = |rng: &mut Rng| {
        let (near, far) = ROUNDABOUT_START_FROM_CENTRE_M;
        ARM_LENGTH_M - rng.uniform(near, far)
    };
    let speed = |rng: &mut Rng| rng.uniform(START_SPEED_RANGE_MPS.0, START_SPEED_RANGE_MPS.1);
    let av = VehicleSpec {
        route: scenario.routes[av].name.clone(),
        start_s_m: start(rng),
        start_speed_mps: speed(rng),
        enter_after_s: 0.0,
        script: None,
    };
    let stream_start_m = start(rng);
    let mut enter_after_s = rng.uniform(RING_FIRST_ENTRY_S.0, RING_FIRST_ENTRY_S.1);
    let mut hvs = Vec::with_capacity(kind.hv_count);
    for route in humans {
        let spec = VehicleSpec {
            route: scenario.routes[route].name.clone(),
            start_s_m: stream_start_m,
            start_speed_mps: speed(rng),
            enter_after_s,
            script: None,
        };
        let drawn = *rng.choose(DrivingStyle::ALL);
        hvs.push((spec, kind.style.unwrap_or(drawn)));
        enter_after_s += rng.uniform(RING_ENTRY_GAP_S.0, RING_ENTRY_GAP_S.1);
    }
    Ok(EpisodeSpec {
        scenario: kind.scenario,
        seed,
        av,
        hvs,
    })
}

/// Rejection sampling of the routes, the AV's first: every vehicle on its own entry and at
/// least one human in conflict with the AV.
fn draw_routes(
    scenario: &Scenario,
    kind: EpisodeKind,
    rng: &mut Rng,
) -> Result<Vec<usize>, SpecError> {
    let n_routes = scenario.routes.len();
    let conflicts = |a: usize, b: usize| !scenario.pair(a, b).conflicts.is_empty();
    // Rejection sampling: routes on distinct entries, at least one conflict with the AV.
    let mut draws = 0;
    loop {
        draws += 1;
        if draws > MAX_ROUTE_DRAWS {
            return Err(SpecError::NoConflictingRoutes {
                scenario: kind.scenario,
                hv_count: kind.hv_count,
            });
        }
        let av = rng.below(n_routes);
        let mut chosen = vec![av];
        let mut ok = true;
        for _ in 0..kind.hv_count {
            let free: Vec<usize> = (0..n_routes)
                .filter(|&r| {
                    chosen
                        .iter()
                        .all(|&c| scenario.routes[c].entry != scenario.routes[r].entry)
                })
                .collect();
            if free.is_empty() {
                ok = false;
                break;
            }
            chosen.push(*rng.choose(&free));
        }
        if ok && chosen[1..].iter().any(|&hv| conflicts(av, hv)) {
            return Ok(chosen);
        }
    }
}

/// Options of one episode run.
pub struct RunOptions<'a> {
    /// Called after every step (observers, recorders).
    pub on_step: Option<&'a mut dyn FnMut(&World)>,
    pub config: &'a WorldConfig,
    /// Keep stepping to the step limit even after the AV has left (for benchmarks).
    pub full_length: bool,
    /// Record every vehicle's state each step.
    pub record_trajectory: bool,
    pub speech: Box<dyn InstructionSource>,
}

impl<'a> RunOptions<'a> {
    /// An episode run to its end, unobserved and unrecorded, the humans speaking `config`'s
    /// phrase book (the reference's sentences without one).
    pub fn plain(config: &'a WorldConfig) -> Self {
        Self {
            on_step: None,
            config,
            full_length: false,
            record_trajectory: false,
            speech: Box::new(crate::speech::ReferenceSpeech::from_book(
                config.phrase_book.as_ref(),
            )),
        }
    }
}

/// One vehicle at one step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryPoint {
    pub time_s: f64,
    pub vehicle_id: u32,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub speed_mps: f64,
    pub accel_mps2: f64,
    pub active: bool,
}

pub struct EpisodeRun {
    pub record: EpisodeRecord,
    pub trajectory: Vec<TrajectoryPoint>,
}

fn snapshot(world: &World, out: &mut Vec<TrajectoryPoint>) {
    for v in world.vehicles() {
        out.push(TrajectoryPoint {
            time_s: world.time_s(),
            vehicle_id: v.id,
            x_m: v.pose.position.x,
            y_m: v.pose.position.y,
            heading_rad: v.pose.heading_rad,
            speed_mps: v.speed_mps,
            accel_mps2: v.accel_mps2,
            active: v.active,
        });
    }
}

/// Runs one episode to its end: AV collision, deadlock, or the AV's exit (plus the time
/// needed to judge its last encounters), or the step limit.
pub fn run_episode(
    spec: &EpisodeSpec,
    episode: u64,
    hv_count: usize,
    policy: &mut dyn Policy,
    options: RunOptions,
) -> Result<EpisodeRun, SimError> {
    let mut options = options;
    let mut world = World::new(spec, options.config.clone(), options.speech)?;
    policy.reset(&world);
    if let Some(hook) = options.on_step.as_mut() {
        hook(&world);
    }
    let mut monitor = EpisodeMonitor::new(&world);
    let mut trajectory = Vec::new();
    let mut instructions = Vec::new();
    if options.record_trajectory {
        snapshot(&world, &mut trajectory);
    }
    while world.step_count() < options.config.max_steps {
        let command = policy.act(&world);
        world.step(command);
        monitor.observe(&world);
        if let Some(hook) = options.on_step.as_mut() {
            hook(&world);
        }
        instructions.extend_from_slice(world.new_instructions());
        if options.record_trajectory {
            snapshot(&world, &mut trajectory);
        }
        if options.full_length {
            continue;
        }
        if monitor.terminal() || (monitor.exited() && !monitor.pending_interactions(&world)) {
            break;
        }
    }
    let metrics = monitor.finish(&world);
    Ok(EpisodeRun {
        record: EpisodeRecord {
            scenario: spec.scenario,
            hv_count,
            policy: policy.name().to_string(),
            episode,
            seed: spec.seed,
            spec: spec.clone(),
            metrics,
            instructions,
        },
        trajectory,
    })
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EpisodeError {
    #[error(transparent)]
    Spec(#[from] SpecError),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Policy(#[from] crate::learned::ShippedPolicyError),
}

/// Draws episode `episode` of run seed `run_seed` and drives it with a baseline, the humans
/// speaking the reference's sentences: what `eval`, the benchmarks and the tests share.
pub fn run_baseline_episode(
    kind: EpisodeKind,
    baseline: crate::policy::BaselineKind,
    run_seed: u64,
    episode: u64,
    config: &WorldConfig,
    full_length: bool,
    record_trajectory: bool,
) -> Result<EpisodeRun, EpisodeError> {
    run_baseline_episode_observed(
        kind,
        baseline,
        run_seed,
        episode,
        config,
        full_length,
        record_trajectory,
        None,
    )
}

/// [`run_baseline_episode`] with a hook called at the start and after every step.
#[allow(clippy::too_many_arguments)]
pub fn run_baseline_episode_observed<'a>(
    kind: EpisodeKind,
    baseline: crate::policy::BaselineKind,
    run_seed: u64,
    episode: u64,
    config: &'a WorldConfig,
    full_length: bool,
    record_trajectory: bool,
    on_step: Option<&'a mut dyn FnMut(&World)>,
) -> Result<EpisodeRun, EpisodeError> {
    let spec = episode_spec(kind, run_seed, episode, config)?;
    let mut driver = baseline.build()?;
    Ok(run_episode(
        &spec,
        episode,
        kind.hv_count,
        driver.as_mut(),
        RunOptions {
            on_step,
            full_length,
            record_trajectory,
            ..RunOptions::plain(config)
        },
    )?)
}
