//! `actor-reasoner bench sim`: simulator throughput on one core and on all cores.

use crate::ScenarioArg;
use crate::eval::{PolicyArg, run_one};
use anyhow::Result;
use clap::Args;
use memory_index::MemoryStore;
use rayon::prelude::*;
use sim::{EpisodeKind, WorldConfig};
use std::time::Instant;

#[derive(Args, Debug)]
pub struct BenchSimArgs {
    #[arg(long, value_enum, default_value = "all")]
    pub scenario: ScenarioArg,
    #[arg(long, value_enum, default_value = "idm")]
    pub policy: PolicyArg,
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Human drivers per episode (more than 1 only at the intersection).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=3))]
    pub hvs: u8,
}

struct Measured {
    episodes: u64,
    steps: u64,
    seconds: f64,
}

fn measure(
    kind: EpisodeKind,
    policy: PolicyArg,
    seed: u64,
    episodes: u64,
    full_length: bool,
    parallel: bool,
) -> Result<Measured> {
    let config = WorldConfig::default();
    let one = |episode: u64| -> Result<u64> {
        let run = run_one(
            kind,
            policy.baseline(),
            seed,
            episode,
            &config,
            full_length,
            false,
        )?;
        Ok(run.record.metrics.steps as u64)
    };
    let start = Instant::now();
    let steps: u64 = if parallel {
        (0..episodes)
            .into_par_iter()
            .map(one)
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .sum()
    } else {
        (0..episodes)
            .map(one)
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .sum()
    };
    Ok(Measured {
        episodes,
        steps,
        seconds: start.elapsed().as_secs_f64(),
    })
}

pub fn run_sim(args: BenchSimArgs) -> Result<()> {
    let cores = rayon::current_num_threads();
    let hv_count = args.hvs as usize;
    if hv_count > 1 && args.scenario != ScenarioArg::Intersection {
        anyhow::bail!("--hvs {hv_count} is only available with --scenario intersection");
    }
    println!(
        "simulator throughput, policy {:?}, {} human(s), {} episodes per row, {} core(s) available",
        args.policy, hv_count, args.episodes, cores
    );
    println!("| scenario | episode length | cores | episodes/s | steps/s | µs/step | mean steps |");
    println!("|---|---|---|---|---|---|---|");
    for scenario in args.scenario.kinds() {
        let kind = EpisodeKind {
            scenario,
            hv_count,
            style: None,
        };
        // Warm-up: builds the scenario geometry once, outside the timing.
        measure(kind, args.policy, args.seed, 10, false, false)?;
        for full_length in [true, false] {
            for parallel in [false, true] {
                let m = measure(
                    kind,
                    args.policy,
                    args.seed,
                    args.episodes,
                    full_length,
                    parallel,
                )?;
                println!(
                    "| {} | {} | {} | {:.0} | {:.0} | {:.2} | {:.1} |",
                    scenario,
                    if full_length {
                        "200 steps (forced)"
                    } else {
                        "until done"
                    },
                    if parallel { cores } else { 1 },
                    m.episodes as f64 / m.seconds,
                    m.steps as f64 / m.seconds,
                    1e6 * m.seconds / m.steps as f64,
                    m.steps as f64 / m.episodes as f64,
                );
            }
        }
    }
    Ok(())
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
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also time writing and loading the SQLite file up to this many records.
    #[arg(long, default_value_t = 1_000_000)]
    pub store_up_to: usize,
    /// Also build and measure an HNSW index (hnsw_rs) for layer 1 up to this block size.
    #[arg(long, default_value_t = 100_000)]
    pub hnsw_up_to: usize,
    /// Also write the retrieval rows as JSON here (`report` reads DIR/bench-retrieval.json).
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
}

/// Scenario features as the Actor would compute them, from simulated episodes.
fn feature_pool(seed: u64) -> Result<Vec<memory_index::ScenarioFeatures>> {
    use ipc_schema::HvIntent;
    let config = WorldConfig::default();
    let mut pool = Vec::new();
    for scenario in ipc_schema::ScenarioKind::ALL {
        let kind = EpisodeKind {
            scenario: *scenario,
            hv_count: 1,
            style: None,
        };
        for episode in 0..300 {
            let spec = sim::EpisodeSpec::draw(kind, sim::episode_seed(seed, episode))?;
            let mut world = sim::World::new(
                &spec,
                config.clone(),
                Box::new(sim::speech::ReferenceSpeech::default()),
            )?;
            let mut policy = sim::BaselineKind::Idm.build();
            policy.reset(&world);
            let mut intent = HvIntent::Unknown;
            while world.step_count() < config.max_steps && world.av().s_m < world.route_of(0).exit_s
            {
                let command = policy.act(&world);
                world.step(command);
                if let Some(said) = world.new_instructions().last() {
                    intent = said.intent;
                }
                let scene = world.scene_frame(world.step_count() as u64);
                if let Some(opponent) = world_model::select_opponent(&scene)?
                    && let Ok(f) =
                        memory_index::ScenarioFeatures::from_scene(&scene, opponent, intent)
                {
                    pool.push(f);
                }
            }
        }
    }
    Ok(pool)
}

struct Synthetic {
    next: u64,
}

impl Synthetic {
    fn u64(&mut self) -> u64 {
        sim::rng::splitmix64(&mut self.next)
    }
    fn unit(&mut self) -> f32 {
        (self.u64() >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn synthetic_memory(
    pool: &[memory_index::ScenarioFeatures],
    experiences: &[(memory_index::Experience, Vec<f32>)],
    per_block: usize,
    dim: usize,
    seed: u64,
) -> Result<memory_index::Memory> {
    let mut g = Synthetic { next: seed };
    let mut memory = memory_index::Memory::new(dim, memory_index::RetrievalConfig::default());
    let actions = [
        ipc_schema::MetaAction::Idle,
        ipc_schema::MetaAction::Faster,
        ipc_schema::MetaAction::Slower,
    ];
    let mut id = 0;
    for style in ipc_schema::DrivingStyle::ALL {
        for _ in 0..per_block {
            id += 1;
            let mut f = pool[(g.u64() % pool.len() as u64) as usize];
            // Jitter the continuous features so large memories are not mere copies of the pool.
            for x in &mut f.0[1..] {
                *x += g.unit() - 0.5;
            }
            let (experience, embedding) =
                &experiences[(g.u64() % experiences.len() as u64) as usize];
            memory.push(
                id,
                memory_index::NewRecord {
                    block_style: *style,
                    features: f,
                    experience: experience.clone(),
                    embedding: embedding.clone(),
                    action: actions[(g.u64() % 3) as usize],
                    provenance: memory_index::Provenance {
                        scenario: ipc_schema::ScenarioKind::Intersection,
                        episode_seed: g.u64(),
                        step: (g.u64() % 200) as u32,
                        model_tag: "synthetic".into(),
                    },
                },
            )?;
        }
    }
    Ok(memory)
}

/// Quantile of seconds, in microseconds.
fn percentile_us(samples: &mut [f64], q: f64) -> f64 {
    crate::quantile_of(samples, q) * 1e6
}

pub fn run_retrieval(args: BenchRetrievalArgs) -> Result<()> {
    use memory_index::{Query, RetrievalMode};
    let start = Instant::now();
    let pool = feature_pool(args.seed)?;
    // Distinct experience texts: what the memory really holds few of; embeddings are random
    // unit vectors (the cost of layer 2 does not depend on their values).
    let mut g = Synthetic {
        next: args.seed ^ 0xE3,
    };
    let mut experiences = Vec::new();
    for intent in ipc_schema::HvIntent::ALL {
        for style in ipc_schema::DrivingStyle::ALL {
            for said in sim::speech::REFERENCE_RUSH_PHRASES
                .iter()
                .chain(&sim::speech::REFERENCE_YIELD_PHRASES)
                .chain(&[""])
            {
                for ehmi in ["I will go first", "I will yield"] {
                    let mut e: Vec<f32> = (0..args.dim).map(|_| g.unit() - 0.5).collect();
                    memory_index::record::normalise(&mut e);
                    experiences.push((
                        memory_index::Experience {
                            intent: *intent,
                            style: *style,
                            instruction: said.to_string(),
                            said_intent: Some(*intent),
                            ehmi: ehmi.to_string(),
                        },
                        e,
                    ));
                }
            }
        }
    }
    println!(
        "retrieval benchmark: {} scenario vectors from simulated IDM episodes, {} distinct experiences, {}-d embeddings, 1 thread (prepared in {:.1} s)",
        pool.len(),
        experiences.len(),
        args.dim,
        start.elapsed().as_secs_f64()
    );
    println!(
        "| records per block | memory | search | queries | p50 (µs) | p99 (µs) | mean candidates | fallbacks |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let mut build_rows = Vec::new();
    let mut json_rows = Vec::new();
    for &n in &args.sizes {
        let mut memory = synthetic_memory(&pool, &experiences, n, args.dim, args.seed ^ n as u64)?;
        let t = Instant::now();
        memory.rebuild();
        let build_s = t.elapsed().as_secs_f64();
        let mut p50 = [0.0f64; 2];
        for (m, (label, mode)) in [
            ("partitioned", RetrievalMode::TwoLayer),
            ("unpartitioned", RetrievalMode::NoPartition),
        ]
        .into_iter()
        .enumerate()
        {
            for linear in [false, true] {
                let records = if mode == RetrievalMode::NoPartition {
                    3 * n
                } else {
                    n
                };
                let queries = if linear {
                    args.queries.min((200_000_000 / records.max(1)).max(200))
                } else {
                    args.queries
                };
                let mut times = Vec::with_capacity(queries);
                let (mut candidates, mut fallbacks) = (0u64, 0u64);
                for q in 0..queries {
                    let features = pool[(g.u64() % pool.len() as u64) as usize];
                    let (_, embedding) = &experiences[q % experiences.len()];
                    let query = Query {
                        scenario: ipc_schema::ScenarioKind::Intersection,
                        style: ipc_schema::DrivingStyle::ALL[q % 3],
                        features,
                        experience_embedding: embedding,
                    };
                    let t = Instant::now();
                    let r = memory.retrieve(&query, mode, linear)?;
                    times.push(t.elapsed().as_secs_f64());
                    candidates += r.candidates as u64;
                    fallbacks += u64::from(r.is_fallback());
                }
                let median = percentile_us(&mut times, 0.5);
                let p99 = percentile_us(&mut times, 0.99);
                if !linear {
                    p50[m] = median;
                }
                let search = if linear { "linear scan" } else { "k-d tree" };
                json_rows.push(crate::results::RetrievalRow {
                    records_per_block: n,
                    partitioned: mode == RetrievalMode::TwoLayer,
                    records_searched: records,
                    search: search.to_string(),
                    queries,
                    p50_us: median,
                    p99_us: p99,
                });
                println!(
                    "| {n} | {label} ({records}) | {search} | {queries} | {:.2} | {:.2} | {:.1} | {:.1}% |",
                    median,
                    p99,
                    candidates as f64 / queries as f64,
                    100.0 * fallbacks as f64 / queries as f64
                );
            }
        }
        let (write_s, load_s) = if n <= args.store_up_to {
            let dir =
                std::env::temp_dir().join(format!("ar-bench-retrieval-{}", std::process::id()));
            std::fs::create_dir_all(&dir)?;
            let path = dir.join(format!("memory-{n}.sqlite"));
            let _ = std::fs::remove_file(&path);
            let t = Instant::now();
            let mut store = MemoryStore::create(&path, args.dim)?;
            let block: Vec<memory_index::NewRecord> = memory
                .records()
                .iter()
                .take(n)
                .map(|r| memory.to_new_record(r))
                .collect();
            for batch in block.chunks(10_000) {
                store.append(batch)?;
            }
            let write_s = t.elapsed().as_secs_f64();
            drop(store);
            let t = Instant::now();
            let loaded = MemoryStore::open_read_only(&path)?
                .load(memory_index::RetrievalConfig::default())?;
            let load_s = t.elapsed().as_secs_f64();
            anyhow::ensure!(loaded.len() == n, "loaded {} of {n} records", loaded.len());
            let _ = std::fs::remove_dir_all(&dir);
            (Some(write_s), Some(load_s))
        } else {
            (None, None)
        };
        build_rows.push((n, build_s, write_s, load_s, p50));
    }
    if let Some(path) = &args.json {
        let path = crate::prepare_output(path)?;
        let bench = crate::results::RetrievalBench {
            machine: crate::results::machine(),
            command: crate::eval::command_line(),
            rows: json_rows,
        };
        std::fs::write(&path, serde_json::to_string_pretty(&bench)?)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
        println!("retrieval rows written to {}", path.display());
    }
    hnsw_comparison(&args, &pool, &experiences)?;
    println!(
        "\n| records per block | index build, all blocks (s) | SQLite write of one block (s) | SQLite open + check + load + index (s) | partition speed-up at p50 |"
    );
    println!("|---|---|---|---|---|");
    for (n, build_s, write_s, load_s, p50) in build_rows {
        let fmt = |x: Option<f64>| x.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into());
        println!(
            "| {n} | {build_s:.2} | {} | {} | {:.0}% |",
            fmt(write_s),
            fmt(load_s),
            100.0 * (p50[1] - p50[0]) / p50[1]
        );
    }
    Ok(())
}

/// Layer 1 alone, exact k-d tree against HNSW on the same block: latency, build, recall.
fn hnsw_comparison(
    args: &BenchRetrievalArgs,
    pool: &[memory_index::ScenarioFeatures],
    experiences: &[(memory_index::Experience, Vec<f32>)],
) -> Result<()> {
    use hnsw_rs::prelude::{DistL1, Hnsw};
    use memory_index::kdtree::{Candidates, KdTree};
    let config = memory_index::RetrievalConfig::default();
    println!(
        "\nlayer 1 alone (k = {}, radius {}), one style block:",
        config.max_candidates, config.radius
    );
    println!(
        "| records | index | build (s) | p50 (µs) | p99 (µs) | recall of the exact candidate set |"
    );
    println!("|---|---|---|---|---|---|");
    for &n in args.sizes.iter().filter(|&&n| n <= args.hnsw_up_to) {
        let memory = synthetic_memory(pool, experiences, n, args.dim, args.seed ^ n as u64)?;
        let points: Vec<[f32; 5]> = memory.records()[..n]
            .iter()
            .map(|r| r.features.weighted(&config.weights))
            .collect();
        let t = Instant::now();
        let tree = KdTree::build(&points);
        let tree_build = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let hnsw = Hnsw::<f32, DistL1>::new(16, n, 16, 200, DistL1 {});
        let owned: Vec<Vec<f32>> = points.iter().map(|p| p.to_vec()).collect();
        let batch: Vec<(&Vec<f32>, usize)> =
            owned.iter().enumerate().map(|(i, p)| (p, i)).collect();
        hnsw.parallel_insert(&batch);
        let hnsw_build = t.elapsed().as_secs_f64();
        let mut g = Synthetic {
            next: args.seed ^ 0x4E5,
        };
        let queries = args.queries.min(5000);
        let (mut tree_times, mut hnsw_times) =
            (Vec::with_capacity(queries), Vec::with_capacity(queries));
        let (mut found, mut expected) = (0usize, 0usize);
        for _ in 0..queries {
            let q = pool[(g.u64() % pool.len() as u64) as usize].weighted(&config.weights);
            let mut exact = Candidates::new(config.max_candidates);
            let t = Instant::now();
            tree.nearest_within(&q, config.radius, &mut exact);
            tree_times.push(t.elapsed().as_secs_f64());
            let t = Instant::now();
            let approx: Vec<usize> = hnsw
                .search(&q, config.max_candidates, 64)
                .into_iter()
                .filter(|nb| nb.distance < config.radius)
                .map(|nb| nb.d_id)
                .collect();
            hnsw_times.push(t.elapsed().as_secs_f64());
            // Recall by distance: ties make ids ambiguous, so count exact candidates whose
            // distance HNSW also reached.
            let exact_d: Vec<f32> = exact.as_slice().iter().map(|(d, _)| *d).collect();
            let mut approx_d: Vec<f32> = approx
                .iter()
                .map(|&i| points[i].iter().zip(&q).map(|(a, b)| (a - b).abs()).sum())
                .collect();
            approx_d.sort_by(f32::total_cmp);
            expected += exact_d.len();
            found += exact_d
                .iter()
                .zip(&approx_d)
                .filter(|(e, a)| (**a - **e).abs() < 1e-4)
                .count();
        }
        let recall = if expected == 0 {
            1.0
        } else {
            found as f64 / expected as f64
        };
        println!(
            "| {n} | exact k-d tree | {tree_build:.2} | {:.2} | {:.2} | 1.000 |",
            percentile_us(&mut tree_times, 0.5),
            percentile_us(&mut tree_times, 0.99)
        );
        println!(
            "| {n} | HNSW (M 16, ef_c 200, ef 64, {} threads) | {hnsw_build:.2} | {:.2} | {:.2} | {recall:.3} |",
            rayon::current_num_threads(),
            percentile_us(&mut hnsw_times, 0.5),
            percentile_us(&mut hnsw_times, 0.99)
        );
    }
    Ok(())
}

#[derive(Args, Debug)]
pub struct BenchEmbedderArgs {
    /// Model cache (default: $AR_MODEL_DIR, else ~/.cache/actor-reasoner/models).
    #[arg(long)]
    pub dir: Option<std::path::PathBuf>,
    #[arg(long, default_value_t = 200)]
    pub repeats: usize,
}

pub fn run_embedder(args: BenchEmbedderArgs) -> Result<()> {
    let dir = args
        .dir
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
    println!(
        "all-MiniLM-L6-v2 on candle, CPU, {} thread(s) available, experience sentences of ~30 tokens",
        rayon::current_num_threads()
    );
    println!(
        "| load (s) | one sentence p50 (ms) | one sentence p99 (ms) | per sentence in batches of 32 (ms) |"
    );
    println!("|---|---|---|---|");
    println!(
        "| {load_s:.2} | {:.2} | {:.2} | {per_sentence_ms:.2} |",
        percentile_us(&mut single, 0.5) / 1e3,
        percentile_us(&mut single, 0.99) / 1e3
    );
    Ok(())
}

#[derive(Args, Debug)]
pub struct BenchLlmArgs {
    /// A llama-family GGUF (default: the fetched SmolLM2-135M-Instruct).
    #[arg(long)]
    pub model: Option<std::path::PathBuf>,
    #[arg(long, default_value_t = 32)]
    pub decode_tokens: usize,
}

pub fn run_llm(args: BenchLlmArgs) -> Result<()> {
    use llm::{Llm, WeightFormat};
    let path = args
        .model
        .unwrap_or_else(|| model_fetch::default_cache_dir().join(model_fetch::SMOLLM2_GGUF.name));
    let scene = "The AV is 24 m from the conflict point at 6.5 m/s. The other vehicle is 18 m from it at 8.9 m/s and arrives 1.2 s earlier. Over the last 3 s it accelerated and never braked. It said: I will go first.";
    let long_user = format!(
        "{scene} {scene} {scene} {scene} {scene} {scene} What does the other driver intend?"
    );
    println!(
        "LLM speed on this CPU ({} threads), model {}",
        rayon::current_num_threads(),
        path.display()
    );
    println!(
        "| weights | load (s) | prompt tokens | prefill (s) | prefill tok/s | decode tok/s | greedy answer |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (label, format) in [
        ("as shipped (Q4_1)", WeightFormat::AsShipped),
        ("re-quantized to Q8_0 at load", WeightFormat::Q8_0),
    ] {
        let t = Instant::now();
        let llm = Llm::load_with(&path, format)?;
        let load_s = t.elapsed().as_secs_f64();
        let prompt = llm.template().prompt(
            "You are the reasoning module of an autonomous vehicle.",
            &long_user,
        );
        let ids = llm.encode(&prompt)?;
        let mut prefill = Vec::new();
        for _ in 0..3 {
            let t = Instant::now();
            llm.prefill(&ids)?;
            prefill.push(t.elapsed().as_secs_f64());
        }
        prefill.sort_by(f64::total_cmp);
        let short = llm.template().prompt(
            "You are a careful driver.",
            "A car on your right says: I will go first. What do you do?",
        );
        let t = Instant::now();
        let answer = llm.generate(&short, args.decode_tokens)?;
        let total = t.elapsed().as_secs_f64();
        let produced = llm.encode(&answer)?.len().max(1);
        // Decode rate net of the short prompt's prefill, measured separately.
        let short_ids_vec = llm.encode(&short)?;
        let t = Instant::now();
        llm.prefill(&short_ids_vec)?;
        let short_prefill = t.elapsed().as_secs_f64();
        let decode_rate = produced as f64 / (total - short_prefill).max(1e-6);
        println!(
            "| {label} | {load_s:.2} | {} | {:.2} | {:.0} | {decode_rate:.0} | {:?} |",
            ids.len(),
            prefill[1],
            ids.len() as f64 / prefill[1],
            answer.replace('\n', " ")
        );
    }
    // The Reasoner's fixed instructions are a prefix: computed once, reused per question.
    let llm = Llm::load_with(&path, WeightFormat::Q8_0)?;
    let system = format!(
        "You are the reasoning module of an autonomous vehicle. {scene} {scene} {scene} {scene} {scene}"
    );
    let full = llm.template().prompt(
        &system,
        "The other driver said: I will yield. What does it intend?",
    );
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
    println!(
        "\nprefix cache (Q8_0): {}-token prefix, {}-token question: whole prompt {:.0} ms, question on the cached prefix {:.0} ms (medians of 5)",
        cache.tokens(),
        llm.encode(question)?.len(),
        whole[2] * 1e3,
        cached[2] * 1e3
    );
    Ok(())
}

#[derive(Args, Debug)]
pub struct BenchReasonerArgs {
    /// A llama-family GGUF (default: the fetched SmolLM2-135M-Instruct).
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

/// Milliseconds with the precision they deserve: sub-millisecond figures keep their digits.
fn readable_ms(ms: f64) -> String {
    if ms < 10.0 {
        format!("{ms:.3}")
    } else {
        format!("{ms:.0}")
    }
}

struct ReasonerRun {
    latencies_ms: Vec<f64>,
    prompt_tokens: usize,
    prefill_s: f64,
    decoded_tokens: usize,
    drafted_tokens: usize,
    message_passes: usize,
    messages_written: usize,
    decode_s: f64,
    fallbacks: usize,
    reused: usize,
}

fn run_reasoner_on(
    reasoner: &mut reasoner::Reasoner,
    cases: &[reasoner::cases::SceneCase],
    stream_every: Option<usize>,
) -> Result<ReasonerRun> {
    let mut run = ReasonerRun {
        latencies_ms: Vec::new(),
        prompt_tokens: 0,
        prefill_s: 0.0,
        decoded_tokens: 0,
        drafted_tokens: 0,
        message_passes: 0,
        messages_written: 0,
        decode_s: 0.0,
        fallbacks: 0,
        reused: 0,
    };
    for case in cases {
        reasoner.reset();
        let frames = case.frames();
        let mut previous: Option<reasoner::Verdict> = None;
        for (i, frame) in frames.iter().enumerate() {
            let last = i + 1 == frames.len();
            let ask = match stream_every {
                Some(every) => (i + 1) % every == 0 || last,
                None => last,
            };
            if !ask {
                reasoner.observe(frame)?;
                continue;
            }
            let v =
                reasoner.reason_on(frame, None, case.instruction.as_deref(), previous.as_ref())?;
            run.latencies_ms.push(v.latency.total_ns as f64 / 1e6);
            run.prompt_tokens += v.latency.prompt_tokens;
            run.prefill_s += v.latency.prefill_ns as f64 / 1e9;
            run.decoded_tokens += v.latency.decoded_tokens;
            run.drafted_tokens += v.latency.drafted_tokens;
            run.message_passes += v.latency.message_passes;
            run.messages_written += usize::from(!v.ehmi_reused && v.latency.prefill_ns > 0);
            run.decode_s += v.latency.decode_ns as f64 / 1e9;
            run.fallbacks += usize::from(v.is_fallback());
            run.reused += usize::from(v.ehmi_reused);
            previous = Some(v);
        }
    }
    Ok(run)
}

/// The two speed-ups `bench reasoner` measures against the naive path (both on by default).
#[derive(Clone, Copy, Debug)]
struct Speedups {
    /// Continue from the cached prompt prefix.
    reuse_prefix: bool,
    /// Check earlier messages as drafts.
    draft_messages: bool,
}

/// One configuration of `bench reasoner`.
struct ReasonerBenchConfig {
    mode: reasoner::ReasonerMode,
    weights: ipc_schema::WeightChoice,
    speedups: Speedups,
    /// Runs on the few slow scenes only.
    slow: bool,
    /// Also measured as the deployed stream.
    stream: bool,
}

pub fn run_reasoner(args: BenchReasonerArgs) -> Result<()> {
    use reasoner::loader::{ReasonerSpec, load_reasoner_with, load_understanding};
    use ipc_schema::WeightChoice;
    use reasoner::ReasonerMode;
    let cases = reasoner::cases::parse_cases(reasoner::cases::LABELLED_SCENES)?;
    let all: Vec<_> = cases.into_iter().take(args.scenes.max(1)).collect();
    let slow: Vec<_> = all.iter().take(args.slow_scenes.max(1)).cloned().collect();
    let understanding_model = load_understanding(None)?.model;
    println!(
        "Reasoner latency on this CPU ({} threads); {} labelled scenes (data/reasoner/labelled_scenes.json), {} for the slow configurations",
        rayon::current_num_threads(),
        all.len(),
        slow.len()
    );
    println!(
        "cold: one verdict per scene, no previous verdict (drafts: the messages written for earlier scenes); stream: a verdict every {} frames (10 Hz frames) carrying the previous one, as the deployed Reasoner runs",
        args.every_frames
    );
    println!(
        "| mode | weights | prefix cache | drafts | measurement | verdicts | p50 (ms) | p95 (ms) | prefill tok/s | decode ms per model call | passes per message | drafted tokens | eHMI reused | fallbacks |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let fast = Speedups {
        reuse_prefix: true,
        draft_messages: true,
    };
    let undrafted = Speedups {
        reuse_prefix: true,
        draft_messages: false,
    };
    let naive = Speedups {
        reuse_prefix: false,
        draft_messages: false,
    };
    let config = |mode, weights, speedups, slow, stream| ReasonerBenchConfig {
        mode,
        weights,
        speedups,
        slow,
        stream,
    };
    let configs = [
        config(
            ReasonerMode::Deployment,
            WeightChoice::Q8_0,
            fast,
            false,
            true,
        ),
        config(
            ReasonerMode::Deployment,
            WeightChoice::F32,
            fast,
            false,
            true,
        ),
        config(
            ReasonerMode::Deployment,
            WeightChoice::Q8_0,
            undrafted,
            false,
            false,
        ),
        config(
            ReasonerMode::Deployment,
            WeightChoice::F32,
            undrafted,
            false,
            false,
        ),
        config(
            ReasonerMode::Deployment,
            WeightChoice::Q8_0,
            naive,
            true,
            false,
        ),
        config(
            ReasonerMode::Deployment,
            WeightChoice::AsShipped,
            naive,
            true,
            false,
        ),
        config(
            ReasonerMode::Training,
            WeightChoice::Q8_0,
            fast,
            true,
            false,
        ),
        config(ReasonerMode::Training, WeightChoice::F32, fast, true, false),
    ];
    for c in configs {
        let (mode, weights) = (c.mode, c.weights);
        let spec = ReasonerSpec {
            model: args.model.clone(),
            mode,
            weights,
            reuse_prefix: c.speedups.reuse_prefix,
            draft_messages: c.speedups.draft_messages,
            ..ReasonerSpec::deployment()
        };
        let understanding = intent::Understanding::load_default(
            &model_fetch::default_cache_dir(),
            Some(understanding_model.clone()),
        )?;
        let mut reasoner = load_reasoner_with(&spec, understanding)?;
        let scenes = if c.slow { &slow } else { &all };
        let mut measurements = vec![("cold", run_reasoner_on(&mut reasoner, scenes, None)?)];
        if c.stream {
            measurements.push((
                "stream",
                run_reasoner_on(&mut reasoner, scenes, Some(args.every_frames.max(1)))?,
            ));
        }
        for (label, mut run) in measurements {
            let n = run.latencies_ms.len();
            let on_off = |on: bool| if on { "reused" } else { "none (naive)" };
            println!(
                "| {mode:?} | {weights:?} | {} | {} | {label} | {n} | {} | {} | {:.0} | {:.0} | {:.1} | {}/{} | {} | {} |",
                on_off(c.speedups.reuse_prefix),
                if c.speedups.draft_messages {
                    "checked"
                } else {
                    "none"
                },
                readable_ms(crate::quantile_of(&mut run.latencies_ms, 0.5)),
                readable_ms(crate::quantile_of(&mut run.latencies_ms, 0.95)),
                run.prompt_tokens as f64 / run.prefill_s.max(1e-9),
                run.decode_s * 1e3 / run.messages_written.max(1) as f64,
                run.message_passes as f64 / run.messages_written.max(1) as f64,
                run.drafted_tokens,
                run.decoded_tokens,
                run.reused,
                run.fallbacks,
            );
        }
    }
    Ok(())
}
