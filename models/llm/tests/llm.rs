//! The default SmolLM2-135M-Instruct GGUF (installed by `actor-reasoner models fetch`): its
//! tokenizer, chat template and greedy decoding; bad files.

use llm::{Llm, LlmError, WeightFormat};

#[test]
fn tokenizer_round_trips_and_knows_its_ids() {
    let llm = Llm::load(&model_path()).expect("loads");
    assert_eq!(llm.template().end_of_turn(), "<|im_end|>");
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
    let llm = Llm::load(&model_path()).expect("loads");
    let prompt = llm.template().prompt(
        "You are a careful driver.",
        "A car on your right says: I will go first. Answer in one short sentence: what do you do?",
    ).expect("renders");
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
    // A header claiming an alignment of 0 (candle divides by it).
    let unaligned = dir.join("alignment-zero.gguf");
    {
        use candle_core::quantized::gguf_file::{Value, write};
        let mut f = std::fs::File::create(&unaligned).expect("create");
        write(
            &mut f,
            &[
                ("general.architecture", &Value::String("llama".into())),
                ("general.alignment", &Value::U32(0)),
            ],
            &[],
        )
        .expect("write gguf");
    }
    let err = Llm::load(&unaligned).expect_err("alignment 0");
    assert!(
        matches!(err, LlmError::BadModel { .. })
            && err.to_string().contains("alignment-zero.gguf")
            && err.to_string().contains("general.alignment is 0"),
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

/// On Q8_0 weights (`Llm::load`) every product is computed row by row and the attention in
/// the same order however the prompt is fed, so a cached prefix and token-by-token decoding
/// give exactly the whole prompt's logits. (With candle 0.11's kernels for one-token and
/// many-token steps and its batched attention they differed by 0.57 of logits up to 33.)
#[test]
fn a_cached_prefix_answers_exactly_like_the_whole_prompt() {
    let llm = Llm::load(&model_path()).expect("loads");
    let template = llm.template();
    let full = template
        .prompt(
            "You are the reasoning module of an autonomous vehicle at an intersection.",
            "The other driver said: I will yield. Who goes first?",
        )
        .expect("renders");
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
    assert_eq!(diff(&direct, &cached), 0.0);
    assert_eq!(diff(&direct, &stepwise), 0.0);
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
    let llm = Llm::load(&model_path()).expect("loads");
    let prompt = llm
        .template()
        .prompt("Answer with one word.", "Is the sky blue or green?")
        .expect("renders");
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

/// Our forward pass (llm::Llama) against candle's own quantized_llama on the same file
/// and weights: an independent implementation of the same architecture.
#[test]
fn the_forward_pass_matches_candles_llama() {
    use candle_core::quantized::gguf_file;
    use candle_core::{Device, Tensor};
    use candle_transformers::models::quantized_llama::ModelWeights;
    let path = model_path();
    let read = || {
        let mut file = std::fs::File::open(&path).expect("opens");
        let content = gguf_file::Content::read(&mut file).expect("gguf");
        (content, file)
    };
    let (content, mut file) = read();
    let ours =
        llm::Transformer::from_gguf(&content, &mut file, llm::Architecture::Llama, &Device::Cpu)
            .expect("ours");
    let (content, mut file) = read();
    let mut theirs = ModelWeights::from_gguf(content, &mut file, &Device::Cpu).expect("candle's");
    let llm = Llm::load_with(&path, WeightFormat::AsShipped).expect("loads");
    let ids = llm
        .encode("<|im_start|>user\nWho goes first at the roundabout?<|im_end|>\n<|im_start|>assistant\n")
        .expect("ids");
    let (head, tail) = ids.split_at(ids.len() - 3);
    let mut cache = llm::KvCache::default();
    ours.forward(head, &mut cache, 1).expect("prefix");
    let our_rows = ours.forward(tail, &mut cache, tail.len()).expect("rows");
    let input = Tensor::new(head, &Device::Cpu)
        .expect("t")
        .unsqueeze(0)
        .expect("t");
    theirs.forward(&input, 0).expect("prefix");
    for (k, id) in tail.iter().enumerate() {
        let input = Tensor::new(&[*id], &Device::Cpu)
            .expect("t")
            .unsqueeze(0)
            .expect("t");
        let reference: Vec<f32> = theirs
            .forward(&input, head.len() + k)
            .expect("step")
            .squeeze(0)
            .expect("row")
            .to_vec1()
            .expect("vec");
        let row: Vec<f32> = our_rows.get(k).expect("row").to_vec1().expect("vec");
        let scale = reference.iter().map(|x| x.abs()).fold(0.0f32, f32::max);
        let worst = row
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        eprintln!("position {k}: max |difference| {worst} (logits up to {scale})");
        assert!(
            worst < 0.05 * scale,
            "position {k}: {worst} against {scale}"
        );
        let top = |v: &[f32]| {
            v.iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .map(|(i, _)| i)
        };
        assert_eq!(
            top(&row),
            top(&reference),
            "position {k}: the next token agrees"
        );
    }
}

/// Drafts change how many passes greedy decoding takes, never what it writes.
#[test]
fn drafted_generation_writes_what_greedy_decoding_writes() {
    use llm::Stop;
    let llm = Llm::load(&model_path()).expect("loads");
    // On Q8_0 a batched pass and one-token steps compute the same numbers, so this would hold
    // on near-ties too; a confident continuation keeps the test about drafting.
    let cache = llm
        .cache_prefix(
            &llm.template()
                .prompt(
                    "You are a helpful assistant.",
                    "Count from one to twenty in words, separated by commas.",
                )
                .expect("renders"),
        )
        .expect("prefix");
    let opening = " one, two, three,";
    let plain = {
        let mut c = llm.continue_from(&cache);
        c.feed(opening).expect("feed");
        c.generate(12, Stop::EndOfLine).expect("greedy")
    };
    let plain_ids = llm.encode(&plain).expect("ids");
    assert!(plain_ids.len() >= 3, "a message of a few tokens: {plain:?}");
    let wrong = llm
        .encode(" Purple elephants are dancing tonight")
        .expect("ids");
    let mut half = plain_ids[..plain_ids.len() / 2].to_vec();
    half.extend(llm.encode(" banana").expect("ids"));
    for (name, drafts) in [
        ("the right draft", vec![plain_ids.clone()]),
        ("a wrong draft", vec![wrong.clone()]),
        ("a half-right draft", vec![half.clone()]),
        ("all three", vec![wrong, half, plain_ids.clone()]),
    ] {
        let mut c = llm.continue_from(&cache);
        c.feed(opening).expect("feed");
        let position = c.position();
        let (text, stats) = c
            .generate_drafted(12, Stop::EndOfLine, &drafts)
            .expect("drafted");
        eprintln!("{name}: {text:?} {stats:?}");
        assert_eq!(text, plain, "{name}");
        assert_eq!(
            c.position() - position,
            plain_ids.len(),
            "{name}: the context holds the message"
        );
        if name == "the right draft" {
            assert_eq!(stats.forward_passes, 1, "one pass checks the whole message");
            assert_eq!(stats.accepted_tokens, plain_ids.len() - 1);
        }
        // The same with the prompt's last words and the first draft in one pass.
        let mut c = llm.continue_from(&cache);
        let (text, stats) = c
            .feed_then_generate_drafted(
                &llm.encode(opening).expect("ids"),
                12,
                Stop::EndOfLine,
                &drafts,
            )
            .expect("drafted");
        assert_eq!(text, plain, "{name}, fed with the prompt");
        assert_eq!(
            c.position() - position,
            plain_ids.len(),
            "{name}, fed with the prompt"
        );
        if name == "the right draft" {
            assert_eq!(
                stats.forward_passes, 0,
                "the prompt's pass checked the whole message"
            );
        }
    }
}

/// The fetched SmolLM2 GGUF; fails loudly (never skips) when it is missing.
fn model_path() -> std::path::PathBuf {
    model_fetch::installed(&model_fetch::SMOLLM2_GGUF).unwrap_or_else(|e| panic!("{e}"))
}
