//! Times one prefill and a greedy decode in one weight format (for profiling under `perf`):
//! `cargo run --release -p llm --example forward_timing -- MODEL.gguf q8|f32|shipped PROMPT_TOKENS DECODE_TOKENS`.

use llm::{Llm, WeightFormat};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let [_, path, format, prompt_tokens, decode_tokens] = args.as_slice() else {
        return Err(
            "usage: forward_timing MODEL.gguf q8|f32|shipped PROMPT_TOKENS DECODE_TOKENS".into(),
        );
    };
    let format = match format.as_str() {
        "q8" => WeightFormat::Q8_0,
        "f32" => WeightFormat::F32,
        "shipped" => WeightFormat::AsShipped,
        other => return Err(format!("unknown format {other:?}").into()),
    };
    let (prompt_tokens, decode_tokens): (usize, usize) =
        (prompt_tokens.parse()?, decode_tokens.parse()?);
    let llm = Llm::load_with(std::path::Path::new(path), format)?;
    let text = "The driver on the left waves and says I will go first, please wait. ".repeat(64);
    let ids: Vec<u32> = llm.encode(&text)?.into_iter().take(prompt_tokens).collect();
    let mut continuation = llm.continue_fresh();
    let started = Instant::now();
    continuation.feed_ids(&ids)?;
    let prefill_s = started.elapsed().as_secs_f64();
    let started = Instant::now();
    let greedy = continuation.greedy_ids(decode_tokens)?;
    let decode_s = started.elapsed().as_secs_f64();
    println!(
        "prefill {} tokens {:.1} tok/s; decode {} tokens {:.1} tok/s; last id {:?}",
        ids.len(),
        ids.len() as f64 / prefill_s,
        greedy.len(),
        greedy.len() as f64 / decode_s,
        greedy.last()
    );
    Ok(())
}
