//! The README's main job: fetches the default models if missing, builds (or reuses) a memory,
//! runs simulated intersections through the full multi-process stack, prints the decisions
//! and eHMI messages as they happen, and a summary at the end.

use crate::error::{Context, Result, bail};
use crate::supervisor::{Supervisor, install_stop_handler, stop_requested};
use ipc_schema::{ActorCommand, ActuationState, HopStage, ReasonerVerdict, ScenarioKind};
use memory_index::MemoryStore;
use stack::service::ServiceName;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn ensure_models(out: &mut dyn Write) -> Result<()> {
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
        writeln!(out, "fetching the default models into {}", dir.display())?;
        model_fetch::fetch(&dir, &model_fetch::default_files(), |line| {
            // Progress lines only: one that cannot be written is not worth stopping for.
            let _ = writeln!(out, "  {line}");
        })?;
    }
    Ok(())
}

/// A demo memory whose records follow another definition of the scenario features (an older
/// build's) cannot be retrieved from: it is renamed aside, not deleted, and replaced.
fn set_aside_other_features(memory: &Path, out: &mut dyn Write) -> Result<()> {
    let found = match MemoryStore::open_read_only(memory) {
        Ok(store) => store.features_version(),
        Err(_) => return Ok(()),
    };
    if found == memory_index::features::FEATURES_VERSION {
        return Ok(());
    }
    let mut aside = memory.as_os_str().to_owned();
    aside.push(format!(".features-v{found}"));
    let aside = PathBuf::from(aside);
    // The journal files go with it: left behind, SQLite would apply them to the new file.
    for suffix in ["", "-wal", "-shm"] {
        let (mut from, mut to) = (memory.as_os_str().to_owned(), aside.as_os_str().to_owned());
        from.push(suffix);
        to.push(suffix);
        if suffix.is_empty() || Path::new(&from).exists() {
            std::fs::rename(&from, &to).with_context(|| {
                format!("moving {} aside to {}", memory.display(), aside.display())
            })?;
        }
    }
    writeln!(
        out,
        "memory: {} holds scenario features of version {found}, this build computes version {}: moved to {}",
        memory.display(),
        memory_index::features::FEATURES_VERSION,
        aside.display()
    )?;
    Ok(())
}

/// The memory the Actor retrieves from: the file if it is whole, else the shipped memory
/// imported into it, or (with `train_episodes` above 0) one the Reasoner builds by driving
/// seeded intersections (deployment mode: its decisions come from the evidence, as they do on
/// the vehicle with the default model).
fn ensure_memory(memory: &Path, train_episodes: u64, seed: u64, out: &mut dyn Write) -> Result<()> {
    set_aside_other_features(memory, out)?;
    if let Ok(store) = MemoryStore::open_read_only(memory)
        && store.count().unwrap_or(0) > 0
        && !evaluation::train::progress_path(memory).exists()
    {
        writeln!(
            out,
            "memory: {} ({} records)",
            memory.display(),
            store.count()?
        )?;
        return Ok(());
    }
    if train_episodes == 0 {
        let shipped = evaluation::shipped_memory::ensure_shipped_memory()?;
        evaluation::prepare_output(memory)?;
        std::fs::copy(&shipped, memory)
            .with_context(|| format!("copying the shipped memory to {}", memory.display()))?;
        writeln!(
            out,
            "memory: the shipped memory ({} records), copied to {}",
            MemoryStore::open_read_only(memory)?.count()?,
            memory.display()
        )?;
        return Ok(());
    }
    writeln!(
        out,
        "building a memory: the Reasoner drives {train_episodes} intersection episodes (resumable)"
    )?;
    evaluation::prepare_output(memory)?;
    let reasoner = reasoner::loader::load_reasoner(&reasoner::loader::ReasonerSpec {
        weights: ipc_schema::WeightChoice::F32,
        ..reasoner::loader::ReasonerSpec::deployment()
    })?;
    let Some(dim) = reasoner.understanding().map(|u| u.embedder.dim()) else {
        bail!("the memory needs the embedder");
    };
    let mut store = MemoryStore::open_or_create(memory, dim)?;
    let options = evaluation::TrainOptions {
        hv_counts: Some(vec![1]),
        actor_rounds: 0,
        // Training episodes are drawn apart from the evaluated ones.
        ..evaluation::TrainOptions::new(
            vec![ScenarioKind::Intersection],
            train_episodes,
            seed.wrapping_add(1_000),
        )
    };
    let started = Instant::now();
    let mut workers = [evaluation::TrainWorker::new(reasoner)];
    evaluation::train(&mut store, &mut workers, &options, |p| {
        let _ = writeln!(
            out,
            "  episode {}/{}: {} records kept so far",
            p.episodes_done, p.episodes_total, p.totals.kept
        );
    })
    .map_err(evaluation::EvalError::from)?;
    // The progress file marks an unfinished run; a finished memory needs none.
    let _ = std::fs::remove_file(evaluation::train::progress_path(memory));
    writeln!(
        out,
        "memory: {} records in {:.0} s",
        store.count()?,
        started.elapsed().as_secs_f64()
    )?;
    Ok(())
}

fn free_port() -> Result<u16> {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|socket| socket.local_addr())
        .map(|address| address.port())
        .context("picking a free loopback UDP port")
}

fn free_tcp_port() -> Result<u16> {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|listener| listener.local_addr())
        .map(|address| address.port())
        .context("picking a free loopback TCP port")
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
    /// Who the simulated humans are.
    pub humans: ipc_schema::HumanPopulation,
    pub train_episodes: u64,
    /// SCHED_FIFO for perception, Actor and actuation (needs CAP_SYS_NICE).
    pub realtime: bool,
    /// A scripted encounter every episode plays (its scenario and humans replace `hvs`).
    pub encounter: Option<PathBuf>,
}

/// Models fetched, memory built, and the run's configuration written (private iceoryx2
/// prefix, loopback ports picked free): its path and contents.
pub fn prepare_simulated_run(
    plan: &RunPlan,
    out: &mut dyn Write,
) -> Result<(PathBuf, stack::config::StackConfig)> {
    if !(plan.speed.is_finite() && plan.speed > 0.0) {
        bail!("--speed must be a positive number, got {}", plan.speed);
    }
    ensure_models(out)?;
    ensure_memory(&plan.memory, plan.train_episodes, plan.seed, out)?;
    std::fs::create_dir_all(&plan.out)
        .with_context(|| format!("creating {}", plan.out.display()))?;
    let summary_path = plan.out.join("summary.jsonl");
    let _ = std::fs::remove_file(&summary_path);
    let prefix = format!("ardemo{}_", std::process::id());
    let v2v_port = free_port()?;
    let (scenario, hvs, encounter) = match &plan.encounter {
        Some(path) => {
            let encounter = sim::script::Encounter::load(path)?;
            let path = std::fs::canonicalize(path)
                .with_context(|| format!("locating {}", path.display()))?;
            let line = format!("encounter = {:?}\n", path.display().to_string());
            (encounter.scenario, encounter.humans.len(), line)
        }
        None => (
            ipc_schema::ScenarioKind::Intersection,
            plan.hvs,
            String::new(),
        ),
    };
    let config_text = format!(
        "# Written by `actor-reasoner demo`.\n[ipc]\nprefix = \"{prefix}\"\n\n[map]\nscenario = \"{scenario}\"\n\n[perception]\nlisten = \"127.0.0.1:{v2v_port}\"\nego_listen = \"127.0.0.1:{ego_port}\"\nlimits = {{ max_cams_per_station_per_s = {cam_rate:.1} }}\n\n[reasoner]\nweights = \"f32\"\nhumans = \"{humans}\"\n\n[actor]\nmemory = {memory:?}\nempty_layer = \"nearest\"\n\n[world]\nv2v_target = \"127.0.0.1:{v2v_port}\"\nego_target = \"127.0.0.1:{ego_port}\"\nepisodes = {episodes}\nseed = {seed}\nhvs = {hvs}\nspeed = {speed}\nhumans = \"{humans}\"\nsummary = {summary:?}\n{encounter}\n[bridge]\nlisten = [\"tcp/127.0.0.1:{zenoh}\"]\n",
        memory = std::fs::canonicalize(&plan.memory)
            .with_context(|| format!("locating {}", plan.memory.display()))?
            .display()
            .to_string(),
        episodes = plan.episodes,
        seed = plan.seed,
        speed = plan.speed,
        // The world sends each vehicle's CAM every simulated 0.1 s, 10 x speed a second:
        // allow twice that.
        cam_rate = (20.0 * plan.speed)
            .max(stack::config::GateLimits::default().max_cams_per_station_per_s),
        humans = plan.humans,
        summary = summary_path.display().to_string(),
        zenoh = free_tcp_port()?,
        ego_port = free_port()?,
    );
    let scheduling = if plan.realtime {
        "\n[scheduling]\nperception = 40\nactor = 50\nactuation = 60\n"
    } else {
        ""
    };
    let config_path = plan.out.join("stack.toml");
    std::fs::write(&config_path, format!("{config_text}{scheduling}"))
        .with_context(|| format!("writing {}", config_path.display()))?;
    let config = stack::config::StackConfig::load(&config_path)?;
    Ok((config_path, config))
}

/// Plays `plan` through the whole stack, started from `exe` (whose `service NAME` runs each
/// service), and says what happens on `out`.
pub fn run(plan: &RunPlan, exe: &Path, out: &mut dyn Write) -> Result<()> {
    install_stop_handler();
    let (config_path, config) = prepare_simulated_run(plan, out)?;
    let mut supervisor = Supervisor::new(exe, Some(config_path), &plan.out, 2)?;
    for name in ServiceName::STACK {
        supervisor.start(name)?;
    }
    writeln!(
        out,
        "starting the stack (each service is a process; logs in {})",
        plan.out.display()
    )?;
    supervisor.wait_ready(Duration::from_secs(300))?;
    for line in supervisor.status_block() {
        writeln!(out, "  {line}")?;
    }
    if let Some(endpoint) = config.bridge.listen.first() {
        writeln!(
            out,
            "watch it live from another terminal: actor-reasoner monitor --connect {endpoint} --vehicle {}",
            config.ipc.vehicle
        )?;
    }
    let ipc = stack::ipc::Ipc::open("demo-watch", &config.ipc_settings())?;
    let mut watch = Watch::new(&ipc)?;
    supervisor.start(ServiceName::World)?;
    let what = match &config.world.encounter {
        Some(path) => format!("the scripted encounter {}", path.display()),
        None => format!("intersection episode(s), seed {}", plan.seed),
    };
    writeln!(
        out,
        "simulating {} x {what}, {}x real time\n",
        plan.episodes, plan.speed
    )?;
    let world_status = loop {
        if stop_requested() {
            break None;
        }
        if let Some(status) = supervisor.poll()? {
            break Some(status);
        }
        // A reader, not a listener: watching must not add a process for the chain to wake.
        ipc.sleep(Duration::from_millis(50));
        watch.drain(out)?;
    };
    supervisor.stop(Duration::from_secs(5));
    match world_status {
        None => writeln!(out, "\nstopped by request")?,
        Some(status) if !status.success() => bail!(
            "the simulator failed ({status}); see {}",
            supervisor.log_path(ServiceName::World).display()
        ),
        Some(_) => {}
    }
    summarise(&plan.out.join("summary.jsonl"), out)?;
    watch.summarise(out)
}

/// What the demo shows of the running stack: its readers, the last thing each said (only
/// changes are news) and the latencies seen.
struct Watch {
    verdicts: stack::ipc::Reader<ReasonerVerdict>,
    commands: stack::ipc::Reader<ActorCommand>,
    actuation: stack::ipc::Reader<ActuationState>,
    started: Instant,
    last_action: Option<ipc_schema::MetaAction>,
    last_ehmi: String,
    last_status: Option<ipc_schema::ActuationStatus>,
    last_verdict: Option<VerdictGist>,
    chain_us: Vec<f64>,
    retrieval_us: Vec<f64>,
    /// Wall time of the verdicts the language model produced.
    reasoning_ms: Vec<f64>,
    verdicts_seen: u64,
}

type VerdictGist = (
    u32,
    Option<ipc_schema::DrivingStyle>,
    Option<ipc_schema::HvIntent>,
    ipc_schema::EhmiText,
);

impl Watch {
    fn new(ipc: &stack::ipc::Ipc) -> Result<Self> {
        Ok(Self {
            verdicts: ipc.reader()?,
            commands: ipc.reader()?,
            actuation: ipc.reader()?,
            started: Instant::now(),
            last_action: None,
            last_ehmi: String::new(),
            last_status: None,
            last_verdict: None,
            chain_us: Vec::new(),
            retrieval_us: Vec::new(),
            reasoning_ms: Vec::new(),
            verdicts_seen: 0,
        })
    }

    fn stamp(&self) -> String {
        format!("{:>6.1} s", self.started.elapsed().as_secs_f64())
    }

    /// Prints what changed since the last call.
    fn drain(&mut self, out: &mut dyn Write) -> Result<()> {
        let mut verdicts = Vec::new();
        self.verdicts.drain(|v| verdicts.push(v))?;
        for v in &verdicts {
            self.verdict(v, out)?;
        }
        let mut commands = Vec::new();
        self.commands.drain(|c| commands.push(c))?;
        for c in &commands {
            self.command(c, out)?;
        }
        let mut states = Vec::new();
        self.actuation.drain(|a| states.push(a))?;
        for a in &states {
            self.actuation_state(a, out)?;
        }
        Ok(())
    }

    fn verdict(&mut self, v: &ReasonerVerdict, out: &mut dyn Write) -> Result<()> {
        self.verdicts_seen += 1;
        // Only calls that ran the language model: a reused verdict takes no reasoning time.
        if v.latency.prefill_ns > 0 || v.latency.decode_ns > 0 {
            self.reasoning_ms.push(v.latency.total_ns as f64 / 1e6);
        }
        // A verdict that repeats the last one (the Reasoner confirms it at 10 Hz) is not news.
        let gist = (v.hv_vehicle_id, v.style().ok(), v.intent().ok(), v.ehmi);
        if self.last_verdict == Some(gist) {
            return Ok(());
        }
        self.last_verdict = Some(gist);
        writeln!(
            out,
            "{}  Reasoner  human {}: {} driver, {} -> eHMI \"{}\" ({:.0} ms{})",
            self.stamp(),
            v.hv_vehicle_id,
            v.style().map_or("?", |s| s.as_str()),
            v.intent().map_or("?", |i| i.as_str()),
            v.ehmi.as_str().unwrap_or("?"),
            v.latency.total_ns as f64 / 1e6,
            if v.is_fallback() { ", fallback" } else { "" }
        )?;
        Ok(())
    }

    fn command(&mut self, c: &ActorCommand, out: &mut dyn Write) -> Result<()> {
        let t = &c.header.trace;
        if let (Some(scene), Some(done)) = (
            t.at(HopStage::ScenePublished),
            t.at(HopStage::CommandPublished),
        ) {
            let hop_ns = done
                .saturating_sub(scene)
                .saturating_sub(c.retrieval_time_ns);
            self.chain_us.push(hop_ns as f64 / 1e3);
            // Commands without a conflict search nothing.
            if c.retrieval_time_ns > 0 {
                self.retrieval_us.push(c.retrieval_time_ns as f64 / 1e3);
            }
        }
        let action = c.meta_action().ok();
        if action != self.last_action {
            let source = if c.memory_record_id == ipc_schema::NO_MEMORY_RECORD {
                "no memory applied".to_string()
            } else {
                format!("memory #{}", c.memory_record_id)
            };
            writeln!(
                out,
                "{}  Actor     {} ({source}, {} block, {:.1} us)",
                self.stamp(),
                action.map_or("?", |a| a.as_str()),
                c.style_block().map_or("?", |s| s.as_str()),
                c.retrieval_time_ns as f64 / 1e3
            )?;
            self.last_action = action;
        }
        Ok(())
    }

    fn actuation_state(&mut self, a: &ActuationState, out: &mut dyn Write) -> Result<()> {
        let text = a.ehmi.as_str().unwrap_or("").to_string();
        let status = a.status().ok();
        if !text.is_empty() && text != self.last_ehmi && self.last_action.is_some() {
            writeln!(out, "{}  eHMI      \"{text}\"", self.stamp())?;
            self.last_ehmi = text;
        }
        // Before the first command actuation holds the brake: only later changes matter.
        if status != self.last_status && self.last_action.is_some() {
            if let Some(s) = status
                && s != ipc_schema::ActuationStatus::Nominal
            {
                writeln!(out, "{}  actuation {s}", self.stamp())?;
            }
            self.last_status = status;
        }
        Ok(())
    }

    /// The latencies seen across processes.
    fn summarise(mut self, out: &mut dyn Write) -> Result<()> {
        let pct = |v: &mut Vec<f64>, q: f64| {
            v.sort_by(f64::total_cmp);
            sim::metrics::quantile(v, q)
        };
        if !self.chain_us.is_empty() && !self.retrieval_us.is_empty() {
            writeln!(
                out,
                "  scene -> command across processes (retrieval excluded): p50 {:.0} us, p99 {:.0} us over {} commands; retrieval p50 {:.1} us",
                pct(&mut self.chain_us, 0.5),
                pct(&mut self.chain_us, 0.99),
                self.chain_us.len(),
                pct(&mut self.retrieval_us, 0.5)
            )?;
        }
        if !self.reasoning_ms.is_empty() {
            writeln!(
                out,
                "  Reasoner: {} verdicts, {} of them from the model, p50 {:.0} ms over those, running in parallel",
                self.verdicts_seen,
                self.reasoning_ms.len(),
                pct(&mut self.reasoning_ms, 0.5)
            )?;
        }
        Ok(())
    }
}

/// The episodes `ar-world` wrote to `summary_path`, one line each, and their tally.
fn summarise(summary_path: &Path, out: &mut dyn Write) -> Result<()> {
    writeln!(out, "\nsummary ({}):", summary_path.display())?;
    let text = std::fs::read_to_string(summary_path).unwrap_or_default();
    let (mut successes, mut collisions, mut episodes) = (0, 0, 0);
    for line in text.lines() {
        let s: ar_world::EpisodeSummary = serde_json::from_str(line)?;
        let m = &s.record.metrics;
        episodes += 1;
        successes += u32::from(m.success);
        collisions += u32::from(m.collision.is_some());
        let shown = if s.ehmi_messages.is_empty() {
            "-".to_string()
        } else {
            s.ehmi_messages
                .iter()
                .map(|m| format!("\"{m}\""))
                .collect::<Vec<_>>()
                .join(", ")
        };
        writeln!(
            out,
            "  episode {}: {:?} in {:.1} s simulated; eHMI shown: {shown}",
            s.record.episode,
            m.outcome,
            f64::from(m.steps) * sim::WorldConfig::default().dt_s,
        )?;
    }
    writeln!(
        out,
        "  {successes}/{episodes} reached their exit, {collisions} collision(s)"
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_memory_of_older_features_is_moved_aside_not_deleted() {
        let dir = std::env::temp_dir().join(format!("ar-demo-aside-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let memory = dir.join("memory.sqlite");
        drop(MemoryStore::create(&memory, 4).expect("create"));
        let mut out = Vec::new();
        set_aside_other_features(&memory, &mut out).expect("current version");
        assert!(memory.exists() && out.is_empty(), "a current file stays");
        // As an older build wrote it: no features key, version 1.
        let c = rusqlite::Connection::open(&memory).expect("open");
        c.execute("DELETE FROM meta WHERE key = 'scenario_features'", [])
            .expect("older file");
        drop(c);
        set_aside_other_features(&memory, &mut out).expect("moved");
        let said = String::from_utf8(out).expect("utf-8");
        assert!(!memory.exists(), "{said}");
        assert!(dir.join("memory.sqlite.features-v1").exists(), "{said}");
        assert!(
            said.contains("version 1") && said.contains("features-v1"),
            "{said}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
