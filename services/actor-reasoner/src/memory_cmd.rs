//! `actor-reasoner memory {stats,inspect,export,import}`: look after a memory file.

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use ipc_schema::{DrivingStyle, MetaAction, ScenarioKind};
use memory_index::{MemoryStore, NewRecord, RecordJson, RetrievalConfig};
use std::collections::BTreeMap;
use std::io::{BufRead, Write};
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
        MemoryCommand::Export { file, out } => export(&file, &out),
        MemoryCommand::Import(args) => import(&args),
    }
}

fn stats(file: &std::path::Path) -> Result<()> {
    let store = MemoryStore::open_read_only(file)?;
    let memory = store.load(RetrievalConfig::default())?;
    let mut counts: BTreeMap<(ScenarioKind, DrivingStyle), BTreeMap<MetaAction, usize>> =
        BTreeMap::new();
    for r in memory.records() {
        *counts
            .entry((r.provenance.scenario, r.block_style))
            .or_default()
            .entry(r.action)
            .or_default() += 1;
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
    println!("| scenario | block (style) | records | idle | faster | slower |");
    println!("|---|---|---|---|---|---|");
    for ((scenario, style), actions) in &counts {
        let get = |a: MetaAction| actions.get(&a).copied().unwrap_or(0);
        println!(
            "| {scenario} | {style} | {} | {} | {} | {} |",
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

fn export(file: &std::path::Path, out: &std::path::Path) -> Result<()> {
    let store = MemoryStore::open_read_only(file)?;
    let memory = store.load(RetrievalConfig::default())?;
    let out_path = crate::prepare_output(out)?;
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(&out_path)
            .with_context(|| format!("cannot create {}", out_path.display()))?,
    );
    for r in memory.records() {
        let line = RecordJson {
            id: Some(r.id),
            record: memory.to_new_record(r),
        };
        serde_json::to_writer(&mut w, &line)?;
        w.write_all(b"\n")?;
    }
    w.flush()?;
    println!(
        "{} records exported to {}",
        memory.len(),
        out_path.display()
    );
    Ok(())
}

fn import(args: &ImportArgs) -> Result<()> {
    let input = std::fs::File::open(&args.from)
        .with_context(|| format!("cannot open {}", args.from.display()))?;
    let mut store: Option<MemoryStore> = if args.file.exists() {
        Some(MemoryStore::open(&args.file)?)
    } else {
        None
    };
    let mut batch: Vec<NewRecord> = Vec::with_capacity(args.batch as usize);
    let mut committed = 0u64;
    let mut flush = |store: &mut Option<MemoryStore>, batch: &mut Vec<NewRecord>| -> Result<()> {
        if batch.is_empty() {
            return Ok(());
        }
        let s = match store {
            Some(s) => s,
            None => store.insert(MemoryStore::create(&args.file, batch[0].embedding.len())?),
        };
        s.append(batch)?;
        committed += batch.len() as u64;
        batch.clear();
        // One line per committed batch: a progress report, and what survives an interruption.
        println!("committed {committed} records");
        std::io::stdout().flush()?;
        Ok(())
    };
    for (line_no, line) in std::io::BufReader::new(input).lines().enumerate() {
        let line = line.with_context(|| {
            format!("{}: cannot read line {}", args.from.display(), line_no + 1)
        })?;
        if line.trim().is_empty() {
            continue;
        }
        let record: RecordJson = match serde_json::from_str(&line) {
            Ok(r) => r,
            Err(e) => bail!(
                "{} line {}: not a memory record: {e}",
                args.from.display(),
                line_no + 1
            ),
        };
        batch.push(record.record);
        if batch.len() as u64 >= args.batch {
            flush(&mut store, &mut batch)?;
        }
    }
    flush(&mut store, &mut batch)?;
    Ok(())
}
