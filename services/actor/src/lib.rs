//! `ar-actor`: retrieval from the memory on every scene.
//!
//! - input: `scene` (wakes it), `verdict`, `instruction` and `actuation_heartbeat` (read
//!   without waiting)
//! - output: `command`, one per fresh scene
//!
//! It never waits for the Reasoner: it acts on the newest verdict it has. When verdicts stop
//! it keeps the last style and says so in its status, until the verdict is
//! `actor.verdict_max_age_ms` old (then the general block); words count for
//! `perception.words_max_age_ms`. A scene older than `actor.max_scene_age_ms`, or whose ego
//! state was measured longer ago, is not acted on (actuation then brakes when its deadline
//! passes); an opponent measured longer than `actor.max_opponent_age_ms` ago is not trusted
//! (SLOWER). Without actuation's heartbeat for `actuation.heartbeat_timeout_ms` its commands
//! say so (`actuation_lost`) and its status reports it.
//!
//! The embedder never runs on the tick: words and new experience texts are read by the
//! [`listener`] thread, and the tick retrieves with the last experience meanwhile. The status
//! gives the tick's p99 and longest time against its period.

mod listener;

use actor::{Actor, ExperienceEmbedder, ExperienceEmbedding, HeldBelief, NO_CONFLICT_ACTION};
use intent::HeardWords;
use ipc_schema::{
    ActorCommand, ActuationHeartbeat, DrivingStyle, HopStage, HvInstruction, MetaAction,
    ReasonerVerdict, SceneFrame, monotonic_ns,
};
use listener::{Listener, Said};
use memory_index::{Memory, MemoryStore, RetrievalConfig, RetrievalMode};
use stack::config::{ActorSection, StackConfig};
use stack::ipc::Ipc;
use stack::service::{ServiceError, Supervision};

/// What the Actor's belief about its opponent was built from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct BeliefKey {
    hv: u32,
    verdict_sequence: Option<u64>,
    words_generation: u64,
}

fn load_memory(a: &ActorSection) -> Result<Memory, ServiceError> {
    let retrieval = RetrievalConfig {
        empty_rule: a.empty_layer,
        ..RetrievalConfig::default()
    };
    MemoryStore::open_read_only(&a.memory)
        .and_then(|store| store.load(retrieval))
        .map_err(|e| {
            ServiceError::Setup(format!(
                "memory {}: {e} (train one with `actor-reasoner train`)",
                a.memory.display()
            ))
        })
}

/// The embedder for experience texts, and the intent model to read the human's words itself:
/// retrieval must not wait for the Reasoner to know what was meant.
fn load_understanding() -> Result<intent::Understanding, ServiceError> {
    let cache = model_fetch::default_cache_dir();
    // Checked before they are loaded: a file damaged on disk is a clear error.
    model_fetch::verify_all_before_load(&cache, &model_fetch::MINILM_FILES)
        .map_err(|e| ServiceError::Setup(e.to_string()))?;
    intent::Understanding::load_default(&cache, None).map_err(|e| {
        ServiceError::Setup(format!(
            "embedder or intent model in {}: {e} (run `actor-reasoner models fetch`)",
            cache.display()
        ))
    })
}

/// The ages past which the Actor stops trusting what it has, in nanoseconds.
#[derive(Clone, Copy, Debug)]
struct Ages {
    scene_ns: u64,
    opponent_ns: u64,
    verdict_lost_ns: u64,
    verdict_expired_ns: u64,
    words_ns: u64,
    heartbeat_ns: u64,
}

impl Ages {
    fn of(config: &StackConfig) -> Self {
        // Each limit is at most an hour (`StackConfig::validate`): no overflow.
        let ns = |ms: u64| ms * 1_000_000;
        Self {
            scene_ns: ns(config.actor.max_scene_age_ms),
            opponent_ns: ns(config.actor.max_opponent_age_ms),
            verdict_lost_ns: ns(config.actor.verdict_timeout_ms),
            verdict_expired_ns: ns(config.actor.verdict_max_age_ms),
            words_ns: ns(config.perception.words_max_age_ms),
            heartbeat_ns: ns(config.actuation.heartbeat_timeout_ms),
        }
    }
}

pub fn run(config: &StackConfig) -> Result<(), ServiceError> {
    let a = &config.actor;
    if let Some(core) = a.cpu_core {
        stack::service::pin_to_core(core)?;
    }
    stack::service::set_realtime("actor", config.scheduling.actor);
    let ipc = Ipc::open("ar-actor", &config.ipc_settings())?;
    let scenes = ipc.subscriber::<SceneFrame>()?;
    let verdicts = ipc.reader::<ReasonerVerdict>()?;
    let instructions = ipc.reader::<HvInstruction>()?;
    let heartbeats = ipc.reader::<ActuationHeartbeat>()?;
    let mut commands = ipc.publisher::<ActorCommand>()?;
    let memory = load_memory(a)?;
    let understanding = load_understanding()?;
    // The first experience (nothing known yet) is embedded before the first tick.
    let first = actor::initial_experience(None, None).text();
    understanding
        .embedder
        .embed_cached(&first)
        .map_err(|e| ServiceError::Setup(format!("embedding the first experience: {e}")))?;
    std::thread::scope(|scope| {
        let listener = Listener::start(scope, &understanding)
            .map_err(|e| ServiceError::Setup(format!("starting the reader thread: {e}")))?;
        let mut tick = Tick::new(&memory, &understanding, &listener, config);
        let mut supervision = Supervision::new("actor");
        supervision.ready(&format!(
            "{} memories from {}",
            memory.len(),
            a.memory.display()
        ));
        while !ipc.termination_requested() {
            let woken = scenes.wait(supervision.max_sleep())?;
            // The scene first: its arrival time is the hop's end.
            let received_ns = monotonic_ns();
            let scene = if woken { scenes.latest()? } else { None };
            if let Some(v) = verdicts.latest()? {
                tick.latest_verdict = Some((v, monotonic_ns()));
            }
            instructions.drain(|i| tick.hear(&i))?;
            tick.take_understood();
            heartbeats.drain(|b| tick.beat(&b))?;
            tick.age_out(received_ns);
            if let Some(scene) = scene {
                if let Some(why) = tick.too_old(&scene, received_ns) {
                    tick.counts.stale[why as usize] += 1;
                } else {
                    let mut command = tick.command_for(&scene, received_ns);
                    command.header.continue_from(
                        &scene.header,
                        (HopStage::ActorReceived, received_ns),
                        HopStage::CommandPublished,
                    );
                    commands.send(command)?;
                    tick.counts.acted += 1;
                }
                tick.times
                    .record(monotonic_ns().saturating_sub(received_ns));
            }
            if supervision.tick() {
                supervision.status(&tick.status());
            }
        }
        // The listener stops its thread when dropped, before the scope joins it.
        supervision.stopping();
        Ok(())
    })
}

/// The last ticks' durations (wake to command sent), for the status's p99.
#[derive(Debug)]
struct TickTimes {
    ns: Vec<u64>,
    next: usize,
}

/// Ticks the p99 is taken over: ten seconds at 100 Hz.
const TIMED_TICKS: usize = 1_000;

impl Default for TickTimes {
    fn default() -> Self {
        Self {
            ns: Vec::with_capacity(TIMED_TICKS),
            next: 0,
        }
    }
}

impl TickTimes {
    fn record(&mut self, ns: u64) {
        if self.ns.len() < TIMED_TICKS {
            self.ns.push(ns);
        } else {
            self.ns[self.next] = ns;
        }
        self.next = (self.next + 1) % TIMED_TICKS;
    }

    /// (p99, longest, ticks timed).
    fn summary(&self) -> Option<(u64, u64, usize)> {
        let mut sorted = self.ns.clone();
        sorted.sort_unstable();
        let longest = *sorted.last()?;
        let p99 = sorted[(sorted.len() * 99).div_ceil(100).saturating_sub(1)];
        Some((p99, longest, sorted.len()))
    }
}

/// Experience embeddings from the embedder's cache, never waiting: a text not there yet is
/// handed to the reader thread.
struct CachedOrAsked<'a> {
    embedder: &'a embedder::Embedder,
    listener: &'a Listener,
}

impl ExperienceEmbedder for CachedOrAsked<'_> {
    fn experience_embedding(&self, text: &str) -> ExperienceEmbedding {
        match self.embedder.cached(text) {
            Some(v) => ExperienceEmbedding::Ready(v),
            None if self.listener.embed(text) => ExperienceEmbedding::Pending,
            None => ExperienceEmbedding::Failed,
        }
    }
}

/// Why a scene was not acted on.
#[derive(Clone, Copy, Debug)]
enum TooOld {
    /// It took too long to arrive.
    Scene = 0,
    /// It arrived in time, but the ego's own state in it is dead-reckoned from an old CAM.
    EgoState = 1,
}

#[derive(Debug, Default)]
struct Counts {
    acted: u64,
    /// Scenes skipped, by [`TooOld`].
    stale: [u64; 2],
    fallbacks: u64,
    /// Retrievals with the last experience while the new one was being embedded.
    experience_pending: u64,
    /// Commands given as SLOWER because the opponent's data was too old.
    unsure: u64,
    /// Commands the guard changed, by why (yield, defer braking, go: `GuardOverride`'s order).
    guarded: [u64; 3],
    /// Times actuation fell silent.
    actuation_losses: u64,
}

/// The belief about `hv` in `held`: rebuilt only with a new verdict or new words, not on every
/// 100 Hz scene (no allocation on the hot path).
fn belief_about<'b>(
    held: &'b mut Option<(BeliefKey, HeldBelief)>,
    heard: &HeardWords,
    latest_verdict: Option<&ReasonerVerdict>,
    hv: u32,
) -> &'b HeldBelief {
    let verdict = latest_verdict.filter(|v| v.hv_vehicle_id == hv);
    let key = BeliefKey {
        hv,
        verdict_sequence: verdict.map(|v| v.header.sequence),
        words_generation: heard.generation(),
    };
    if held.as_ref().is_some_and(|(k, _)| *k != key) {
        *held = None;
    }
    let (_, belief) = held.get_or_insert_with(|| {
        let (words, reading) = heard.of(hv);
        (key, HeldBelief::of(verdict, words, reading))
    });
    belief
}

/// The Actor between scenes: what it heard, the newest verdict, the belief built from them.
struct Tick<'m> {
    actor: Actor<'m>,
    understanding: &'m intent::Understanding,
    listener: &'m Listener,
    guard: Option<actor::GuardConfig>,
    default_scenario: ipc_schema::ScenarioKind,
    ages: Ages,
    heard: HeardWords,
    /// The newest verdict and when it arrived (this host's monotonic clock).
    latest_verdict: Option<(ReasonerVerdict, u64)>,
    belief: Option<(BeliefKey, HeldBelief)>,
    counts: Counts,
    last_action: MetaAction,
    /// When actuation's newest heartbeat was sent (this host's monotonic clock).
    last_heartbeat_ns: Option<u64>,
    actuation_lost: bool,
    times: TickTimes,
    /// The scene period: a tick must never take longer.
    period_ns: u64,
}

impl<'m> Tick<'m> {
    fn new(
        memory: &'m Memory,
        understanding: &'m intent::Understanding,
        listener: &'m Listener,
        config: &StackConfig,
    ) -> Self {
        Self {
            actor: Actor::new(memory, RetrievalMode::TwoLayer),
            understanding,
            listener,
            guard: config.actor.guard.then(actor::GuardConfig::default),
            default_scenario: config.map.scenario,
            ages: Ages::of(config),
            heard: HeardWords::default(),
            latest_verdict: None,
            belief: None,
            counts: Counts::default(),
            last_action: NO_CONFLICT_ACTION,
            last_heartbeat_ns: None,
            actuation_lost: false,
            times: TickTimes::default(),
            period_ns: (1e9 / config.perception.scene_rate_hz) as u64,
        }
    }

    /// Words said again keep their reading; new words go to the reader thread.
    fn hear(&mut self, instruction: &HvInstruction) {
        let Ok(text) = instruction.text.as_str() else {
            return;
        };
        let vehicle = instruction.vehicle_id;
        if self.heard.of(vehicle).0 == Some(text) {
            self.heard
                .hear(vehicle, text, Some(instruction.spoken_at_ns), |_| None);
        } else {
            self.listener.hear(Said {
                vehicle,
                text: text.to_string(),
                spoken_at_ns: instruction.spoken_at_ns,
            });
        }
    }

    /// The words the reader thread has read since the last tick.
    fn take_understood(&mut self) {
        let heard = &mut self.heard;
        self.listener.take_understood(|u| {
            heard.hear(
                u.said.vehicle,
                &u.said.text,
                Some(u.said.spoken_at_ns),
                |_| u.reading,
            );
        });
    }

    fn beat(&mut self, beat: &ActuationHeartbeat) {
        let sent = beat.header.stamp_ns;
        self.last_heartbeat_ns = Some(self.last_heartbeat_ns.map_or(sent, |t| t.max(sent)));
    }

    /// Forgets old words and an expired verdict; notices actuation falling silent.
    fn age_out(&mut self, now_ns: u64) {
        self.heard
            .forget_said_before(now_ns.saturating_sub(self.ages.words_ns));
        if self
            .latest_verdict
            .as_ref()
            .is_some_and(|(_, at)| now_ns.saturating_sub(*at) > self.ages.verdict_expired_ns)
        {
            self.latest_verdict = None;
            tracing::warn!("the last verdict expired: the general block until a new one");
        }
        let lost = self
            .last_heartbeat_ns
            .is_some_and(|t| now_ns.saturating_sub(t) > self.ages.heartbeat_ns);
        if lost && !self.actuation_lost {
            self.counts.actuation_losses += 1;
            tracing::error!(
                "ACTUATION LOST: no heartbeat for {} ms; commands go out marked actuation_lost",
                self.ages.heartbeat_ns / 1_000_000
            );
        } else if !lost && self.actuation_lost {
            tracing::warn!("actuation beats again");
        }
        self.actuation_lost = lost;
    }

    /// Why `scene` must not be acted on at `now_ns`, if it must not.
    fn too_old(&self, scene: &SceneFrame, now_ns: u64) -> Option<TooOld> {
        if now_ns.saturating_sub(scene.header.stamp_ns) > self.ages.scene_ns {
            Some(TooOld::Scene)
        } else if scene
            .ego
            .data_age_ns(now_ns)
            .is_some_and(|age| age > self.ages.scene_ns)
        {
            Some(TooOld::EgoState)
        } else {
            None
        }
    }

    /// The command for a fresh scene received at `now_ns`.
    fn command_for(&mut self, scene: &SceneFrame, now_ns: u64) -> ActorCommand {
        let mut command = match world_model::opponent_of(scene) {
            None => ActorCommand::new(
                scene.header.sequence,
                NO_CONFLICT_ACTION,
                DrivingStyle::General,
            ),
            Some((index, hv)) if self.opponent_too_old(scene, index, now_ns) => {
                // Dead-reckoned from an old CAM: where the human is now is a guess.
                self.counts.unsure += 1;
                let mut c = ActorCommand::new(
                    scene.header.sequence,
                    MetaAction::Slower,
                    self.belief
                        .as_ref()
                        .filter(|(k, _)| k.hv == hv)
                        .map_or(DrivingStyle::General, |(_, b)| b.style),
                );
                c.set_fallback(true);
                c
            }
            Some((index, hv)) => self.retrieve(scene, index, hv),
        };
        command.set_actuation_lost(self.actuation_lost);
        self.last_action = command.meta_action().unwrap_or(NO_CONFLICT_ACTION);
        command
    }

    fn opponent_too_old(&self, scene: &SceneFrame, index: usize, now_ns: u64) -> bool {
        scene
            .others()
            .ok()
            .and_then(|others| others.get(index))
            .and_then(|hv| hv.data_age_ns(now_ns))
            .is_some_and(|age| age > self.ages.opponent_ns)
    }

    fn retrieve(&mut self, scene: &SceneFrame, index: usize, hv: u32) -> ActorCommand {
        let scenario = scene.scenario().unwrap_or(self.default_scenario);
        let embedder = CachedOrAsked {
            embedder: &self.understanding.embedder,
            listener: self.listener,
        };
        let belief = belief_about(
            &mut self.belief,
            &self.heard,
            self.latest_verdict.as_ref().map(|(v, _)| v),
            hv,
        );
        let decision =
            self.actor
                .decide(scenario, scene, index, &belief.as_belief(), Some(&embedder));
        self.counts.experience_pending += u64::from(decision.experience_pending);
        let style = belief.style;
        let action = match &self.guard {
            Some(g) => {
                let (action, changed) = actor::guard(scene, decision.action, g);
                if let Some(why) = changed {
                    self.counts.guarded[why as usize] += 1;
                }
                action
            }
            None => decision.action,
        };
        let mut c = ActorCommand::new(scene.header.sequence, action, style);
        c.set_fallback(decision.record_id.is_none());
        self.counts.fallbacks += u64::from(decision.record_id.is_none());
        c.memory_record_id = decision.record_id.unwrap_or(ipc_schema::NO_MEMORY_RECORD);
        c.retrieval_time_ns = decision.retrieval_ns.unwrap_or(0);
        c
    }

    /// The status line: what was done, how old the Reasoner's word is, whether actuation beats.
    fn status(&self) -> String {
        let now = monotonic_ns();
        let reasoner = match &self.latest_verdict {
            None => "no usable verdict: general block".to_string(),
            Some((v, at)) if now.saturating_sub(*at) > self.ages.verdict_lost_ns => format!(
                "REASONER LOST ({:.1} s without a verdict): keeping style {} until {:.0} s",
                now.saturating_sub(*at) as f64 / 1e9,
                v.style().map_or("general", |s| s.as_str()),
                self.ages.verdict_expired_ns as f64 / 1e9
            ),
            Some((v, at)) => format!(
                "verdict {:.1} s old: style {}",
                now.saturating_sub(*at) as f64 / 1e9,
                v.style().map_or("general", |s| s.as_str())
            ),
        };
        let actuation = match self.last_heartbeat_ns {
            None => "no actuation heartbeat yet".to_string(),
            Some(t) if self.actuation_lost => format!(
                "ACTUATION LOST ({:.1} s without a heartbeat)",
                now.saturating_sub(t) as f64 / 1e9
            ),
            Some(_) => format!(
                "actuation beating ({} losses)",
                self.counts.actuation_losses
            ),
        };
        let c = &self.counts;
        let [yielded, deferred, went] = c.guarded;
        let guarded = yielded + deferred + went;
        let share = 100.0 * guarded as f64 / c.acted.max(1) as f64;
        let [late_scenes, old_ego] = c.stale;
        let ms = |ns: u64| ns as f64 / 1e6;
        let timing = match self.times.summary() {
            None => "no tick timed yet".to_string(),
            Some((p99, longest, n)) => format!(
                "tick p99 {:.3} ms, longest {:.3} ms over {n} (period {:.1} ms)",
                ms(p99),
                ms(longest),
                ms(self.period_ns)
            ),
        };
        let (superseded, crowded_out) = self.listener.losses();
        format!(
            "{} commands ({} fallback, {} slowed for an old opponent track, {guarded} changed by the guard = {share:.1} %: yield {yielded}, defer braking {deferred}, go {went}; skipped {late_scenes} late scenes and {old_ego} with an old ego state), last {}; {} words held ({superseded} superseded before read, {crowded_out} crowded out; {} retrievals on the last experience while reading); {reasoner}; {actuation}; {timing}",
            c.acted,
            c.fallbacks,
            c.unsure,
            self.last_action,
            self.heard.len(),
            c.experience_pending
        )
    }
}
