//! `actor-reasoner memory {stats,inspect,export,import}`: look after a memory file.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use ipc_schema::{DrivingStyle, MetaAction, ScenarioKind};
use memory_index::{MemoryStore, RetrievalConfig};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum MemoryCommand {
    /// Counts per block and action.
    Stats {
        /// The memory file.
        file: PathBuf,
    },
    /// A sample of records.
    Inspect {
        /// The memory file.
        file: PathBuf,
        /// How many records to show (spread evenly over the file).
        #[arg(long, default_value_t = 10)]
        limit: usize,
    },
    /// Every record as one JSON line (with its embedding).
    Export {
        /// The memory file.
        file: PathBuf,
        /// Where the JSON lines go.
        #[arg(long)]
        out: PathBuf,
        /// Leave the embeddings out and compress (gzip): what the repository ships; `import`
        /// embeds the texts again.
        #[arg(long)]
        compact: bool,
    },
    /// Appends JSON-lines records (as `export` writes them) to a memory file, creating it if
    /// needed; one transaction per batch, so an interrupted import keeps every finished batch.
    Import(ImportArgs),
}

#[derive(Args, Debug)]
pub struct ImportArgs {
    /// The memory file (created if missing).
    pub file: PathBuf,
    /// The JSON lines to import (as `export` writes them).
    #[arg(long)]
    pub from: PathBuf,
    /// Records per transaction.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub batch: u64,
}

pub fn run(command: MemoryCommand) -> Result<()> {
    match command {
        MemoryCommand::Stats { file } => stats(&file),
        MemoryCommand::Inspect { file, limit } => inspect(&file, limit),
        MemoryCommand::Export { file, out, compact } => export(&file, &out, compact),
        MemoryCommand::Import(args) => import(&args),
    }
}

fn stats(file: &std::path::Path) -> Result<()> {
    let store = MemoryStore::open_read_only(file)?;
    let memory = store.load(RetrievalConfig::default())?;
    let mut counts: BTreeMap<(ScenarioKind, DrivingStyle), BTreeMap<MetaAction, usize>> =
        BTreeMap::new();
    // Per block: records reflected on, and those whose action reflection changed.
    let mut reflected: BTreeMap<(ScenarioKind, DrivingStyle), (usize, usize)> = BTreeMap::new();
    for r in memory.records() {
        let block = (r.provenance.scenario, r.block_style);
        *counts
            .entry(block)
            .or_default()
            .entry(r.action)
            .or_default() += 1;
        if let Some(reflection) = &r.provenance.reflection {
            let entry = reflected.entry(block).or_default();
            entry.0 += 1;
            entry.1 += usize::from(reflection.original != r.action);
        }
    }
    let size = std::fs::metadata(file).map(|m| m.len()).unwrap_or(0);
    println!(
        "{}: {} records, {} distinct experiences, {}-d embeddings, {:.1} MiB",
        file.display(),
        memory.len(),
        memory.experience_count(),
        memory.dim(),
        size as f64 / (1024.0 * 1024.0)
    );
    println!(
        "| scenario | block (style) | records | idle | faster | slower | reflected (action changed) |"
    );
    println!("|---|---|---|---|---|---|---|");
    for ((scenario, style), actions) in &counts {
        let get = |a: MetaAction| actions.get(&a).copied().unwrap_or(0);
        let (seen, changed) = reflected
            .get(&(*scenario, *style))
            .copied()
            .unwrap_or_default();
        println!(
            "| {scenario} | {style} | {} | {} | {} | {} | {seen} ({changed}) |",
            actions.values().sum::<usize>(),
            get(MetaAction::Idle),
            get(MetaAction::Faster),
            get(MetaAction::Slower)
        );
    }
    Ok(())
}

fn inspect(file: &std::path::Path, limit: usize) -> Result<()> {
    let store = MemoryStore::open_read_only(file)?;
    let memory = store.load(RetrievalConfig::default())?;
    let n = memory.len();
    if n == 0 {
        println!("{}: empty memory", file.display());
        return Ok(());
    }
    let step = (n / limit.max(1)).max(1);
    for r in memory.records().iter().step_by(step).take(limit) {
        let f = r.features.0;
        println!(
            "#{} {}/{} {:>6} | S = [sign {:+.0}, av_to_cp {:.1} m, dTTCP {:.1} s, dDist {:.1} m, dV {:.1} m/s] | {} | seed {} step {} model {}",
            r.id,
            r.provenance.scenario,
            r.block_style,
            r.action.to_string(),
            f[0],
            f[1],
            f[2],
            f[3],
            f[4],
            memory.experience_text(r.experience_index),
            r.provenance.episode_seed,
            r.provenance.step,
            r.provenance.model_tag
        );
    }
    Ok(())
}

fn export(file: &std::path::Path, out: &std::path::Path, compact: bool) -> Result<()> {
    let out_path = crate::prepare_output(out)?;
    let n = if compact {
        memory_index::export_compact(file, &out_path)?
    } else {
        memory_index::export_jsonl(file, &out_path)?
    };
    println!("{n} records exported to {}", out_path.display());
    Ok(())
}

fn import(args: &ImportArgs) -> Result<()> {
    let mut stdout = std::io::stdout();
    let input = std::fs::File::open(&args.from)
        .with_context(|| format!("opening {}", args.from.display()))?;
    // Loaded only if a record comes without its embedding (a compact export).
    let embedder: std::cell::OnceCell<Option<embedder::Embedder>> = std::cell::OnceCell::new();
    let embed = |text: &str| -> std::result::Result<Vec<f32>, String> {
        let loaded = embedder.get_or_init(|| crate::intent_cmd::embedder().ok());
        match loaded {
            Some(e) => e.embed_cached(text).map_err(|e| e.to_string()),
            None => Err("the embedder is not installed (run `actor-reasoner models fetch`)".into()),
        }
    };
    memory_index::import_records(
        std::io::BufReader::new(input),
        &args.from,
        &args.file,
        args.batch as usize,
        Some(&embed),
        |committed| {
            // One line per committed batch: a progress report, and what survives an interruption.
            println!("committed {committed} records");
            let _ = stdout.flush();
        },
    )?;
    Ok(())
}
