//! Gemma 3 270M (installed by `actor-reasoner models fetch`) against llama.cpp on the same
//! file: its SentencePiece tokenizer on the corpus, its gemma3 forward pass (sliding-window
//! layers included) on a 600-token prompt, expanded to f32; and the file as a model the
//! Reasoner can load.

mod common;

use candle_core::Device;
use candle_core::quantized::gguf_file;
use common::{json_ids as ids, json_logits};
use llm::{Architecture, KvCache, Llm, Transformer};
use std::path::PathBuf;

fn model_path() -> PathBuf {
    model_fetch::installed(&model_fetch::GEMMA3_270M_GGUF.whole).unwrap_or_else(|e| panic!("{e}"))
}

/// tests/data/gemma3-llama-cpp-ids.json: llama-cpp-python 0.3.38's ids for each corpus line
/// (scripts/llama-cpp-token-ids.py, as for SmolLM2).
#[test]
fn gemma3_sentencepiece_tokenizer_equals_llama_cpp() {
    common::assert_tokenizer_equals_llama_cpp(
        &model_path(),
        model_fetch::GEMMA3_270M_GGUF.whole.sha256,
        "gemma3-llama-cpp-ids.json",
    );
}

/// The largest difference between our logits and llama.cpp's at the golden rows (sampled
/// ids), against the largest magnitude; and whether the argmax agrees at each row.
fn against_llama_cpp(model: &Transformer, golden: &serde_json::Value) -> Vec<(usize, f32, bool)> {
    let prompt = ids(&golden["prompt"]);
    let sampled = ids(&golden["sampled_ids"]);
    let mut cache = KvCache::default();
    let mut fed = 0;
    let mut rows = Vec::new();
    for row in golden["rows"].as_array().expect("rows") {
        let position = row["position"].as_u64().expect("position") as usize;
        // Fed in pieces, so the last piece runs through the cache past the window.
        let logits = model
            .forward(&prompt[fed..=position], &mut cache, 1)
            .expect("forward")
            .squeeze(0)
            .expect("row")
            .to_vec1::<f32>()
            .expect("f32");
        fed = position + 1;
        let theirs = json_logits(row);
        let scale = theirs.iter().fold(0f32, |m, v| m.max(v.abs()));
        let difference = sampled
            .iter()
            .zip(&theirs)
            .fold(0f32, |m, (&id, t)| m.max((logits[id as usize] - t).abs()));
        let argmax = logits
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i as u64);
        rows.push((
            position,
            difference / scale,
            argmax == row["argmax"].as_u64(),
        ));
    }
    rows
}

/// The forward pass itself, without either runtime's quantized kernels: the shipped file
/// expanded to f32 (`llm::write_in_format`, the bytes whose SHA-256 the golden file records)
/// against llama.cpp on that same f32 file, at positions 0, 9 and 599 of ids 1000 + 37 i
/// (tests/data/gemma3-270m-f32-llama-cpp-logits.json, scripts/llama-cpp-logits.py F32.gguf
/// OUT 600): position 599 is past the sliding window of 512.
#[test]
fn gemma3_270m_expanded_to_f32_matches_llama_cpp() {
    let golden = common::golden_json("gemma3-270m-f32-llama-cpp-logits.json");
    let dir = common::scratch("gemma3-f32");
    let expanded = dir.join("gemma-3-270m-f32.gguf");
    llm::write_in_format(&model_path(), llm::WeightFormat::F32, &expanded).expect("expands");
    assert_eq!(
        golden["model_sha256"],
        common::sha256_hex(&expanded),
        "the f32 expansion is not the file llama.cpp read"
    );
    let mut file = std::fs::File::open(&expanded).expect("model");
    let content = gguf_file::Content::read(&mut file).expect("header");
    let model = Transformer::from_gguf(&content, &mut file, Architecture::Gemma3, &Device::Cpu)
        .expect("loads");
    for (position, difference, same_argmax) in against_llama_cpp(&model, &golden) {
        eprintln!(
            "f32, position {position}: largest difference {difference:.5} of the largest logit"
        );
        assert!(difference < 2e-3, "position {position}: {difference}");
        assert!(same_argmax, "position {position}: argmax");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn gemma3_270m_loads_renders_gemma_turns_and_decodes() {
    let model = Llm::load(&model_path()).expect("loads");
    let template = model.template();
    assert_eq!(template.end_of_turn(), "<end_of_turn>");
    let prompt = template
        .prompt("You drive a car.", "Who goes first at a stop sign?")
        .expect("renders");
    assert_eq!(
        prompt,
        "<bos><start_of_turn>user\nYou drive a car.\n\nWho goes first at a stop sign?<end_of_turn>\n<start_of_turn>model\n"
    );
    let ids = model.encode(&prompt).expect("encodes");
    assert_eq!(ids[0], 2, "<bos> is one token");
    let text = model.generate(&prompt, 16).expect("decodes");
    assert!(!text.trim().is_empty(), "{text:?}");
    eprintln!("Gemma 3 270M says {text:?}");
}

/// Decode steps past the window of 512 (positions split between a shared prefix and the
/// steps' own, chunks partly outside the window) give exactly the logits of the whole prompt
/// in one pass, on Q8_0 weights (every matrix on the int8 kernel, products row by row). On the
/// shipped Q4_K_M file they would not: candle 0.11.1 quantizes the activations of one row for
/// its Q6_K kernel and those of a batch for its repacked tiles differently, which alone moves
/// the logits by a few per cent.
#[test]
fn gemma3_decode_steps_past_the_window_equal_the_whole_prompt() {
    let dir = common::scratch("gemma3-steps");
    let requantized = dir.join("gemma-3-270m-q8_0.gguf");
    llm::write_in_format(&model_path(), llm::WeightFormat::Q8_0, &requantized).expect("writes");
    let mut file = std::fs::File::open(&requantized).expect("model");
    let content = gguf_file::Content::read(&mut file).expect("header");
    let model = Transformer::from_gguf(&content, &mut file, Architecture::Gemma3, &Device::Cpu)
        .expect("loads");
    let window = model.config().sliding_window.expect("gemma3 slides").window;
    let prompt: Vec<u32> = (0..window as u32 + 48).map(|i| 1000 + 37 * i).collect();
    let (head, steps) = prompt.split_at(prompt.len() - 20);
    let batched = model
        .forward(&prompt, &mut KvCache::default(), steps.len())
        .expect("batched")
        .to_vec2::<f32>()
        .expect("rows");
    let mut prefix = KvCache::default();
    model.forward(head, &mut prefix, 1).expect("head");
    prefix.share();
    let mut cache = prefix.clone();
    for (step, id) in steps.iter().enumerate() {
        let ours = model
            .forward(&[*id], &mut cache, 1)
            .expect("step")
            .squeeze(0)
            .expect("row")
            .to_vec1::<f32>()
            .expect("f32");
        let theirs = &batched[step];
        let scale = theirs.iter().fold(0f32, |m, v| m.max(v.abs()));
        let difference = ours
            .iter()
            .zip(theirs)
            .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            difference < 1e-3 * scale,
            "position {}: {difference} of {scale}",
            head.len() + step
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
