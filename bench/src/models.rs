//! `bench embedder` and `bench llm`: the default models' speed on this CPU.

use crate::Result;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The system message of the long prompt `bench llm` times.
const BENCH_SYSTEM: &str = "You are the reasoning module of an autonomous vehicle.";

/// What `bench embedder` measures.
#[derive(Clone, Debug)]
pub struct EmbedderOptions {
    /// The model cache (default: the fetch cache).
    pub dir: Option<PathBuf>,
    pub repeats: usize,
}

/// What `bench llm` measures.
#[derive(Clone, Debug)]
pub struct LlmOptions {
    /// A llama, qwen2 or gemma3 GGUF (default: the fetched SmolLM2-135M-Instruct).
    pub model: Option<PathBuf>,
    pub decode_tokens: usize,
    /// Also run llama.cpp on the same files, ids and threads.
    pub against_llama_cpp: Option<crate::llama_cpp::SideBySide>,
}

pub fn run_embedder(args: &EmbedderOptions, out: &mut dyn Write) -> Result<()> {
    let dir = args
        .dir
        .clone()
        .unwrap_or_else(model_fetch::default_cache_dir)
        .join("all-MiniLM-L6-v2");
    let t = Instant::now();
    let embedder = embedder::Embedder::load(&dir)?;
    let load_s = t.elapsed().as_secs_f64();
    let sentences: Vec<String> = sim::speech::REFERENCE_RUSH_PHRASES
        .iter()
        .chain(&sim::speech::REFERENCE_YIELD_PHRASES)
        .map(|s| format!("The other driver intends to yield. The other driver is general. The other driver said: {s}. The AV displays: I will go first."))
        .collect();
    let mut single = Vec::with_capacity(args.repeats);
    for i in 0..args.repeats {
        let t = Instant::now();
        embedder.embed_one(&sentences[i % sentences.len()])?;
        single.push(t.elapsed().as_secs_f64());
    }
    let batch: Vec<&str> = (0..32)
        .map(|i| sentences[i % sentences.len()].as_str())
        .collect();
    let rounds = (args.repeats / 10).max(3);
    let t = Instant::now();
    for _ in 0..rounds {
        embedder.embed(&batch)?;
    }
    let per_sentence_ms = 1e3 * t.elapsed().as_secs_f64() / (rounds * batch.len()) as f64;
    writeln!(
        out,
        "all-MiniLM-L6-v2 on candle, CPU, {} thread(s) available, experience sentences of ~30 tokens",
        rayon::current_num_threads()
    )?;
    writeln!(
        out,
        "| load (s) | one sentence p50 (ms) | one sentence p99 (ms) | per sentence in batches of 32 (ms) |"
    )?;
    writeln!(out, "|---|---|---|---|")?;
    writeln!(
        out,
        "| {load_s:.2} | {:.2} | {:.2} | {per_sentence_ms:.2} |",
        crate::retrieval::percentile_us(&mut single, 0.5) / 1e3,
        crate::retrieval::percentile_us(&mut single, 0.99) / 1e3
    )?;
    Ok(())
}

pub fn run_llm(args: &LlmOptions, out: &mut dyn Write) -> Result<()> {
    use llm::WeightFormat;
    let path = args
        .model
        .clone()
        .unwrap_or_else(reasoner::loader::default_model_path);
    let scene = "The AV is 24 m from the conflict point at 6.5 m/s. The other vehicle is 18 m from it at 8.9 m/s and arrives 1.2 s earlier. Over the last 3 s it accelerated and never braked. It said: I will go first.";
    let long_user = format!(
        "{scene} {scene} {scene} {scene} {scene} {scene} What does the other driver intend?"
    );
    writeln!(
        out,
        "LLM speed on this CPU ({} threads), model {}",
        rayon::current_num_threads(),
        path.display()
    )?;
    writeln!(
        out,
        "| weights | load (s) | prompt tokens | prefill (s) | prefill tok/s | decode tok/s | greedy answer |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|")?;
    for (label, format) in [
        ("as shipped", WeightFormat::AsShipped),
        ("re-quantized to Q8_0 at load", WeightFormat::Q8_0),
        ("expanded to f32 at load", WeightFormat::F32),
    ] {
        write_format_row(&path, label, format, &long_user, args.decode_tokens, out)?;
    }
    write_prefix_cache_timing(&path, scene, out)?;
    if let Some(side_by_side) = &args.against_llama_cpp {
        writeln!(out)?;
        let prompt = llm::Llm::load_with(&path, WeightFormat::AsShipped)?
            .template()
            .prompt(BENCH_SYSTEM, &long_user)
            .map_err(llm::LlmError::from)?;
        crate::llama_cpp::run_side_by_side(&path, &prompt, side_by_side, out)?;
    }
    Ok(())
}

/// Loads the model in `format`, times a long prompt's prefill (median of 3) and a short
/// greedy answer of up to `decode_tokens`, and writes the table row for it.
fn write_format_row(
    path: &Path,
    label: &str,
    format: llm::WeightFormat,
    long_user: &str,
    decode_tokens: usize,
    out: &mut dyn Write,
) -> Result<()> {
    use llm::Llm;
    let t = Instant::now();
    let llm = Llm::load_with(path, format)?;
    let load_s = t.elapsed().as_secs_f64();
    let prompt = llm
        .template()
        .prompt(BENCH_SYSTEM, long_user)
        .map_err(llm::LlmError::from)?;
    let ids = llm.encode(&prompt)?;
    let mut prefill = Vec::new();
    for _ in 0..3 {
        let t = Instant::now();
        llm.prefill(&ids)?;
        prefill.push(t.elapsed().as_secs_f64());
    }
    prefill.sort_by(f64::total_cmp);
    let short = llm
        .template()
        .prompt(
            "You are a careful driver.",
            "A car on your right says: I will go first. What do you do?",
        )
        .map_err(llm::LlmError::from)?;
    let t = Instant::now();
    let answer = llm.generate(&short, decode_tokens)?;
    let total = t.elapsed().as_secs_f64();
    let produced = llm.encode(&answer)?.len().max(1);
    // Decode rate net of the short prompt's prefill, measured separately.
    let short_ids_vec = llm.encode(&short)?;
    let t = Instant::now();
    llm.prefill(&short_ids_vec)?;
    let short_prefill = t.elapsed().as_secs_f64();
    let decode_rate = produced as f64 / (total - short_prefill).max(1e-6);
    writeln!(
        out,
        "| {label} | {load_s:.2} | {} | {:.2} | {:.0} | {decode_rate:.0} | {:?} |",
        ids.len(),
        prefill[1],
        ids.len() as f64 / prefill[1],
        answer.replace('\n', " ")
    )?;
    Ok(())
}

/// Times a question on a cached instructions prefix against the whole prompt (Q8_0, medians
/// of 5) and writes the comparison line.
fn write_prefix_cache_timing(path: &Path, scene: &str, out: &mut dyn Write) -> Result<()> {
    use llm::{Llm, WeightFormat};
    // The Reasoner's fixed instructions are a prefix: computed once, reused per question.
    let llm = Llm::load_with(path, WeightFormat::Q8_0)?;
    let system = format!(
        "You are the reasoning module of an autonomous vehicle. {scene} {scene} {scene} {scene} {scene}"
    );
    let full = llm
        .template()
        .prompt(
            &system,
            "The other driver said: I will yield. What does it intend?",
        )
        .map_err(llm::LlmError::from)?;
    let split = full.rfind("The other driver said").unwrap_or(full.len());
    let (prefix, question) = full.split_at(split);
    let cache = llm.cache_prefix(prefix)?;
    let mut whole = Vec::new();
    let mut cached = Vec::new();
    for _ in 0..5 {
        let t = Instant::now();
        llm.logits(&full)?;
        whole.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        llm.logits_after(&cache, question)?;
        cached.push(t.elapsed().as_secs_f64());
    }
    whole.sort_by(f64::total_cmp);
    cached.sort_by(f64::total_cmp);
    writeln!(
        out,
        "\nprefix cache (Q8_0): {}-token prefix, {}-token question: whole prompt {:.0} ms, question on the cached prefix {:.0} ms (medians of 5)",
        cache.tokens(),
        llm.encode(question)?.len(),
        whole[2] * 1e3,
        cached[2] * 1e3
    )?;
    Ok(())
}
