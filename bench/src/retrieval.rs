//! `bench retrieval`: the Actor's retrieval against memory size, partitioned and not, exact
//! k-d tree against a linear scan and against HNSW, and the SQLite file's write and load.

use crate::{EvalError, Result};
use memory_index::MemoryStore;
use sim::Policy as _;
use sim::{EpisodeKind, WorldConfig};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

/// What `bench retrieval` measures.
#[derive(Clone, Debug)]
pub struct RetrievalOptions {
    /// Records per style block (the unpartitioned memory holds three blocks' worth).
    pub sizes: Vec<usize>,
    /// Queries timed per configuration (fewer for the linear scan of large memories).
    pub queries: usize,
    /// Embedding dimensions (all-MiniLM-L6-v2: 384).
    pub dim: usize,
    pub seed: u64,
    /// Also time writing and loading the SQLite file up to this many records.
    pub store_up_to: usize,
    /// Also build and measure an HNSW index for layer 1 up to this block size.
    pub hnsw_up_to: usize,
    /// Also measure the no-two-layer search, exact and through HNSW, up to this block size.
    pub concatenated_up_to: usize,
    /// Also write the retrieval rows as JSON here (`report` reads DIR/bench-retrieval.json).
    pub json: Option<PathBuf>,
    /// The command line that asked, for the JSON file.
    pub command: String,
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
            let mut policy = sim::policy::PriorityIdm::default();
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

pub(crate) struct Synthetic {
    pub(crate) next: u64,
}

impl Synthetic {
    pub(crate) fn u64(&mut self) -> u64 {
        sim::rng::splitmix64(&mut self.next)
    }
    fn unit(&mut self) -> f32 {
        (self.u64() >> 40) as f32 / (1u64 << 24) as f32
    }
}

pub(crate) fn synthetic_memory(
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
                        reflection: None,
                    },
                },
            )?;
        }
    }
    Ok(memory)
}

/// Quantile of seconds, in microseconds.
pub(crate) fn percentile_us(samples: &mut [f64], q: f64) -> f64 {
    samples.sort_by(f64::total_cmp);
    sim::metrics::quantile(samples, q) * 1e6
}

/// Distinct experience texts: what the memory really holds few of; embeddings are random unit
/// vectors (the cost of layer 2 does not depend on their values).
fn synthetic_experiences(
    g: &mut Synthetic,
    dim: usize,
) -> Vec<(memory_index::Experience, Vec<f32>)> {
    let mut experiences = Vec::new();
    for intent in ipc_schema::HvIntent::ALL {
        for style in ipc_schema::DrivingStyle::ALL {
            for said in sim::speech::REFERENCE_RUSH_PHRASES
                .iter()
                .chain(&sim::speech::REFERENCE_YIELD_PHRASES)
                .chain(&[""])
            {
                for ehmi in ["I will go first", "I will yield"] {
                    let mut e: Vec<f32> = (0..dim).map(|_| g.unit() - 0.5).collect();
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
    experiences
}

/// What one batch of timed queries measured.
struct QueryTiming {
    seconds: Vec<f64>,
    candidates: u64,
    fallbacks: u64,
}

/// Which measurement a [`QueryTiming`] is.
struct RowKey {
    records_per_block: usize,
    label: &'static str,
    partitioned: bool,
    records: usize,
    search: &'static str,
}

impl QueryTiming {
    /// Its table row, written to `out`, and the same figures for the JSON file.
    fn report(
        mut self,
        key: &RowKey,
        out: &mut dyn Write,
    ) -> Result<evaluation::run_file::RetrievalRow> {
        let queries = self.seconds.len();
        let median = percentile_us(&mut self.seconds, 0.5);
        let p99 = percentile_us(&mut self.seconds, 0.99);
        writeln!(
            out,
            "| {} | {} ({}) | {} | {queries} | {:.2} | {:.2} | {:.1} | {:.1}% |",
            key.records_per_block,
            key.label,
            key.records,
            key.search,
            median,
            p99,
            self.candidates as f64 / queries as f64,
            100.0 * self.fallbacks as f64 / queries as f64
        )?;
        Ok(evaluation::run_file::RetrievalRow {
            records_per_block: key.records_per_block,
            partitioned: key.partitioned,
            records_searched: key.records,
            search: key.search.to_string(),
            queries,
            p50_us: median,
            p99_us: p99,
        })
    }
}

fn time_queries(
    memory: &memory_index::Memory,
    pool: &[memory_index::ScenarioFeatures],
    experiences: &[(memory_index::Experience, Vec<f32>)],
    mode: memory_index::RetrievalMode,
    linear: bool,
    queries: usize,
    g: &mut Synthetic,
) -> Result<QueryTiming> {
    let mut timing = QueryTiming {
        seconds: Vec::with_capacity(queries),
        candidates: 0,
        fallbacks: 0,
    };
    for q in 0..queries {
        let features = pool[(g.u64() % pool.len() as u64) as usize];
        let (_, embedding) = &experiences[q % experiences.len()];
        let query = memory_index::Query {
            scenario: ipc_schema::ScenarioKind::Intersection,
            style: ipc_schema::DrivingStyle::ALL[q % 3],
            features,
            experience_embedding: embedding,
        };
        let t = Instant::now();
        let r = memory.retrieve(&query, mode, linear)?;
        timing.seconds.push(t.elapsed().as_secs_f64());
        timing.candidates += r.candidates as u64;
        timing.fallbacks += u64::from(r.is_fallback());
    }
    Ok(timing)
}

/// Seconds to write one block of `n` records to a fresh SQLite file, and to open, check, load
/// and index it again.
fn store_round_trip(memory: &memory_index::Memory, n: usize, dim: usize) -> Result<(f64, f64)> {
    let dir = std::env::temp_dir().join(format!("ar-bench-retrieval-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join(format!("memory-{n}.sqlite"));
    let _ = std::fs::remove_file(&path);
    let t = Instant::now();
    let mut store = MemoryStore::create(&path, dim)?;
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
    let loaded =
        MemoryStore::open_read_only(&path)?.load(memory_index::RetrievalConfig::default())?;
    let load_s = t.elapsed().as_secs_f64();
    if loaded.len() != n {
        return Err(EvalError::invalid(format!(
            "loaded {} of {n} records",
            loaded.len()
        )));
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok((write_s, load_s))
}

pub fn run_retrieval(args: &RetrievalOptions, out: &mut dyn Write) -> Result<()> {
    use memory_index::RetrievalMode;
    let start = Instant::now();
    let pool = feature_pool(args.seed)?;
    let mut g = Synthetic {
        next: args.seed ^ 0xE3,
    };
    let experiences = synthetic_experiences(&mut g, args.dim);
    writeln!(
        out,
        "retrieval benchmark: {} scenario vectors from simulated IDM episodes, {} distinct experiences, {}-d embeddings, 1 thread (prepared in {:.1} s)",
        pool.len(),
        experiences.len(),
        args.dim,
        start.elapsed().as_secs_f64()
    )?;
    writeln!(
        out,
        "| records per block | memory | search | queries | p50 (µs) | p99 (µs) | mean candidates | fallbacks |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|")?;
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
                let timing =
                    time_queries(&memory, &pool, &experiences, mode, linear, queries, &mut g)?;
                let key = RowKey {
                    records_per_block: n,
                    label,
                    partitioned: mode == RetrievalMode::TwoLayer,
                    records,
                    search: if linear { "linear scan" } else { "k-d tree" },
                };
                let row = timing.report(&key, out)?;
                if !linear {
                    p50[m] = row.p50_us;
                }
                json_rows.push(row);
            }
        }
        let (write_s, load_s) = if n <= args.store_up_to {
            let (write_s, load_s) = store_round_trip(&memory, n, args.dim)?;
            (Some(write_s), Some(load_s))
        } else {
            (None, None)
        };
        build_rows.push((n, build_s, write_s, load_s, p50));
    }
    if let Some(path) = &args.json {
        write_rows_json(path, &args.command, json_rows, out)?;
    }
    hnsw_comparison(args, &pool, &experiences, out)?;
    write_build_rows(&build_rows, out)?;
    crate::concatenated::concatenated_comparison(args, &pool, &experiences, out)
}

/// One memory size's build and storage costs, and the p50 of each retrieval mode.
type BuildRow = (usize, f64, Option<f64>, Option<f64>, [f64; 2]);

fn write_rows_json(
    path: &std::path::Path,
    command: &str,
    rows: Vec<evaluation::run_file::RetrievalRow>,
    out: &mut dyn Write,
) -> Result<()> {
    let path = evaluation::prepare_output(path)?;
    let bench = evaluation::run_file::RetrievalBench {
        machine: evaluation::run_file::machine(),
        command: command.to_string(),
        rows,
    };
    std::fs::write(&path, serde_json::to_string_pretty(&bench)?).map_err(EvalError::io(&path))?;
    writeln!(out, "retrieval rows written to {}", path.display())?;
    Ok(())
}

fn write_build_rows(build_rows: &[BuildRow], out: &mut dyn Write) -> Result<()> {
    writeln!(
        out,
        "\n| records per block | index build, all blocks (s) | SQLite write of one block (s) | SQLite open + check + load + index (s) | partition speed-up at p50 |"
    )?;
    writeln!(out, "|---|---|---|---|---|")?;
    for &(n, build_s, write_s, load_s, p50) in build_rows {
        let fmt = |x: Option<f64>| x.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into());
        writeln!(
            out,
            "| {n} | {build_s:.2} | {} | {} | {:.0}% |",
            fmt(write_s),
            fmt(load_s),
            100.0 * (p50[1] - p50[0]) / p50[1]
        )?;
    }
    Ok(())
}

/// Layer 1 alone, exact k-d tree against HNSW on the same block: latency, build, recall.
fn hnsw_comparison(
    args: &RetrievalOptions,
    pool: &[memory_index::ScenarioFeatures],
    experiences: &[(memory_index::Experience, Vec<f32>)],
    out: &mut dyn Write,
) -> Result<()> {
    use hnsw_rs::prelude::{DistL1, Hnsw};
    use memory_index::kdtree::KdTree;
    let config = memory_index::RetrievalConfig::default();
    writeln!(
        out,
        "\nlayer 1 alone (k = {}, radius {}), one style block:",
        config.max_candidates, config.radius
    )?;
    writeln!(
        out,
        "| records | index | build (s) | p50 (µs) | p99 (µs) | recall of the exact candidate set |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|")?;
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
        let LayerOneRun {
            mut tree_times,
            mut hnsw_times,
            recall,
        } = run_layer_one_queries(args, pool, &config, &points, &tree, &hnsw);
        writeln!(
            out,
            "| {n} | exact k-d tree | {tree_build:.2} | {:.2} | {:.2} | 1.000 |",
            percentile_us(&mut tree_times, 0.5),
            percentile_us(&mut tree_times, 0.99)
        )?;
        writeln!(
            out,
            "| {n} | HNSW (M 16, ef_c 200, ef 64, {} threads) | {hnsw_build:.2} | {:.2} | {:.2} | {recall:.3} |",
            rayon::current_num_threads(),
            percentile_us(&mut hnsw_times, 0.5),
            percentile_us(&mut hnsw_times, 0.99)
        )?;
    }
    Ok(())
}

/// Layer-1 latencies of one block's exact k-d tree and HNSW index, in seconds per query.
struct LayerOneRun {
    tree_times: Vec<f64>,
    hnsw_times: Vec<f64>,
    /// Share of the exact candidates (by distance) that HNSW also found.
    recall: f64,
}

/// Runs the same random pool queries (at most 5000) on the exact k-d tree and on HNSW over
/// `points`, timing each and counting how much of the exact candidate set HNSW reaches.
fn run_layer_one_queries(
    args: &RetrievalOptions,
    pool: &[memory_index::ScenarioFeatures],
    config: &memory_index::RetrievalConfig,
    points: &[[f32; 5]],
    tree: &memory_index::kdtree::KdTree,
    hnsw: &hnsw_rs::prelude::Hnsw<'_, f32, hnsw_rs::prelude::DistL1>,
) -> LayerOneRun {
    use memory_index::kdtree::Candidates;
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
    LayerOneRun {
        tree_times,
        hnsw_times,
        recall,
    }
}
