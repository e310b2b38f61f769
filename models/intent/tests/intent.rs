//! The instruction corpus and the intent model on the real embedder.

use embedder::Embedder;
use intent::{
    DEFAULT_CORPUS, InstructionIntent, IntentError, IntentModel, IntentScore, IntentTraining,
    parse_corpus,
};
use model_fetch::{MINILM_DIR, default_cache_dir};

fn embedder() -> Embedder {
    Embedder::load(&default_cache_dir().join(MINILM_DIR))
        .expect("the embedder is installed: run `cargo run --release -- models fetch` first")
}

#[test]
fn the_corpus_is_large_varied_and_split() {
    let corpus = parse_corpus(DEFAULT_CORPUS).expect("parses");
    assert!(corpus.len() >= 300, "{} phrases", corpus.len());
    let held = corpus.iter().filter(|p| p.held_out).count();
    assert!(
        held * 5 >= corpus.len(),
        "held out {held} of {}",
        corpus.len()
    );
    for class in InstructionIntent::ALL {
        for held_out in [false, true] {
            let n = corpus
                .iter()
                .filter(|p| p.intent == class && p.held_out == held_out)
                .count();
            assert!(n >= 20, "{class:?} held_out={held_out}: {n} phrases");
        }
    }
    let mut texts: Vec<String> = corpus.iter().map(|p| p.text.to_lowercase()).collect();
    texts.sort();
    texts.dedup();
    assert_eq!(texts.len(), corpus.len(), "no phrase twice");
    // The idioms whose keywords mislead are in, with the right labels.
    for (text, intent) in [
        ("Go ahead", InstructionIntent::Yield),
        ("After you", InstructionIntent::Yield),
        ("Not stopping, sorry", InstructionIntent::Rush),
        ("I'm going home", InstructionIntent::Unclear),
    ] {
        assert!(
            corpus.iter().any(|p| p.text == text && p.intent == intent),
            "{text:?} as {intent:?}"
        );
    }
}

#[test]
fn corpus_errors_name_the_line() {
    for (text, needle) in [
        ("rush\ttrain\tok\nshout\ttrain\tno", "line 2"),
        ("rush\tsometimes\tgo", "neither train nor heldout"),
        ("rush train go", "expected intent<TAB>split<TAB>text"),
        ("yield\ttrain\t   ", "empty phrase"),
    ] {
        let e = parse_corpus(text).expect_err(text).to_string();
        assert!(e.contains(needle), "{e}");
    }
    let only_rush = parse_corpus("rush\ttrain\tI go\n").expect("parses");
    let e = IntentModel::train(&embedder(), &only_rush, &IntentTraining::default())
        .expect_err("two classes missing");
    assert!(matches!(e, IntentError::MissingClass(_)), "{e}");
}

#[test]
fn the_model_reads_held_out_paraphrases_far_better_than_the_nearest_reference_sentence() {
    let embedder = embedder();
    let corpus = parse_corpus(DEFAULT_CORPUS).expect("parses");
    let model = IntentModel::train(&embedder, &corpus, &IntentTraining::default()).expect("trains");
    // Reproducible: training is deterministic.
    let again = IntentModel::train(&embedder, &corpus, &IntentTraining::default()).expect("trains");
    assert!(model == again, "two trainings on the same corpus differ");
    let held: Vec<_> = corpus.iter().filter(|p| p.held_out).collect();
    let mut score = IntentScore::default();
    for p in &held {
        score.add(
            p.intent,
            model.read(&embedder, &p.text).expect("reads").intent,
        );
    }
    // Measured 95.5 % on 246 held-out phrases, 4 reversed (docs/INSTRUCTIONS.md; 98.0 % on
    // the 198 before the colloquial batch); the nearest reference sentence gets 35 %.
    assert!(
        score.accuracy() >= 0.95,
        "held-out accuracy {:.3}",
        score.accuracy()
    );
    assert!(
        score.reversed * 25 <= score.total,
        "{} of {} read as the opposite intent",
        score.reversed,
        score.total
    );
    // The reference's humans say its ten sentences verbatim: each is read as what it means
    // ("I will faster", "I will slower" and "I will decelerate" were once read as unclear).
    for (phrases, intent) in [
        (sim::speech::REFERENCE_RUSH_PHRASES, InstructionIntent::Rush),
        (
            sim::speech::REFERENCE_YIELD_PHRASES,
            InstructionIntent::Yield,
        ),
    ] {
        for text in phrases {
            let read = model.read(&embedder, text).expect("reads").intent;
            assert_eq!(read, intent, "{text:?}");
        }
    }
    // Confidence is a probability; below the threshold the answer is unclear.
    for text in ["after you", "I'm not stopping", "nice weather"] {
        let r = model.read(&embedder, text).expect("reads");
        assert!((r.probabilities.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        if r.confidence < model.threshold {
            assert_eq!(r.intent, InstructionIntent::Unclear);
        }
    }
}

#[test]
fn a_saved_model_loads_back_and_a_bad_file_is_a_clear_error() {
    let embedder = embedder();
    let corpus = parse_corpus(DEFAULT_CORPUS).expect("parses");
    let model = IntentModel::train(
        &embedder,
        &corpus,
        &IntentTraining {
            epochs: 50,
            ..IntentTraining::default()
        },
    )
    .expect("trains");
    let dir = std::env::temp_dir().join(format!("ar-intent-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let path = dir.join("intent.json");
    model.save(&path).expect("saves");
    let loaded = IntentModel::load(&path, embedder.dim()).expect("loads");
    // JSON keeps every weight to the last few ulps: the readings are the same.
    for text in ["after you", "I'm going first", "hello"] {
        let (a, b) = (
            model.read(&embedder, text).expect("reads"),
            loaded.read(&embedder, text).expect("reads"),
        );
        assert_eq!(a.intent, b.intent, "{text}");
        for k in 0..3 {
            assert!(
                (a.probabilities[k] - b.probabilities[k]).abs() < 1e-9,
                "{text}"
            );
        }
    }
    let e = IntentModel::load(&path, 128).expect_err("wrong embedder size");
    assert!(e.to_string().contains("do not fit a 128-d embedder"), "{e}");
    std::fs::write(&path, "{\"embedding_dim\": 384").expect("write");
    let e = IntentModel::load(&path, embedder.dim()).expect_err("truncated");
    assert!(e.to_string().contains("intent.json"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
