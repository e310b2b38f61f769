//! `actor-reasoner eval`: seeded episodes under each policy, a summary table, JSON lines, plots.

use crate::{ScenarioArg, plots, prepare_output};
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use ipc_schema::ScenarioKind;
use rayon::prelude::*;
use sim::{BaselineKind, EpisodeKind, EpisodeRecord, Summary, WorldConfig};
use std::io::Write;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum PolicyArg {
    /// IDM with priority-aware gap acceptance (P-IDM-like).
    Idm,
    /// The non-cooperative Bayesian game, played by the AV.
    Game,
    /// Constant speed, never reacts.
    Naive,
}

impl PolicyArg {
    pub fn baseline(self) -> BaselineKind {
        match self {
            PolicyArg::Idm => BaselineKind::Idm,
            PolicyArg::Game => BaselineKind::Game,
            PolicyArg::Naive => BaselineKind::Naive,
        }
    }
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    #[arg(long, value_enum, default_value = "all")]
    pub scenario: ScenarioArg,
    /// Human drivers per episode: 1 (every scenario) or up to 3 (intersection).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=3))]
    pub hvs: u8,
    /// One or more policies, comma separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "idm")]
    pub policy: Vec<PolicyArg>,
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write one JSON line per episode here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write plots (SVG) into this directory.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs one episode of a baseline; shared with the benchmark.
pub fn run_one(
    kind: EpisodeKind,
    policy: BaselineKind,
    run_seed: u64,
    episode: u64,
    config: &WorldConfig,
    full_length: bool,
    record_trajectory: bool,
) -> Result<sim::EpisodeRun> {
    Ok(sim::run_baseline_episode(
        kind,
        policy,
        run_seed,
        episode,
        config,
        full_length,
        record_trajectory,
    )?)
}

pub fn run(args: EvalArgs) -> Result<()> {
    let scenarios = args.scenario.kinds();
    let hv_count = args.hvs as usize;
    if hv_count > 1 && scenarios.iter().any(|s| *s != ScenarioKind::Intersection) {
        bail!(
            "--hvs {hv_count} is only available with --scenario intersection (the other scenarios have one human)"
        );
    }
    let mut policies = args.policy.clone();
    policies.dedup();
    let config = WorldConfig::default();
    let jobs: Vec<(ScenarioKind, PolicyArg)> = scenarios
        .iter()
        .flat_map(|s| policies.iter().map(move |p| (*s, *p)))
        .collect();
    let total = jobs.len() as u64 * args.episodes;
    let progress = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    progress.set_style(
        ProgressStyle::with_template(
            "{spinner} {msg:<24} [{bar:40}] {pos}/{len} episodes ({per_sec}, eta {eta})",
        )
        .map_err(|e| anyhow::anyhow!("progress template: {e}"))?
        .progress_chars("=> "),
    );
    let mut out = match &args.out {
        Some(path) => {
            let path = prepare_output(path)?;
            Some(std::io::BufWriter::new(
                std::fs::File::create(&path)
                    .with_context(|| format!("cannot create {}", path.display()))?,
            ))
        }
        None => None,
    };
    let mut all_records: Vec<EpisodeRecord> = Vec::new();
    for (scenario, policy) in &jobs {
        progress.set_message(format!("{scenario}/{}", policy.baseline().as_str()));
        let kind = EpisodeKind {
            scenario: *scenario,
            hv_count,
            style: None,
        };
        let records: Vec<EpisodeRecord> = (0..args.episodes)
            .into_par_iter()
            .map(|episode| {
                let run = run_one(
                    kind,
                    policy.baseline(),
                    args.seed,
                    episode,
                    &config,
                    false,
                    false,
                );
                progress.inc(1);
                run.map(|r| r.record)
            })
            .collect::<Result<_>>()?;
        if let Some(out) = out.as_mut() {
            for record in &records {
                serde_json::to_writer(&mut *out, record)?;
                out.write_all(b"\n")?;
            }
        }
        all_records.extend(records);
    }
    progress.finish_and_clear();
    if let Some(mut out) = out {
        out.flush()?;
    }
    let summaries: Vec<Summary> = jobs
        .iter()
        .filter_map(|(scenario, policy)| {
            let name = policy.baseline().as_str();
            let group: Vec<&EpisodeRecord> = all_records
                .iter()
                .filter(|r| r.scenario == *scenario && r.policy == name)
                .collect();
            Summary::of(&group)
        })
        .collect();
    println!(
        "{} episodes per row, seed {}, {} human driver{}\n",
        args.episodes,
        args.seed,
        hv_count,
        if hv_count == 1 { "" } else { "s" }
    );
    print!("{}", summary_table(&summaries));
    if let Some(out) = &args.out {
        println!("\nper-episode JSON lines: {}", out.display());
    }
    if let Some(dir) = &args.plots {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let written = plots::write_all(
            dir,
            &summaries,
            &all_records,
            |scenario, policy, episode| {
                let kind = EpisodeKind {
                    scenario,
                    hv_count,
                    style: None,
                };
                run_one(kind, policy, args.seed, episode, &config, false, true)
            },
        )?;
        for path in written {
            println!("plot: {}", path.display());
        }
    }
    Ok(())
}

fn pct(x: f64) -> String {
    format!("{:.1}%", 100.0 * x)
}

/// The summary as a fixed-width text table (also valid Markdown).
pub fn summary_table(summaries: &[Summary]) -> String {
    let header = [
        "scenario",
        "hvs",
        "policy",
        "episodes",
        "success",
        "collisions",
        "deadlocks",
        "timeouts",
        "interactions",
        "dangerous",
        "PET<1.5s",
        "PET p5/p50/p95 (s)",
        "min TTC p50 (s)",
        "speed avg/max/min (m/s)",
        "exit (s)",
    ];
    let rows: Vec<Vec<String>> = summaries
        .iter()
        .map(|s| {
            vec![
                s.scenario.to_string(),
                s.hv_count.to_string(),
                s.policy.clone(),
                s.episodes.to_string(),
                pct(s.success_rate()),
                s.collisions.to_string(),
                s.deadlocks.to_string(),
                s.timeouts.to_string(),
                s.interactions.to_string(),
                pct(s.dangerous_rate()),
                pct(s.risky_pet_rate()),
                s.pet_quantiles_s
                    .map(|q| format!("{:.2}/{:.2}/{:.2}", q[0], q[2], q[4]))
                    .unwrap_or_else(|| "-".into()),
                s.min_ttc_median_s
                    .map(|t| format!("{t:.2}"))
                    .unwrap_or_else(|| "-".into()),
                format!(
                    "{:.2}/{:.2}/{:.2}",
                    s.speed_avg_mps, s.speed_max_mps, s.speed_min_mps
                ),
                s.time_to_exit_mean_s
                    .map(|t| format!("{t:.1}"))
                    .unwrap_or_else(|| "-".into()),
            ]
        })
        .collect();
    let mut widths: Vec<usize> = header.iter().map(|h| h.len()).collect();
    for row in &rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.len());
        }
    }
    let line = |cells: Vec<String>| {
        let padded: Vec<String> = cells
            .iter()
            .zip(&widths)
            .map(|(c, w)| format!("{c:<w$}"))
            .collect();
        format!("| {} |\n", padded.join(" | "))
    };
    let mut table = line(header.iter().map(|h| h.to_string()).collect());
    table += &line(widths.iter().map(|w| "-".repeat(*w)).collect());
    for row in rows {
        table += &line(row);
    }
    table
}
