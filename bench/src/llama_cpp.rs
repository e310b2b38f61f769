//! `bench llm --against-llama-cpp`: our runtime and llama.cpp (llama-cpp-python, built by
//! scripts/llama-cpp-venv.sh) on the same GGUF bytes, token ids and threads, in one run, for
//! every weight format ours runs.

use crate::{EvalError, Result};
use llm::{Llm, WeightFormat};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// One runtime's figures on one file.
#[derive(Clone, Copy, Debug)]
struct Speed {
    prefill_tokens_per_s: f64,
    decode_tokens_per_s: f64,
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Ours on `file` (loaded as it is): the median prefill of `prompt` and the best greedy
/// decode of `decode_tokens` after it, over `repeats`; and the greedy ids.
fn time_ours(
    file: &Path,
    prompt: &[u32],
    decode_tokens: usize,
    repeats: usize,
) -> Result<(Speed, Vec<u32>)> {
    let llm = Llm::load_with(file, WeightFormat::AsShipped)?;
    let mut prefill = Vec::new();
    let mut decode = Vec::new();
    let mut greedy = Vec::new();
    for _ in 0..repeats {
        let mut continuation = llm.continue_fresh();
        let started = Instant::now();
        continuation.feed_ids(prompt)?;
        prefill.push(started.elapsed().as_secs_f64());
        let started = Instant::now();
        greedy = continuation.greedy_ids(decode_tokens)?;
        decode.push(started.elapsed().as_secs_f64());
    }
    let best_decode = decode.iter().copied().fold(f64::INFINITY, f64::min);
    Ok((
        Speed {
            prefill_tokens_per_s: prompt.len() as f64 / median(prefill),
            decode_tokens_per_s: decode_tokens as f64 / best_decode,
        },
        greedy,
    ))
}

/// llama.cpp on `file` through scripts/llama-cpp-bench.py.
/// llama.cpp's answer: its speed, its greedy ids, its version.
type LlamaCppRun = (Speed, Vec<u32>, String);

fn time_llama_cpp(
    options: &SideBySide,
    file: &Path,
    ids_file: &Path,
    prompt_tokens: usize,
) -> Result<LlamaCppRun> {
    let SideBySide {
        python,
        script,
        threads,
        decode_tokens,
        repeats,
    } = options;
    let command = format!(
        "{} {} {} {} {threads} {decode_tokens} {repeats}",
        python.display(),
        script.display(),
        file.display(),
        ids_file.display()
    );
    let output = Command::new(python)
        .arg(script)
        .arg(file)
        .arg(ids_file)
        .args([threads, decode_tokens, repeats].map(|n| n.to_string()))
        .output()
        .map_err(|e| {
            EvalError::Invalid(format!(
                "cannot run `{command}`: {e} (build llama.cpp with scripts/llama-cpp-venv.sh)"
            ))
        })?;
    if !output.status.success() {
        return Err(EvalError::Invalid(format!(
            "`{command}` failed: {}",
            String::from_utf8_lossy(&output.stderr).trim()
        )));
    }
    let answer: serde_json::Value = serde_json::from_slice(&output.stdout)?;
    let number = |key: &str| {
        answer[key]
            .as_f64()
            .filter(|v| *v > 0.0)
            .ok_or_else(|| EvalError::Invalid(format!("`{command}` gave no {key}")))
    };
    let (prefill_s, decode_s) = (number("prefill_s")?, number("decode_s")?);
    let greedy = answer["greedy_ids"]
        .as_array()
        .map(|ids| {
            ids.iter()
                .filter_map(|i| i.as_u64())
                .map(|i| i as u32)
                .collect()
        })
        .unwrap_or_default();
    let version = answer["llama_cpp_python"]
        .as_str()
        .unwrap_or("?")
        .to_string();
    Ok((
        Speed {
            prefill_tokens_per_s: prompt_tokens as f64 / prefill_s,
            decode_tokens_per_s: *decode_tokens as f64 / decode_s,
        },
        greedy,
        version,
    ))
}

/// How `bench llm --against-llama-cpp` runs.
#[derive(Clone, Debug)]
pub struct SideBySide {
    /// The Python of the virtual environment scripts/llama-cpp-venv.sh built.
    pub python: PathBuf,
    /// scripts/llama-cpp-bench.py.
    pub script: PathBuf,
    pub threads: usize,
    pub decode_tokens: usize,
    pub repeats: usize,
}

/// Every weight format ours runs, each written to its own GGUF file that both runtimes load,
/// timed on the same prompt ids; the table with the ratios ours / llama.cpp.
pub fn run_side_by_side(
    model: &Path,
    prompt_text: &str,
    options: &SideBySide,
    out: &mut dyn Write,
) -> Result<()> {
    let scratch = std::env::temp_dir().join(format!("ar-bench-llama-cpp-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).map_err(|e| EvalError::File {
        path: scratch.clone(),
        detail: e.to_string(),
    })?;
    let outcome = side_by_side_rows(model, prompt_text, options, &scratch, out);
    let _ = std::fs::remove_dir_all(&scratch);
    outcome
}

fn side_by_side_rows(
    model: &Path,
    prompt_text: &str,
    options: &SideBySide,
    scratch: &Path,
    out: &mut dyn Write,
) -> Result<()> {
    let prompt = Llm::load_with(model, WeightFormat::AsShipped)?.encode(prompt_text)?;
    let ids_file = scratch.join("prompt-ids.json");
    std::fs::write(&ids_file, serde_json::to_string(&prompt)?).map_err(|e| EvalError::File {
        path: ids_file.clone(),
        detail: e.to_string(),
    })?;
    writeln!(
        out,
        "ours (models/llm: its int8 kernel and attention, candle 0.11.1 for the rest) and llama.cpp on the same files, {} threads, {}-token prompt (median of {}), {} greedy tokens (best of {})",
        options.threads,
        prompt.len(),
        options.repeats,
        options.decode_tokens,
        options.repeats
    )?;
    writeln!(
        out,
        "| weights | ours prefill tok/s | llama.cpp prefill tok/s | prefill ratio | ours decode tok/s | llama.cpp decode tok/s | decode ratio | same greedy tokens |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|")?;
    let mut best = (0f64, 0f64, 0f64, 0f64);
    let mut version = String::new();
    for (label, format) in [
        ("as shipped", WeightFormat::AsShipped),
        ("Q8_0", WeightFormat::Q8_0),
        ("f32", WeightFormat::F32),
    ] {
        let file = scratch.join(format!("model-{label}.gguf").replace(' ', "-"));
        llm::write_in_format(model, format, &file)?;
        let (ours, our_ids) = time_ours(&file, &prompt, options.decode_tokens, options.repeats)?;
        let (theirs, their_ids, v) = time_llama_cpp(options, &file, &ids_file, prompt.len())?;
        version = v;
        let same = our_ids
            .iter()
            .zip(&their_ids)
            .take_while(|(a, b)| a == b)
            .count();
        writeln!(
            out,
            "| {label} | {:.0} | {:.0} | {:.2}x | {:.0} | {:.0} | {:.2}x | first {same} of {} |",
            ours.prefill_tokens_per_s,
            theirs.prefill_tokens_per_s,
            ours.prefill_tokens_per_s / theirs.prefill_tokens_per_s,
            ours.decode_tokens_per_s,
            theirs.decode_tokens_per_s,
            ours.decode_tokens_per_s / theirs.decode_tokens_per_s,
            our_ids.len()
        )?;
        best.0 = best.0.max(ours.prefill_tokens_per_s);
        best.1 = best.1.max(theirs.prefill_tokens_per_s);
        best.2 = best.2.max(ours.decode_tokens_per_s);
        best.3 = best.3.max(theirs.decode_tokens_per_s);
        let _ = std::fs::remove_file(&file);
    }
    writeln!(
        out,
        "best against best (llama-cpp-python {version}): prefill {:.2}x, decode {:.2}x",
        best.0 / best.1,
        best.2 / best.3
    )?;
    Ok(())
}
