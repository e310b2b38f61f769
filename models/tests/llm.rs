//! The default SmolLM2-135M-Instruct GGUF (installed by `actor-reasoner models fetch`): its
//! tokenizer, chat template and greedy decoding; bad files.

mod common;
use common::model_path;

use models::llm::{ChatTemplate, Llm, LlmError};

#[test]
fn tokenizer_round_trips_and_knows_its_ids() {
    let llm = Llm::load(&model_path()).expect("loads");
    assert_eq!(llm.template(), ChatTemplate::ChatMl);
    assert_eq!(llm.encode("Hello world").expect("encode"), vec![19556, 905]);
    let markup = llm
        .encode("<|im_start|>user\nHi<|im_end|>")
        .expect("encode");
    assert_eq!(
        markup[0], 1,
        "<|im_start|> is one special token: {markup:?}"
    );
    assert_eq!(
        *markup.last().expect("ids"),
        2,
        "<|im_end|> is one special token: {markup:?}"
    );
    for text in [
        "Hello world",
        "  two spaces, a\ttab\nand a newline",
        "digits 1234567890 and 3.14",
        "accents: après, déjà, Straße; emoji 🚗🚦",
        "<|im_start|>assistant\nI will go first<|im_end|>",
    ] {
        let ids = llm.encode(text).expect("encode");
        let back = llm.tokenizer().decode(&ids, false).expect("decode");
        assert_eq!(back, text, "{ids:?}");
    }
    // Digits are split one by one.
    assert_eq!(llm.encode("2026").expect("encode").len(), 4);
}

#[test]
fn greedy_decoding_is_deterministic_and_stops_at_end_of_turn() {
    let mut llm = Llm::load(&model_path()).expect("loads");
    let prompt = llm.template().prompt(
        "You are a careful driver.",
        "A car on your right says: I will go first. Answer in one short sentence: what do you do?",
    );
    let a = llm.generate(&prompt, 24).expect("generate");
    let b = llm.generate(&prompt, 24).expect("generate");
    eprintln!("SmolLM2 answered: {a:?}");
    assert_eq!(a, b, "greedy decoding must be deterministic");
    assert!(!a.trim().is_empty());
    assert!(!a.contains("<|im_end|>") && !a.contains("<|im_start|>"));
}

#[test]
fn bad_files_are_clear_errors() {
    let dir = std::env::temp_dir().join(format!("ar-llm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let missing = dir.join("absent.gguf");
    let err = Llm::load(&missing).expect_err("missing");
    assert!(
        matches!(err, LlmError::File { .. }) && err.to_string().contains("absent.gguf"),
        "{err}"
    );
    let text = dir.join("text.gguf");
    std::fs::write(&text, "definitely not a model").expect("write");
    let err = Llm::load(&text).expect_err("not gguf");
    assert!(
        matches!(err, LlmError::BadModel { .. }) && err.to_string().contains("text.gguf"),
        "{err}"
    );
    // A well-formed GGUF of another architecture.
    let other = dir.join("gpt2.gguf");
    {
        use candle_core::quantized::gguf_file::{Value, write};
        let mut f = std::fs::File::create(&other).expect("create");
        write(
            &mut f,
            &[("general.architecture", &Value::String("gpt2".into()))],
            &[],
        )
        .expect("write gguf");
    }
    let err = Llm::load(&other).expect_err("not llama");
    assert!(
        matches!(err, LlmError::Architecture { .. }) && err.to_string().contains("\"gpt2\""),
        "{err}"
    );
    // A truncated copy of the real file: the header survives, the weights do not.
    let real = std::fs::read(model_path()).expect("read");
    let truncated = dir.join("truncated.gguf");
    std::fs::write(&truncated, &real[..real.len() / 3]).expect("write");
    let err = Llm::load(&truncated).expect_err("truncated");
    assert!(
        matches!(err, LlmError::BadModel { .. }) && err.to_string().contains("truncated.gguf"),
        "{err}"
    );
}

/// candle 0.11 quantizes activations row by row and takes different kernels for one-token and
/// many-token steps, so a cached prefix (or token-by-token decoding) is not bit-identical to one
/// pass over the whole prompt (deps-notes said it was): measured 0.57 of logits up to 33. The
/// test bounds that noise and checks that the cache is reusable.
#[test]
fn a_cached_prefix_answers_like_the_whole_prompt_within_quantization_noise() {
    let mut llm = Llm::load(&model_path()).expect("loads");
    let template = llm.template();
    let full = template.prompt(
        "You are the reasoning module of an autonomous vehicle at an intersection.",
        "The other driver said: I will yield. Who goes first?",
    );
    let split = full.find("The other driver said").expect("split point");
    let (prefix, suffix) = full.split_at(split);
    assert_eq!(
        [
            llm.encode(prefix).expect("ids"),
            llm.encode(suffix).expect("ids")
        ]
        .concat(),
        llm.encode(&full).expect("ids"),
        "the split must fall on a token boundary"
    );
    let cache = llm.cache_prefix(prefix).expect("prefix");
    let direct = llm.logits(&full).expect("logits");
    let cached = llm.logits_after(&cache, suffix).expect("logits");
    let stepwise = llm.logits_after_stepwise(&cache, suffix).expect("logits");
    let diff = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max)
    };
    let scale = direct.iter().map(|a| a.abs()).fold(0.0f32, f32::max);
    eprintln!(
        "max |logit difference| from the whole prompt: cached prefix {}, token by token {} (logits up to {scale})",
        diff(&direct, &cached),
        diff(&direct, &stepwise)
    );
    assert!(diff(&direct, &cached) < 0.05 * scale);
    assert!(diff(&direct, &stepwise) < 0.05 * scale);
    let argmax = |v: &[f32]| {
        v.iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i)
    };
    assert_eq!(argmax(&direct), argmax(&cached), "the next token agrees");
    let after = llm.generate_after(&cache, suffix, 16).expect("generate");
    let _other = llm
        .generate_after(&cache, "The other driver said: I will go first. Who goes first?<|im_end|>\n<|im_start|>assistant\n", 16)
        .expect("generate");
    assert_eq!(
        llm.generate_after(&cache, suffix, 16).expect("generate"),
        after,
        "the cache is reusable"
    );
}

#[test]
fn options_are_scored_by_the_model() {
    let mut llm = Llm::load(&model_path()).expect("loads");
    let prompt = llm
        .template()
        .prompt("Answer with one word.", "Is the sky blue or green?");
    let cache = llm.cache_prefix(&prompt).expect("prefix");
    let scores = llm
        .score_options(
            &cache,
            "The sky is",
            &[" blue", " green", " purple elephant"],
        )
        .expect("scores");
    eprintln!("log-probabilities: {scores:?}");
    assert!(scores.iter().all(|s| s.is_finite() && *s < 0.0));
    assert!(scores[0] > scores[1] && scores[1] > scores[2], "{scores:?}");
    // Scoring is deterministic and leaves the cache untouched.
    assert_eq!(
        llm.score_options(
            &cache,
            "The sky is",
            &[" blue", " green", " purple elephant"]
        )
        .expect("scores"),
        scores
    );
}
