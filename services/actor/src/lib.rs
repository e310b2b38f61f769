//! `ar-actor`: retrieval from the memory on every scene.
//!
//! - input: `scene` (wakes it), `verdict` and `instruction` (read without waiting)
//! - output: `command`, one per fresh scene
//!
//! It never waits for the Reasoner: it acts on the newest verdict it has. When verdicts stop
//! it keeps the last style (or general) and says so in its status; scenes older than
//! `actor.max_scene_age_ms` are not acted on (actuation then brakes when its deadline passes).

use actor::{Actor, HeldBelief, NO_CONFLICT_ACTION};
use intent::HeardWords;
use ipc_schema::{
    ActorCommand, DrivingStyle, HopStage, HvInstruction, MetaAction, ReasonerVerdict, SceneFrame,
    monotonic_ns,
};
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
    intent::Understanding::load_default(&cache, None).map_err(|e| {
        ServiceError::Setup(format!(
            "embedder or intent model in {}: {e} (run `actor-reasoner models fetch`)",
            cache.display()
        ))
    })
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
    let mut commands = ipc.publisher::<ActorCommand>()?;
    let memory = load_memory(a)?;
    let understanding = load_understanding()?;
    let mut tick = Tick {
        actor: Actor::new(&memory, RetrievalMode::TwoLayer),
        understanding: &understanding,
        guard: a.guard.then(actor::GuardConfig::default),
        default_scenario: config.map.scenario,
        heard: HeardWords::default(),
        latest_verdict: None,
        belief: None,
        counts: Counts::default(),
        last_action: NO_CONFLICT_ACTION,
    };
    let mut supervision = Supervision::new("actor");
    supervision.ready(&format!(
        "{} memories from {}",
        memory.len(),
        a.memory.display()
    ));
    let max_scene_age_ns = a.max_scene_age_ms * 1_000_000;
    while !ipc.termination_requested() {
        let woken = scenes.wait(supervision.max_sleep())?;
        // The scene first: its arrival time is the hop's end.
        let received_ns = monotonic_ns();
        let scene = if woken { scenes.latest()? } else { None };
        if let Some(v) = verdicts.latest()? {
            tick.latest_verdict = Some((v, monotonic_ns()));
        }
        instructions.drain(|i| tick.hear(&i))?;
        if let Some(scene) = scene {
            if received_ns.saturating_sub(scene.header.stamp_ns) > max_scene_age_ns {
                tick.counts.stale += 1;
            } else {
                let mut command = tick.command_for(&scene);
                command.header.continue_from(
                    &scene.header,
                    (HopStage::ActorReceived, received_ns),
                    HopStage::CommandPublished,
                );
                commands.send(command)?;
                tick.counts.acted += 1;
            }
        }
        if supervision.tick() {
            supervision.status(&tick.status(a.verdict_timeout_ms * 1_000_000));
        }
    }
    supervision.stopping();
    Ok(())
}

#[derive(Debug, Default)]
struct Counts {
    acted: u64,
    stale: u64,
    fallbacks: u64,
    /// Commands the guard changed, by why (yield, defer braking, go: `GuardOverride`'s order).
    guarded: [u64; 3],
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
    guard: Option<actor::GuardConfig>,
    default_scenario: ipc_schema::ScenarioKind,
    heard: HeardWords,
    /// The newest verdict and when it arrived (this host's monotonic clock).
    latest_verdict: Option<(ReasonerVerdict, u64)>,
    belief: Option<(BeliefKey, HeldBelief)>,
    counts: Counts,
    last_action: MetaAction,
}

impl Tick<'_> {
    fn hear(&mut self, instruction: &HvInstruction) {
        if let Ok(text) = instruction.text.as_str() {
            let understanding = self.understanding;
            self.heard.hear(instruction.vehicle_id, text, |words| {
                understanding
                    .model
                    .read(&understanding.embedder, words)
                    .ok()
            });
        }
    }

    /// The command for a fresh scene.
    fn command_for(&mut self, scene: &SceneFrame) -> ActorCommand {
        let command = match world_model::opponent_of(scene) {
            None => ActorCommand::new(
                scene.header.sequence,
                NO_CONFLICT_ACTION,
                DrivingStyle::General,
            ),
            Some((index, hv)) => self.retrieve(scene, index, hv),
        };
        self.last_action = command.meta_action().unwrap_or(NO_CONFLICT_ACTION);
        command
    }

    fn retrieve(&mut self, scene: &SceneFrame, index: usize, hv: u32) -> ActorCommand {
        let scenario = scene.scenario().unwrap_or(self.default_scenario);
        let embedder = &self.understanding.embedder;
        let belief = belief_about(
            &mut self.belief,
            &self.heard,
            self.latest_verdict.as_ref().map(|(v, _)| v),
            hv,
        );
        let decision =
            self.actor
                .decide(scenario, scene, index, &belief.as_belief(), Some(embedder));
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

    /// The status line: what was done, and how old the Reasoner's word is.
    fn status(&self, verdict_timeout_ns: u64) -> String {
        let now = monotonic_ns();
        let reasoner = match &self.latest_verdict {
            None => "no verdict yet: general block".to_string(),
            Some((v, at)) if now.saturating_sub(*at) > verdict_timeout_ns => format!(
                "REASONER LOST ({:.1} s without a verdict): keeping style {}",
                now.saturating_sub(*at) as f64 / 1e9,
                v.style().map_or("general", |s| s.as_str())
            ),
            Some((v, at)) => format!(
                "verdict {:.1} s old: style {}",
                now.saturating_sub(*at) as f64 / 1e9,
                v.style().map_or("general", |s| s.as_str())
            ),
        };
        let c = &self.counts;
        let [yielded, deferred, went] = c.guarded;
        let guarded = yielded + deferred + went;
        let share = 100.0 * guarded as f64 / c.acted.max(1) as f64;
        format!(
            "{} commands ({} fallback, {guarded} changed by the guard = {share:.1} %: yield {yielded}, defer braking {deferred}, go {went}; {} stale scenes skipped), last {}; {reasoner}",
            c.acted, c.fallbacks, c.stale, self.last_action
        )
    }
}
