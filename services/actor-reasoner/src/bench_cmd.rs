//! `actor-reasoner bench ...`: the flags of each benchmark; the benchmarks are the `bench`
//! crate's.

use crate::ScenarioArg;
use crate::eval::PolicyArg;
use anyhow::Result;
use clap::Args;

#[derive(Args, Debug)]
pub struct BenchSimArgs {
    /// The scenario to time, or all three.
    #[arg(long, value_enum, default_value = "all")]
    pub scenario: ScenarioArg,
    /// The baseline that drives the AV.
    #[arg(long, value_enum, default_value = "idm")]
    pub policy: PolicyArg,
    /// Episodes per row.
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Seed of the episodes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Human drivers per episode (more than 1 only at the intersection).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=3))]
    pub hvs: u8,
}

#[derive(Args, Debug)]
pub struct BenchRetrievalArgs {
    /// Records per style block (the unpartitioned memory holds three blocks' worth).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1000,10000,100000,1000000"
    )]
    pub sizes: Vec<usize>,
    /// Queries timed per configuration (fewer for the linear scan of large memories).
    #[arg(long, default_value_t = 20_000)]
    pub queries: usize,
    /// Embedding dimensions (all-MiniLM-L6-v2: 384).
    #[arg(long, default_value_t = 384)]
    pub dim: usize,
    /// Seed of the synthetic memories and queries.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also time writing and loading the SQLite file up to this many records.
    #[arg(long, default_value_t = 1_000_000)]
    pub store_up_to: usize,
    /// Also build and measure an HNSW index (hnsw_rs) for layer 1 up to this block size.
    #[arg(long, default_value_t = 100_000)]
    pub hnsw_up_to: usize,
    /// Also measure the no-two-layer search (exact scan against HNSW) up to this block size.
    #[arg(long, default_value_t = 1_000_000)]
    pub concatenated_up_to: usize,
    /// Also write the retrieval rows as JSON here (`report` reads DIR/bench-retrieval.json).
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
}

#[derive(Args, Debug)]
pub struct BenchEmbedderArgs {
    /// Model cache (default: $AR_MODEL_DIR, else ~/.cache/actor-reasoner/models).
    #[arg(long)]
    pub dir: Option<std::path::PathBuf>,
    /// Single sentences timed (a tenth as many batches of 32).
    #[arg(long, default_value_t = 200)]
    pub repeats: usize,
}

#[derive(Args, Debug)]
pub struct BenchLlmArgs {
    /// A llama, qwen2 or gemma3 GGUF (default: the fetched SmolLM2-135M-Instruct).
    #[arg(long)]
    pub model: Option<std::path::PathBuf>,
    /// Tokens decoded greedily after each prompt.
    #[arg(long, default_value_t = 32)]
    pub decode_tokens: usize,
    /// Also time llama.cpp (llama-cpp-python, built by scripts/llama-cpp-venv.sh) on the same
    /// GGUF files, token ids and threads, every weight format ours runs, with the ratios.
    #[arg(long)]
    pub against_llama_cpp: bool,
    /// The Python of llama.cpp's virtual environment.
    #[arg(long, default_value = "target/llama-cpp-venv/bin/python")]
    pub llama_cpp_python: std::path::PathBuf,
    /// Runs per measurement in the side-by-side table (median prefill, best decode).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
}

#[derive(Args, Debug)]
pub struct BenchReasonerArgs {
    /// A llama, qwen2 or gemma3 GGUF (default: the fetched SmolLM2-135M-Instruct).
    #[arg(long)]
    pub model: Option<std::path::PathBuf>,
    /// How many of the labelled scenes to use (all 36 by default).
    #[arg(long, default_value_t = 36)]
    pub scenes: usize,
    /// Scenes for the slow configurations (naive path, training mode).
    #[arg(long, default_value_t = 4)]
    pub slow_scenes: usize,
    /// Re-reason every this many frames in the stream measurement (10 Hz frames: 5 = 2 Hz).
    #[arg(long, default_value_t = 5)]
    pub every_frames: usize,
}

pub fn run_sim(args: BenchSimArgs) -> Result<()> {
    let options = bench::sim_throughput::SimOptions {
        scenarios: args.scenario.kinds(),
        policy: args.policy.baseline(),
        episodes: args.episodes,
        seed: args.seed,
        hv_count: args.hvs as usize,
    };
    Ok(bench::sim_throughput::run_sim(
        &options,
        &mut std::io::stdout(),
    )?)
}

pub fn run_retrieval(args: BenchRetrievalArgs) -> Result<()> {
    let options = bench::retrieval::RetrievalOptions {
        sizes: args.sizes,
        queries: args.queries,
        dim: args.dim,
        seed: args.seed,
        store_up_to: args.store_up_to,
        hnsw_up_to: args.hnsw_up_to,
        concatenated_up_to: args.concatenated_up_to,
        json: args.json,
        command: crate::eval::command_line(),
    };
    Ok(bench::retrieval::run_retrieval(
        &options,
        &mut std::io::stdout(),
    )?)
}

pub fn run_embedder(args: BenchEmbedderArgs) -> Result<()> {
    let options = bench::models::EmbedderOptions {
        dir: args.dir,
        repeats: args.repeats,
    };
    Ok(bench::models::run_embedder(
        &options,
        &mut std::io::stdout(),
    )?)
}

pub fn run_llm(args: BenchLlmArgs) -> Result<()> {
    if args.repeats == 0 || args.decode_tokens == 0 {
        anyhow::bail!("--repeats and --decode-tokens must be at least 1");
    }
    let against_llama_cpp = args
        .against_llama_cpp
        .then(|| bench::llama_cpp::SideBySide {
            python: args.llama_cpp_python.clone(),
            script: std::path::PathBuf::from("scripts/llama-cpp-bench.py"),
            threads: rayon::current_num_threads(),
            decode_tokens: args.decode_tokens,
            repeats: args.repeats,
        });
    let options = bench::models::LlmOptions {
        model: args.model,
        decode_tokens: args.decode_tokens,
        against_llama_cpp,
    };
    Ok(bench::models::run_llm(&options, &mut std::io::stdout())?)
}

pub fn run_reasoner(args: BenchReasonerArgs) -> Result<()> {
    let options = bench::reasoner_latency::ReasonerOptions {
        model: args.model,
        scenes: args.scenes,
        slow_scenes: args.slow_scenes,
        every_frames: args.every_frames,
    };
    Ok(bench::reasoner_latency::run_reasoner(
        &options,
        &mut std::io::stdout(),
    )?)
}
