//! `actor-reasoner demo`: the README's main job. Fetches the default models if missing,
//! builds (or reuses) a memory, runs simulated intersections through the full multi-process
//! stack, prints the decisions and eHMI messages as they happen, and a summary at the end.

use crate::launch::{Supervisor, install_stop_handler, stop_requested};
use anyhow::{Context, Result, bail};
use clap::Args;
use ipc_schema::{ActorCommand, ActuationState, HopStage, ReasonerVerdict, ScenarioKind};
use memory_index::{InsertionPolicy, MemoryStore, RetrievalConfig};
use stack::service::ServiceName;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Episodes the simulator plays through the stack.
    #[arg(long, default_value_t = 3)]
    pub episodes: u64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Human drivers per episode (the intersection takes 1 to 3).
    #[arg(long, default_value_t = 1)]
    pub hvs: usize,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// The memory the Actor retrieves from; built here when missing.
    #[arg(long, default_value = DEFAULT_MEMORY)]
    pub memory: PathBuf,
    /// Episodes the Reasoner drives to build a missing memory.
    #[arg(long, default_value_t = 8)]
    pub train_episodes: u64,
    /// Where the run's config, logs and summary go.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Run perception, Actor and actuation at SCHED_FIFO priorities (needs CAP_SYS_NICE).
    #[arg(long)]
    pub realtime: bool,
}

fn ensure_models() -> Result<()> {
    let dir = model_fetch::default_cache_dir();
    let missing = model_fetch::default_files()
        .into_iter()
        .filter(|f| {
            !matches!(
                model_fetch::check(&dir, f),
                Ok(model_fetch::FileState::Present)
            )
        })
        .count();
    if missing > 0 {
        println!("fetching the default models into {}", dir.display());
        model_fetch::fetch(&dir, &model_fetch::default_files(), |line| {
            println!("  {line}")
        })?;
    }
    Ok(())
}

/// A memory the Reasoner builds by driving seeded intersections (deployment mode: its
/// decisions come from the evidence, as they do on the vehicle with the default model).
fn ensure_memory(memory: &std::path::Path, train_episodes: u64, seed: u64) -> Result<()> {
    if let Ok(store) = MemoryStore::open_read_only(memory)
        && store.count().unwrap_or(0) > 0
        && !evaluation::train::progress_path(memory).exists()
    {
        println!("memory: {} ({} records)", memory.display(), store.count()?);
        return Ok(());
    }
    println!(
        "building a memory: the Reasoner drives {train_episodes} intersection episodes (resumable)"
    );
    crate::prepare_output(memory)?;
    let mut reasoner = reasoner::loader::load_reasoner(&reasoner::loader::ReasonerSpec {
        weights: ipc_schema::WeightChoice::F32,
        ..reasoner::loader::ReasonerSpec::deployment()
    })?;
    let Some(dim) = reasoner.understanding().map(|u| u.embedder.dim()) else {
        bail!("the memory needs the embedder");
    };
    let mut store = MemoryStore::open_or_create(memory, dim)?;
    let options = evaluation::TrainOptions {
        scenarios: vec![ScenarioKind::Intersection],
        episodes: train_episodes,
        // Training episodes are drawn apart from the evaluated ones.
        seed: seed.wrapping_add(1_000),
        reason_every_steps: 5,
        insertion: InsertionPolicy::default(),
        world: sim::WorldConfig::default(),
        retrieval: RetrievalConfig::default(),
    };
    let started = Instant::now();
    evaluation::train(&mut store, &mut reasoner, &options, |p| {
        println!(
            "  episode {}/{}: {} records kept so far",
            p.episodes_done, p.episodes_total, p.kept
        );
    })?;
    // The progress file marks an unfinished run; a finished memory needs none.
    let _ = std::fs::remove_file(evaluation::train::progress_path(memory));
    println!(
        "memory: {} records in {:.0} s",
        store.count()?,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn free_port() -> Result<u16> {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0")?;
    Ok(socket.local_addr()?.port())
}

fn free_tcp_port() -> Result<u16> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(listener.local_addr()?.port())
}

pub const DEFAULT_MEMORY: &str = "out/demo/memory.sqlite";

/// A simulated run of the full stack.
pub struct RunPlan {
    pub out: PathBuf,
    pub memory: PathBuf,
    pub episodes: u64,
    pub seed: u64,
    pub hvs: usize,
    pub speed: f64,
    pub train_episodes: u64,
    /// SCHED_FIFO for perception, Actor and actuation (needs CAP_SYS_NICE).
    pub realtime: bool,
}

/// Models fetched, memory built, and the run's configuration written (private iceoryx2
/// prefix, loopback ports picked free): its path and contents.
pub fn prepare_simulated_run(plan: &RunPlan) -> Result<(PathBuf, stack::config::StackConfig)> {
    if !(plan.speed.is_finite() && plan.speed > 0.0) {
        bail!("--speed must be a positive number, got {}", plan.speed);
    }
    ensure_models()?;
    ensure_memory(&plan.memory, plan.train_episodes, plan.seed)?;
    std::fs::create_dir_all(&plan.out)
        .with_context(|| format!("creating {}", plan.out.display()))?;
    let summary_path = plan.out.join("summary.jsonl");
    let _ = std::fs::remove_file(&summary_path);
    let prefix = format!("ardemo{}_", std::process::id());
    let v2v_port = free_port()?;
    let config_text = format!(
        "# Written by `actor-reasoner demo`.\n[ipc]\nprefix = \"{prefix}\"\n\n[perception]\nlisten = \"127.0.0.1:{v2v_port}\"\n\n[reasoner]\nweights = \"f32\"\n\n[actor]\nmemory = {memory:?}\nempty_layer = \"nearest\"\n\n[world]\nv2v_target = \"127.0.0.1:{v2v_port}\"\nepisodes = {episodes}\nseed = {seed}\nhvs = {hvs}\nspeed = {speed}\nsummary = {summary:?}\n\n[bridge]\nlisten = [\"tcp/127.0.0.1:{zenoh}\"]\n",
        memory = std::fs::canonicalize(&plan.memory)?.display().to_string(),
        episodes = plan.episodes,
        seed = plan.seed,
        hvs = plan.hvs,
        speed = plan.speed,
        summary = summary_path.display().to_string(),
        zenoh = free_tcp_port()?,
    );
    let scheduling = if plan.realtime {
        "\n[scheduling]\nperception = 40\nactor = 50\nactuation = 60\n"
    } else {
        ""
    };
    let config_path = plan.out.join("stack.toml");
    std::fs::write(&config_path, format!("{config_text}{scheduling}"))?;
    let config = stack::config::StackConfig::load(&config_path)?;
    Ok((config_path, config))
}

pub fn run(args: DemoArgs) -> Result<()> {
    install_stop_handler();
    let (config_path, config) = prepare_simulated_run(&RunPlan {
        out: args.out.clone(),
        memory: args.memory.clone(),
        episodes: args.episodes,
        seed: args.seed,
        hvs: args.hvs,
        speed: args.speed,
        train_episodes: args.train_episodes,
        realtime: args.realtime,
    })?;
    let summary_path = args.out.join("summary.jsonl");
    let mut supervisor = Supervisor::new(Some(config_path.clone()), &args.out, 2)?;
    for name in ServiceName::STACK {
        supervisor.start(name)?;
    }
    println!(
        "starting the stack (each service is a process; logs in {})",
        args.out.display()
    );
    supervisor.wait_ready(Duration::from_secs(300))?;
    for line in supervisor.status_block() {
        println!("  {line}");
    }
    if let Some(endpoint) = config.bridge.listen.first() {
        println!(
            "watch it live from another terminal: actor-reasoner monitor --connect {endpoint} --vehicle {}",
            config.ipc.vehicle
        );
    }
    let ipc = stack::ipc::Ipc::open("demo-watch", &config.ipc_settings())?;
    let verdicts = ipc.reader::<ReasonerVerdict>()?;
    let commands = ipc.reader::<ActorCommand>()?;
    let actuation = ipc.reader::<ActuationState>()?;
    supervisor.start(ServiceName::World)?;
    println!(
        "simulating {} intersection episode(s), seed {}, {}x real time\n",
        args.episodes, args.seed, args.speed
    );
    let started = Instant::now();
    let mut last_action = None;
    let mut last_ehmi = String::new();
    let mut last_status = None;
    let mut last_verdict = None;
    let mut chain_us: Vec<f64> = Vec::new();
    let mut retrieval_us: Vec<f64> = Vec::new();
    let mut reasoning_ms: Vec<f64> = Vec::new();
    let stamp = |started: Instant| format!("{:>6.1} s", started.elapsed().as_secs_f64());
    let world_status = loop {
        if stop_requested() {
            break None;
        }
        if let Some(status) = supervisor.poll()? {
            break Some(status);
        }
        // A reader, not a listener: watching must not add a process for the chain to wake.
        ipc.sleep(Duration::from_millis(50));
        verdicts.drain(|v| {
            reasoning_ms.push(v.latency.total_ns as f64 / 1e6);
            // A verdict that repeats the last one (the Reasoner confirms it at 10 Hz) is not news.
            let gist = (v.hv_vehicle_id, v.style().ok(), v.intent().ok(), v.ehmi);
            if last_verdict == Some(gist) {
                return;
            }
            last_verdict = Some(gist);
            println!(
                "{}  Reasoner  human {}: {} driver, {} -> eHMI \"{}\" ({:.0} ms{})",
                stamp(started),
                v.hv_vehicle_id,
                v.style().map_or("?", |s| s.as_str()),
                v.intent().map_or("?", |i| i.as_str()),
                v.ehmi.as_str().unwrap_or("?"),
                v.latency.total_ns as f64 / 1e6,
                if v.is_fallback() { ", fallback" } else { "" }
            );
        })?;
        commands.drain(|c| {
            let t = &c.header.trace;
            if let (Some(scene), Some(done)) = (
                t.at(HopStage::ScenePublished),
                t.at(HopStage::CommandPublished),
            ) {
                let hop_ns = done
                    .saturating_sub(scene)
                    .saturating_sub(c.retrieval_time_ns);
                chain_us.push(hop_ns as f64 / 1e3);
                // Commands without a conflict search nothing.
                if c.retrieval_time_ns > 0 {
                    retrieval_us.push(c.retrieval_time_ns as f64 / 1e3);
                }
            }
            let action = c.meta_action().ok();
            if action != last_action {
                let source = if c.memory_record_id == ipc_schema::NO_MEMORY_RECORD {
                    "no memory applied".to_string()
                } else {
                    format!("memory #{}", c.memory_record_id)
                };
                println!(
                    "{}  Actor     {} ({source}, {} block, {:.1} us)",
                    stamp(started),
                    action.map_or("?", |a| a.as_str()),
                    c.style_block().map_or("?", |s| s.as_str()),
                    c.retrieval_time_ns as f64 / 1e3
                );
                last_action = action;
            }
        })?;
        actuation.drain(|a| {
            let text = a.ehmi.as_str().unwrap_or("").to_string();
            let status = a.status().ok();
            if !text.is_empty() && text != last_ehmi && last_action.is_some() {
                println!("{}  eHMI      \"{text}\"", stamp(started));
                last_ehmi = text;
            }
            // Before the first command actuation holds the brake: only later changes matter.
            if status != last_status && last_action.is_some() {
                if let Some(s) = status
                    && s != ipc_schema::ActuationStatus::Nominal
                {
                    println!("{}  actuation {s}", stamp(started));
                }
                last_status = status;
            }
        })?;
    };
    supervisor.stop(Duration::from_secs(5));
    match world_status {
        None => println!("\nstopped by request"),
        Some(status) if !status.success() => bail!(
            "the simulator failed ({status}); see {}",
            supervisor.log_path(ServiceName::World).display()
        ),
        Some(_) => {}
    }
    println!("\nsummary ({}):", summary_path.display());
    let text = std::fs::read_to_string(&summary_path).unwrap_or_default();
    let (mut successes, mut collisions, mut episodes) = (0, 0, 0);
    for line in text.lines() {
        let s: ar_world::EpisodeSummary = serde_json::from_str(line).context("a summary line")?;
        let m = &s.record.metrics;
        episodes += 1;
        successes += u32::from(m.success);
        collisions += u32::from(m.collision.is_some());
        println!(
            "  episode {}: {:?} in {:.1} s simulated; eHMI shown: {}",
            s.record.episode,
            m.outcome,
            f64::from(m.steps) * sim::WorldConfig::default().dt_s,
            if s.ehmi_messages.is_empty() {
                "-".to_string()
            } else {
                s.ehmi_messages
                    .iter()
                    .map(|m| format!("\"{m}\""))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        );
    }
    println!("  {successes}/{episodes} reached their exit, {collisions} collision(s)");
    let pct = |v: &mut Vec<f64>, q: f64| crate::quantile_of(v, q);
    if !chain_us.is_empty() && !retrieval_us.is_empty() {
        println!(
            "  scene -> command across processes (retrieval excluded): p50 {:.0} us, p99 {:.0} us over {} commands; retrieval p50 {:.1} us",
            pct(&mut chain_us, 0.5),
            pct(&mut chain_us, 0.99),
            chain_us.len(),
            pct(&mut retrieval_us, 0.5)
        );
    }
    if !reasoning_ms.is_empty() {
        println!(
            "  Reasoner: {} verdicts, p50 {:.0} ms, running in parallel",
            reasoning_ms.len(),
            pct(&mut reasoning_ms, 0.5)
        );
    }
    Ok(())
}
