//! `bench retrieval`, last table: the "without two-layer retrieval" ablation, whose one cosine
//! spans the style's whole block in the embedding's dimensions, searched exactly and through
//! HNSW on the same memory and queries. Where the two cross sets
//! `memory_index::ann::HNSW_MIN_BLOCK_RECORDS`.

use crate::Result;
use crate::retrieval::{RetrievalOptions, Synthetic, percentile_us, synthetic_memory};
use memory_index::{Query, RetrievalConfig, RetrievalMode, ScenarioFeatures};
use std::io::Write;
use std::time::Instant;

/// Exact and HNSW searches of one concatenated block per size, with the build time and the
/// share of queries where HNSW returned the exact best cosine.
pub(crate) fn concatenated_comparison(
    args: &RetrievalOptions,
    pool: &[ScenarioFeatures],
    experiences: &[(memory_index::Experience, Vec<f32>)],
    out: &mut dyn Write,
) -> Result<()> {
    let config = RetrievalConfig {
        hnsw_min_block_records: 0,
        ..RetrievalConfig::default()
    };
    let p = config.hnsw;
    writeln!(
        out,
        "\nwithout two-layer retrieval ([weighted S / 20, embedding], {}-d cosine), one style block:",
        args.dim + memory_index::SCENARIO_DIM
    )?;
    writeln!(
        out,
        "| records | search | queries | build (s) | p50 (µs) | p99 (µs) | recall of the exact best |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|")?;
    for &n in args.sizes.iter().filter(|&&n| n <= args.concatenated_up_to) {
        let mut memory = synthetic_memory(pool, experiences, n, args.dim, args.seed ^ n as u64)?;
        memory.set_config(config);
        let mut g = Synthetic {
            next: args.seed ^ 0xC0C,
        };
        // The exact scan costs the block times the dimensions: fewer queries at large sizes.
        let queries = args.queries.min((100_000_000 / n.max(1)).max(100));
        let query_of = |q: usize, g: &mut Synthetic| Query {
            scenario: ipc_schema::ScenarioKind::Intersection,
            style: ipc_schema::DrivingStyle::General,
            features: pool[(g.u64() % pool.len() as u64) as usize],
            experience_embedding: &experiences[q % experiences.len()].1,
        };
        let t = Instant::now();
        memory.retrieve(&query_of(0, &mut g), RetrievalMode::Concatenated, false)?;
        let build_s = t.elapsed().as_secs_f64();
        let (mut exact_s, mut hnsw_s) = (Vec::with_capacity(queries), Vec::with_capacity(queries));
        let mut found = 0usize;
        for q in 0..queries {
            let query = query_of(q, &mut g);
            let t = Instant::now();
            let exact = memory.retrieve(&query, RetrievalMode::Concatenated, true)?;
            exact_s.push(t.elapsed().as_secs_f64());
            let t = Instant::now();
            let approximate = memory.retrieve(&query, RetrievalMode::Concatenated, false)?;
            hnsw_s.push(t.elapsed().as_secs_f64());
            // By cosine: equal rows make record ids ambiguous.
            found += usize::from(approximate.cosine >= exact.cosine - 1e-5);
        }
        writeln!(
            out,
            "| {n} | exact scan | {queries} | 0.00 | {:.1} | {:.1} | 1.000 |",
            percentile_us(&mut exact_s, 0.5),
            percentile_us(&mut exact_s, 0.99)
        )?;
        writeln!(
            out,
            "| {n} | HNSW (M {}, ef_c {}, ef {}, {} threads to build) | {queries} | {build_s:.2} | {:.1} | {:.1} | {:.3} |",
            p.max_connections,
            p.ef_construction,
            p.ef_search,
            rayon::current_num_threads(),
            percentile_us(&mut hnsw_s, 0.5),
            percentile_us(&mut hnsw_s, 0.99),
            found as f64 / queries.max(1) as f64
        )?;
    }
    Ok(())
}
