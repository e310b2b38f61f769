//! `ar-reasoner`: the LLM Reasoner, in-process.
//!
//! - input: `scene` (every scene; fed to the evidence at most every
//!   `reasoner.observe_period_ms`), `instruction`
//! - output: `verdict`, one per reasoning call, on the newest scene when the call began
//!
//! A human's words count for `perception.words_max_age_ms` after they were spoken.
//!
//! It never queues work: while a call runs, scenes accumulate in the subscriber's bounded
//! buffer; the next call takes only the newest. A model that does not load degrades to
//! evidence-only verdicts, marked fallback, instead of leaving the Actor without any.

use intent::Understanding;
use ipc_schema::{HopStage, HvInstruction, ReasonerVerdict, SceneFrame, monotonic_ns};
use reasoner::{Reasoner, ReasonerConfig, ReasonerMode, Verdict};
use stack::config::StackConfig;
use stack::ipc::Ipc;
use stack::service::{ServiceError, Supervision};
use std::time::{Duration, Instant};

const SCENE_CHECK_PERIOD: Duration = Duration::from_millis(10);
/// No scene for this long ends an encounter: the evidence is forgotten.
const ENCOUNTER_GAP: Duration = Duration::from_secs(1);

fn load(config: &StackConfig) -> Result<Reasoner, ServiceError> {
    let cache = model_fetch::default_cache_dir();
    model_fetch::verify_all_before_load(&cache, &model_fetch::MINILM_FILES)
        .map_err(|e| ServiceError::Setup(e.to_string()))?;
    let understanding = Understanding::load_default(&cache, None).map_err(|e| {
        ServiceError::Setup(format!(
            "loading the embedder and intent model from {}: {e} (run `actor-reasoner models fetch`)",
            cache.display()
        ))
    })?;
    let reasoner_config = ReasonerConfig {
        mode: ReasonerMode::Deployment,
        ..ReasonerConfig::default()
    };
    let path = config
        .reasoner
        .model
        .clone()
        .unwrap_or_else(reasoner::loader::default_model_path);
    // A damaged file is refused before candle reads it (the Reasoner then degrades).
    let llm = model_fetch::verify_before_load(&cache, &path)
        .map_err(|e| e.to_string())
        .and_then(|()| {
            reasoner::loader::load_llm(&path, config.reasoner.weights).map_err(|e| e.to_string())
        });
    let observer = reasoner::ObserverConfig::for_humans(config.reasoner.humans);
    let reasoner = match llm {
        Ok(llm) => Reasoner::new(llm, Some(understanding), reasoner_config, observer)
            .map_err(|e| ServiceError::Setup(format!("preparing the Reasoner: {e}")))?,
        Err(e) => {
            tracing::error!(
                "the language model {} did not load ({e}); verdicts come from the evidence alone and are marked fallback",
                path.display()
            );
            Reasoner::without_model(Some(understanding), reasoner_config, observer)
        }
    };
    Ok(reasoner)
}

// Kept whole: the service's event loop: its inputs, state and outputs are named in one place.
pub fn run(config: &StackConfig) -> Result<(), ServiceError> {
    let ipc = Ipc::open("ar-reasoner", &config.ipc_settings())?;
    // A reader: the Actor is the one process each scene wakes; the Reasoner looks every
    // 10 ms, which is as often as scenes come and far more often than it is free.
    let scenes = ipc.reader::<SceneFrame>()?;
    let instructions = ipc.reader::<HvInstruction>()?;
    let mut verdicts = ipc.publisher::<ReasonerVerdict>()?;
    let mut supervision = Supervision::new("reasoner");
    let loading = Instant::now();
    let mut reasoner = load(config)?;
    supervision.ready(&format!(
        "{} loaded in {:.1} s",
        reasoner.model_tag(),
        loading.elapsed().as_secs_f64()
    ));
    let observe_period_ns = config.reasoner.observe_period_ms * 1_000_000;
    let words_max_age_ns = config.perception.words_max_age_ms * 1_000_000;
    // What each human said and when (read by the Reasoner itself when it reasons).
    let mut said = intent::HeardWords::default();
    let mut previous: Option<Verdict> = None;
    let mut last_observed_ns: Option<u64> = None;
    let mut last_scene_at = Instant::now();
    let (mut calls, mut fallbacks, mut last_ms) = (0u64, 0u64, 0.0f64);
    while !ipc.termination_requested() {
        if !ipc.sleep(SCENE_CHECK_PERIOD) {
            break;
        }
        instructions.drain(|i| {
            if let Ok(text) = i.text.as_str() {
                said.hear(i.vehicle_id, text, Some(i.spoken_at_ns), |_| None);
            }
        })?;
        let received_ns = monotonic_ns();
        said.forget_said_before(received_ns.saturating_sub(words_max_age_ns));
        let mut newest: Option<SceneFrame> = None;
        let arrived = scenes.drain(|scene| {
            let due = last_observed_ns
                .is_none_or(|t| scene.header.stamp_ns.saturating_sub(t) >= observe_period_ns);
            if due && reasoner.observe(&scene).is_ok() {
                last_observed_ns = Some(scene.header.stamp_ns);
                newest = Some(scene);
            }
        })?;
        if arrived > 0 {
            last_scene_at = Instant::now();
        } else if last_scene_at.elapsed() > ENCOUNTER_GAP && last_observed_ns.is_some() {
            reasoner.reset();
            said.clear();
            previous = None;
            last_observed_ns = None;
            tracing::info!("no scene for {ENCOUNTER_GAP:?}: encounter over, evidence forgotten");
        }
        if let Some(scene) = newest
            && let Some((_, hv)) = world_model::opponent_of(&scene)
        {
            let (words, _) = said.of(hv);
            match reasoner.reason(hv, words, previous.as_ref()) {
                Ok(verdict) => {
                    calls += 1;
                    fallbacks += u64::from(verdict.fallback.is_some());
                    last_ms = verdict.latency.total_ns as f64 / 1e6;
                    let mut payload = verdict.to_payload();
                    payload.answered_scene_sequence = scene.header.sequence;
                    payload.header.continue_from(
                        &scene.header,
                        (HopStage::ReasonerReceived, received_ns),
                        HopStage::VerdictPublished,
                    );
                    verdicts.send(payload)?;
                    previous = Some(verdict);
                }
                Err(e) => tracing::warn!("reasoning about human {hv}: {e}"),
            }
        }
        if supervision.tick() {
            let last = previous.as_ref().map_or_else(
                || "no verdict yet".to_string(),
                |v| {
                    format!(
                        "human {}: {} {} -> {} \"{}\"",
                        v.hv_vehicle_id, v.style, v.intent, v.action, v.ehmi
                    )
                },
            );
            supervision.status(&format!(
                "{calls} verdicts ({fallbacks} fallback), last {last_ms:.0} ms; {last}"
            ));
        }
    }
    supervision.stopping();
    Ok(())
}
