//! `ar-actor`: retrieval from the memory on every scene.
//!
//! - input: `scene` (wakes it), `verdict` and `instruction` (read without waiting)
//! - output: `command`, one per fresh scene
//!
//! It never waits for the Reasoner: it acts on the newest verdict it has. When verdicts stop
//! it keeps the last style (or general) and says so in its status; scenes older than
//! `actor.max_scene_age_ms` are not acted on (actuation then brakes when its deadline passes).

use actor::{Actor, Belief, NO_CONFLICT_ACTION, initial_experience};
use ipc_schema::{
    ActorCommand, DrivingStyle, HopStage, HvInstruction, HvIntent, ReasonerVerdict, SceneFrame,
    monotonic_ns,
};
use memory_index::{Experience, MemoryStore, RetrievalConfig, RetrievalMode};
use stack::config::StackConfig;
use stack::ipc::Ipc;
use stack::service::{ServiceError, Supervision};
use std::collections::HashMap;

/// What the Actor's belief about its opponent was built from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct BeliefKey {
    hv: u32,
    verdict_sequence: Option<u64>,
    words_generation: u64,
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
    let retrieval = RetrievalConfig {
        empty_rule: a.empty_layer,
        ..RetrievalConfig::default()
    };
    let memory = MemoryStore::open_read_only(&a.memory)
        .and_then(|store| store.load(retrieval))
        .map_err(|e| {
            ServiceError::Setup(format!(
                "memory {}: {e} (train one with `actor-reasoner train`)",
                a.memory.display()
            ))
        })?;
    let cache = model_fetch::default_cache_dir();
    // The embedder for experience texts, and the intent model to read the human's words
    // itself: retrieval must not wait for the Reasoner to know what was meant.
    let understanding = intent::Understanding::load_default(&cache, None).map_err(|e| {
        ServiceError::Setup(format!(
            "embedder or intent model in {}: {e} (run `actor-reasoner models fetch`)",
            cache.display()
        ))
    })?;
    let embedder = &understanding.embedder;
    let mut actor = Actor::new(&memory, RetrievalMode::TwoLayer);
    let mut supervision = Supervision::new("actor");
    supervision.ready(&format!(
        "{} memories from {}",
        memory.len(),
        a.memory.display()
    ));
    let max_scene_age_ns = a.max_scene_age_ms * 1_000_000;
    let verdict_timeout_ns = a.verdict_timeout_ms * 1_000_000;
    let mut latest_verdict: Option<(ReasonerVerdict, u64)> = None;
    let mut said: HashMap<u32, (String, Option<intent::InstructionReading>)> = HashMap::new();
    let mut words_generation = 0u64;
    let mut belief: Option<(BeliefKey, Experience, DrivingStyle, HvIntent)> = None;
    let (mut acted, mut stale, mut fallbacks, mut guarded) = (0u64, 0u64, 0u64, 0u64);
    let guard = a.guard.then(actor::GuardConfig::default);
    let mut last_action = NO_CONFLICT_ACTION;
    while !ipc.termination_requested() {
        let woken = scenes.wait(supervision.max_sleep())?;
        // The scene first: its arrival time is the hop's end.
        let received_ns = monotonic_ns();
        let scene = if woken { scenes.latest()? } else { None };
        if let Some(v) = verdicts.latest()? {
            latest_verdict = Some((v, monotonic_ns()));
        }
        instructions.drain(|i| {
            if let Ok(text) = i.text.as_str() {
                // Words said again (a re-sent V2V message) keep their reading: no second
                // embedding on the scene loop.
                let known = said
                    .get(&i.vehicle_id)
                    .filter(|(t, _)| t == text)
                    .map(|(_, r)| *r);
                let reading =
                    known.unwrap_or_else(|| understanding.model.read(embedder, text).ok());
                said.insert(i.vehicle_id, (text.to_string(), reading));
                words_generation += 1;
            }
        })?;
        if let Some(scene) = scene {
            if received_ns.saturating_sub(scene.header.stamp_ns) > max_scene_age_ns {
                stale += 1;
            } else {
                let mut command = match world_model::opponent_of(&scene) {
                    None => ActorCommand::new(
                        scene.header.sequence,
                        NO_CONFLICT_ACTION,
                        DrivingStyle::General,
                    ),
                    Some((index, hv)) => {
                        // The belief changes only with a new verdict or new words: rebuilt
                        // then, not on every 100 Hz scene (no allocation on the hot path).
                        let verdict_about_hv = latest_verdict
                            .as_ref()
                            .filter(|(v, _)| v.hv_vehicle_id == hv)
                            .map(|(v, _)| v);
                        let key = BeliefKey {
                            hv,
                            verdict_sequence: verdict_about_hv.map(|v| v.header.sequence),
                            words_generation,
                        };
                        if belief.as_ref().is_some_and(|(k, ..)| *k != key) {
                            belief = None;
                        }
                        let (_, experience, style, intent) = belief.get_or_insert_with(|| {
                            let heard = said.get(&hv);
                            let words = heard.map(|(text, _)| text.as_str());
                            let reading = heard.and_then(|(_, r)| r.as_ref());
                            let known = verdict_about_hv.and_then(|v| {
                                Some((
                                    Experience {
                                        intent: v.intent().ok()?,
                                        style: v.style().ok()?,
                                        instruction: words.unwrap_or_default().to_string(),
                                        said_intent: actor::said_intent(reading),
                                        ehmi: v.ehmi.as_str().ok()?.to_string(),
                                    },
                                    v.style().ok()?,
                                    v.intent().ok()?,
                                ))
                            });
                            let (experience, style, intent) = known.unwrap_or_else(|| {
                                (
                                    initial_experience(words, reading),
                                    DrivingStyle::General,
                                    HvIntent::Unknown,
                                )
                            });
                            (key, experience, style, intent)
                        });
                        let (style, intent) = (*style, *intent);
                        let decision = actor.decide(
                            scene.scenario().unwrap_or(config.map.scenario),
                            &scene,
                            index,
                            &Belief {
                                experience,
                                style,
                                intent,
                            },
                            Some(embedder),
                        );
                        let action = match &guard {
                            Some(g) => {
                                let (action, changed) = actor::guard(&scene, decision.action, g);
                                guarded += u64::from(changed.is_some());
                                action
                            }
                            None => decision.action,
                        };
                        let mut c = ActorCommand::new(scene.header.sequence, action, style);
                        c.set_fallback(decision.record_id.is_none());
                        fallbacks += u64::from(decision.record_id.is_none());
                        c.memory_record_id =
                            decision.record_id.unwrap_or(ipc_schema::NO_MEMORY_RECORD);
                        c.retrieval_time_ns = decision.retrieval_ns.unwrap_or(0);
                        c
                    }
                };
                last_action = command.meta_action().unwrap_or(NO_CONFLICT_ACTION);
                command.header.continue_from(
                    &scene.header,
                    (HopStage::ActorReceived, received_ns),
                    HopStage::CommandPublished,
                );
                commands.send(command)?;
                acted += 1;
            }
        }
        if supervision.tick() {
            let now = monotonic_ns();
            let reasoner = match &latest_verdict {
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
            supervision.status(&format!(
                "{acted} commands ({fallbacks} fallback, {guarded} changed by the guard, {stale} stale scenes skipped), last {last_action}; {reasoner}"
            ));
        }
    }
    supervision.stopping();
    Ok(())
}
