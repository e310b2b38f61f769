//! The Reasoner on the real default model, embedder and intent model (installed by
//! `actor-reasoner models fetch`): verdicts are always usable, in both modes; without a model
//! every verdict is a marked fallback.

use embedder::Embedder;
use intent::{IntentModel, IntentTraining, Understanding, parse_corpus};
use ipc_schema::mirror::ReasonerVerdictJson;
use ipc_schema::{HvIntent, MetaAction, ReasonerVerdict};
use llm::{Llm, WeightFormat};
use model_fetch::{MINILM_DIR, default_cache_dir};
use reasoner::ObserverConfig;
use reasoner::cases::{LABELLED_SCENES, SceneCase, parse_cases};
use reasoner::fusion::{ActionSource, StyleSource};
use reasoner::prompt::MessageKind;
use reasoner::{Reasoner, ReasonerConfig, ReasonerMode, Verdict, message_contradiction};
use std::sync::OnceLock;

fn embedder() -> Embedder {
    Embedder::load(&default_cache_dir().join(MINILM_DIR))
        .expect("the embedder is installed: run `cargo run --release -- models fetch` first")
}

/// Trained once for all tests of this file (a few seconds).
fn intent_model() -> IntentModel {
    static MODEL: OnceLock<IntentModel> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            let corpus = parse_corpus(intent::DEFAULT_CORPUS).expect("corpus parses");
            IntentModel::train(&embedder(), &corpus, &IntentTraining::default()).expect("trains")
        })
        .clone()
}

fn understanding() -> Understanding {
    Understanding {
        embedder: embedder(),
        model: intent_model(),
    }
}

fn reasoner(mode: ReasonerMode) -> Reasoner {
    reasoner_with(
        ReasonerConfig {
            mode,
            ..ReasonerConfig::default()
        },
        WeightFormat::Q8_0,
    )
}

fn reasoner_with(config: ReasonerConfig, format: WeightFormat) -> Reasoner {
    let llm = Llm::load_with(&model_path(), format).expect("model loads");
    Reasoner::new(
        llm,
        Some(understanding()),
        config,
        ObserverConfig::default(),
    )
    .expect("prefix computes")
}

fn cases() -> Vec<SceneCase> {
    parse_cases(LABELLED_SCENES).expect("labelled scenes parse")
}

fn verdict_on(r: &mut Reasoner, case: &SceneCase, previous: Option<&Verdict>) -> Verdict {
    r.reset();
    let frames = case.frames();
    let (last, history) = frames.split_last().expect("frames");
    for f in history {
        r.observe(f).expect("observe");
    }
    r.reason_on(last, None, case.instruction.as_deref(), previous)
        .expect("a verdict")
}

fn assert_usable(v: &Verdict, case: &SceneCase) {
    let words = v.ehmi.split_whitespace().count();
    assert!(
        (1..=8).contains(&words),
        "{}: eHMI {:?} has {words} words",
        case.id,
        v.ehmi
    );
    assert!(
        !v.ehmi.chars().any(char::is_control),
        "{}: {:?}",
        case.id,
        v.ehmi
    );
    assert!(!v.model_tag.is_empty());
    assert_eq!(
        v.hv_vehicle_id, 1,
        "{}: the only human is the opponent",
        case.id
    );
    // The shared-memory payload carries the same answer and survives its JSON mirror.
    let payload: ReasonerVerdict = v.to_payload();
    assert_eq!(payload.intent().expect("intent code"), v.intent);
    assert_eq!(payload.style().expect("style code"), v.style);
    assert_eq!(payload.av_action().expect("action code"), v.action);
    assert_eq!(payload.is_fallback(), v.is_fallback());
    let json = ReasonerVerdictJson::try_from(&payload).expect("mirror");
    let back = ReasonerVerdict::try_from(&json).expect("back");
    assert_eq!(back, payload);
    // The display never says the opposite of the decision about who passes first.
    assert_eq!(
        message_contradiction(&v.ehmi, MessageKind::of(v.intent, v.action)),
        None,
        "{}",
        case.id
    );
    // Never FASTER into a human confidently going first.
    if v.intent == HvIntent::Rush && v.rush_probability >= 0.7 {
        assert_ne!(v.action, MetaAction::Faster, "{}: {v:?}", case.id);
    }
}

#[test]
fn deployment_verdicts_are_well_formed_and_reuse_the_message() {
    let mut r = reasoner(ReasonerMode::Deployment);
    let all = cases();
    for case in all.iter().take(6) {
        let v = verdict_on(&mut r, case, None);
        assert_usable(&v, case);
        assert_eq!(v.mode, ReasonerMode::Deployment);
        assert!(!v.ehmi_reused, "no previous verdict to reuse");
        assert!(
            v.latency.prefill_ns > 0 && v.latency.prompt_tokens > 0,
            "{:?}",
            v.latency
        );
        assert!(v.latency.total_ns >= v.latency.prefill_ns + v.latency.decode_ns);
        // The small default model carries no weight: the evidence decides the style.
        assert!(
            matches!(v.style_source, StyleSource::Observer | StyleSource::Default),
            "{:?}",
            v.style_source
        );
        // Asking again with this verdict as the previous one keeps its (model-written) message.
        if !v.is_fallback() {
            let frames = case.frames();
            let again = r
                .reason_on(
                    frames.last().expect("frame"),
                    None,
                    case.instruction.as_deref(),
                    Some(&v),
                )
                .expect("a verdict");
            if (again.intent, again.style, again.action) == (v.intent, v.style, v.action) {
                assert!(again.ehmi_reused);
                assert_eq!(again.ehmi, v.ehmi);
                assert_eq!(again.latency.prefill_ns, 0, "nothing asked of the model");
            }
        }
    }
}

/// Checking earlier messages as drafts changes how many passes a message takes, not what it
/// says. On Q8_0, the deployed format: a drafted token is checked in a batched pass, and the
/// int8 kernel and the attention compute a batched pass and one-token steps in the same
/// order, so even a near-tie falls the same way.
#[test]
fn drafted_messages_are_the_messages_greedy_decoding_writes() {
    let config = |draft_messages| ReasonerConfig {
        draft_messages,
        ..ReasonerConfig::default()
    };
    let mut drafted = reasoner_with(config(true), WeightFormat::Q8_0);
    let mut plain = reasoner_with(config(false), WeightFormat::Q8_0);
    let (mut passes_drafted, mut passes_plain) = (0, 0);
    for case in cases().iter().take(12) {
        let a = verdict_on(&mut drafted, case, None);
        let b = verdict_on(&mut plain, case, None);
        assert_usable(&a, case);
        assert_eq!(a.ehmi, b.ehmi, "{}", case.id);
        assert_eq!(
            a.llm.and_then(|l| l.ehmi_raw),
            b.llm.and_then(|l| l.ehmi_raw),
            "{}",
            case.id
        );
        assert_eq!(b.latency.drafted_tokens, 0);
        passes_drafted += a.latency.message_passes;
        passes_plain += b.latency.message_passes;
    }
    eprintln!(
        "forward passes after the prompt for 12 messages: {passes_drafted} with drafts, {passes_plain} without"
    );
    assert!(
        passes_drafted * 2 < passes_plain,
        "{passes_drafted} vs {passes_plain}"
    );
}

/// `--ehmi rule`: the rule's sentence for the action, no message decoded, and the same intent,
/// style and action as with the model's message.
#[test]
fn a_rule_ehmi_skips_the_message_and_changes_no_decision() {
    let config = |ehmi| ReasonerConfig {
        ehmi,
        ..ReasonerConfig::default()
    };
    let mut rule = reasoner_with(config(ipc_schema::EhmiSource::Rule), WeightFormat::Q8_0);
    let mut model = reasoner_with(config(ipc_schema::EhmiSource::Model), WeightFormat::Q8_0);
    for case in cases().iter().take(8) {
        let a = verdict_on(&mut rule, case, None);
        let b = verdict_on(&mut model, case, None);
        assert_eq!(
            (a.intent, a.style, a.action),
            (b.intent, b.style, b.action),
            "{}",
            case.id
        );
        assert_eq!(a.ehmi, a.action.rule_message(), "{}", case.id);
        assert_eq!(a.latency.decoded_tokens, 0, "{}", case.id);
        assert!(!a.is_fallback(), "{}", case.id);
    }
}

#[test]
fn training_verdicts_score_every_field_and_give_reasons() {
    let mut r = reasoner(ReasonerMode::Training);
    for case in cases().iter().take(2) {
        let v = verdict_on(&mut r, case, None);
        assert_usable(&v, case);
        let llm = v.llm.as_ref().expect("the model answered");
        for p in [
            llm.intent_probabilities
                .expect("intent scored")
                .iter()
                .sum::<f64>(),
            llm.style_probabilities
                .expect("style scored")
                .iter()
                .sum::<f64>(),
            llm.action_probabilities
                .expect("action scored")
                .iter()
                .sum::<f64>(),
        ] {
            assert!((p - 1.0).abs() < 1e-6, "option probabilities sum to {p}");
        }
        assert!(
            v.reasoning.as_deref().is_some_and(|t| !t.is_empty()),
            "training mode writes a reasoning line: {v:?}"
        );
        assert!(v.latency.decoded_tokens > 0);
    }
}

#[test]
fn without_a_model_every_verdict_is_a_marked_fallback_from_the_evidence() {
    let mut r = Reasoner::without_model(
        Some(understanding()),
        ReasonerConfig::default(),
        ObserverConfig::default(),
    );
    for case in cases() {
        let v = verdict_on(&mut r, &case, None);
        assert_usable(&v, &case);
        assert!(v.is_fallback());
        assert_eq!(v.action_source, ActionSource::Rule);
        assert_eq!(
            v.action,
            reasoner::fusion::scene_rule_action(v.intent, &v.evidence)
        );
        assert!(
            v.fallback
                .as_deref()
                .is_some_and(|w| w.contains("no language model"))
        );
    }
}

#[test]
fn clear_words_decide_the_intent_when_motion_is_silent() {
    let mut r = Reasoner::without_model(
        Some(understanding()),
        ReasonerConfig::default(),
        ObserverConfig::default(),
    );
    let mut case = cases()
        .into_iter()
        .find(|c| c.id == "int-03")
        .expect("int-03: level arrival, steady");
    // One frame: no motion evidence at all.
    case.hv.speeds_mps = vec![7.0];
    case.av.speeds_mps = vec![7.0];
    for (words, intent) in [
        ("I'm going first", HvIntent::Rush),
        ("after you", HvIntent::Yield),
    ] {
        case.instruction = Some(words.into());
        let v = verdict_on(&mut r, &case, None);
        assert!(v.evidence.motion.is_none());
        assert_eq!(v.intent, intent, "{words:?}: {v:?}");
    }
    case.instruction = None;
    let v = verdict_on(&mut r, &case, None);
    assert_eq!(v.intent, HvIntent::Unknown, "nothing to go on: {v:?}");
    assert_eq!(v.style_source, StyleSource::Default);
}

/// The fetched SmolLM2 GGUF; fails loudly (never skips) when it is missing.
fn model_path() -> std::path::PathBuf {
    model_fetch::installed(&model_fetch::SMOLLM2_GGUF).unwrap_or_else(|e| panic!("{e}"))
}
