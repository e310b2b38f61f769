//! The default SmolLM2-135M-Instruct GGUF (installed by `actor-reasoner models fetch`): its
//! tokenizer, chat template and greedy decoding; bad files.

use models::fetch::{FileState, SMOLLM2_GGUF, check, default_cache_dir};
use models::llm::{ChatTemplate, Llm, LlmError};

fn model_path() -> std::path::PathBuf {
    let dir = default_cache_dir();
    let state = check(&dir, &SMOLLM2_GGUF).expect("cache readable");
    assert_eq!(
        state,
        FileState::Present,
        "{} in {} is {state:?}: run `cargo run --release -- models fetch` first",
        SMOLLM2_GGUF.name,
        dir.display()
    );
    dir.join(SMOLLM2_GGUF.name)
}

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
