//! `actor-reasoner eval`: seeded episodes under each policy, a summary table, JSON lines, plots.

use crate::reasoner_styles::{Asker, ReasonerStyleRow, ReasonerStyleScore};
use crate::{ScenarioArg, plots, prepare_output};
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use evaluation::observer_eval::{ObserverScore, run_observed_episode_with};
use indicatif::{ProgressBar, ProgressStyle};
use ipc_schema::DrivingStyle;
use ipc_schema::ScenarioKind;
use rayon::prelude::*;
use reasoner::ObserverConfig;
use reasoner::calibration::TrajectoryStep;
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

/// Every policy `eval` can run.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum EvalPolicy {
    Idm,
    Game,
    Naive,
    /// The Actor-Reasoner: the Actor from memory, the Reasoner in parallel.
    ActorReasoner,
    /// ...with silent humans.
    ArNoInstructions,
    /// ...searching one block for every style.
    ArNoPartition,
    /// ...with scenario and experience concatenated in one cosine search.
    ArNoTwoLayer,
    /// The Reasoner decides every action itself at its real latency, no memory.
    ReasonerOnly,
}

impl EvalPolicy {
    pub fn baseline(self) -> Option<BaselineKind> {
        match self {
            EvalPolicy::Idm => Some(BaselineKind::Idm),
            EvalPolicy::Game => Some(BaselineKind::Game),
            EvalPolicy::Naive => Some(BaselineKind::Naive),
            _ => None,
        }
    }

    pub fn variant(self) -> Option<evaluation::Variant> {
        match self {
            EvalPolicy::ActorReasoner => Some(evaluation::Variant::Full),
            EvalPolicy::ArNoInstructions => Some(evaluation::Variant::NoInstructions),
            EvalPolicy::ArNoPartition => Some(evaluation::Variant::NoPartition),
            EvalPolicy::ArNoTwoLayer => Some(evaluation::Variant::NoTwoLayer),
            EvalPolicy::ReasonerOnly => Some(evaluation::Variant::ReasonerOnly),
            _ => None,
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
    /// One or more policies, comma separated: baselines, and the Actor-Reasoner with its
    /// ablations and the Reasoner-only driver (these need --memory).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "idm")]
    pub policy: Vec<EvalPolicy>,
    #[command(flatten)]
    pub agent: crate::agent_eval::AgentArgs,
    #[command(flatten)]
    pub phrases: crate::intent_cmd::PhraseArgs,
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
    /// Keep this run in a results directory for `actor-reasoner report`: NAME.run.json (how it
    /// was run, its aggregates) and NAME.episodes.jsonl (every episode).
    #[arg(long)]
    pub results: Option<PathBuf>,
    /// The run's name in --results (default: scenario, humans, policies and seed).
    #[arg(long, requires = "results")]
    pub name: Option<String>,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Scale every human style's safety weight (w_ttc) by this factor: 1.25 makes every
    /// human brake from 25 % farther, 0.8 from 20 % closer. Observers and the AV keep assuming
    /// the reference humans, so this measures robustness to a mis-calibrated human model.
    #[arg(long, default_value_t = 1.0)]
    pub hv_caution_scale: f64,
    /// Boundedly rational humans: actions drawn with probability proportional to
    /// exp(BETA * reward) instead of the best one.
    #[arg(long)]
    pub human_rationality: Option<f64>,
    /// Write every human's per-step state and acceleration here (JSON lines, the input of
    /// `actor-reasoner calibrate`).
    #[arg(long)]
    pub trajectories: Option<PathBuf>,
    /// On the baseline runs, also ask the Reasoner (deployment mode, its LLM's answers scored
    /// but given no weight) at 1, 2 and 3 s into each encounter, and score the LLM's own style
    /// and the verdict's beside the motion observer (about a second a call on 2 cores).
    #[arg(long)]
    pub reasoner_styles: bool,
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

/// Times after the interaction began at which the style observer is scored: the issue's
/// 1, 2 and 3 s, and 20 s (an episode's length: "by the end", for the ceiling).
const OBSERVER_AT_S: [f64; 4] = [1.0, 2.0, 3.0, 20.0];

/// One episode with style observers watching every human: scores per true style and
/// overall, and the Reasoner's beside them when it was asked.
type Observed = (
    EpisodeRecord,
    Vec<ObserverScore>,
    Vec<TrajectoryStep>,
    ReasonerStyleScore,
);

fn run_observed(
    kind: EpisodeKind,
    policy: BaselineKind,
    run_seed: u64,
    episode: u64,
    config: &WorldConfig,
    record: bool,
    reasoner: Option<&mut reasoner::Reasoner>,
) -> Result<Observed> {
    let mut asker = reasoner.map(Asker::new);
    let (mut tracker, run) = run_observed_episode_with(
        kind,
        policy,
        run_seed,
        episode,
        config,
        &ObserverConfig::default(),
        record,
        &mut |world, observers| {
            if let Some(asker) = asker.as_mut() {
                asker.on_step(world, observers);
            }
        },
    )?;
    let mut reasoner_score = ReasonerStyleScore::new();
    if let Some(asker) = &asker {
        reasoner_score.add(&asker.answers, &run.record.spec.hvs);
    }
    let steps = tracker.recorded.take().unwrap_or_default();
    let scores = std::iter::once(None)
        .chain(DrivingStyle::ALL.iter().map(|s| Some(*s)))
        .map(|only| {
            let mut score = ObserverScore::new(&OBSERVER_AT_S);
            score.add_only(&tracker, &run.record, only);
            score
        })
        .collect();
    Ok((run.record, scores, steps, reasoner_score))
}

/// The Reasoner that `--reasoner-styles` asks (one per worker thread).
fn styles_reasoner(args: &EvalArgs) -> Result<reasoner::Reasoner> {
    let mut reasoner = reasoner::loader::load_reasoner(&reasoner::loader::ReasonerSpec {
        model: args.agent.model.clone(),
        llm_weight: Some(crate::reasoner_styles::SCORED_LLM_WEIGHT),
        weights: args.agent.weights,
        ..reasoner::loader::ReasonerSpec::deployment()
    })?;
    reasoner.reset();
    Ok(reasoner)
}

pub fn run(args: EvalArgs) -> Result<()> {
    let started = std::time::Instant::now();
    let started_unix_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let scenarios = args.scenario.kinds();
    let hv_count = args.hvs as usize;
    if hv_count > 1 && scenarios.iter().any(|s| *s != ScenarioKind::Intersection) {
        bail!(
            "--hvs {hv_count} is only available with --scenario intersection (the other scenarios have one human)"
        );
    }
    let mut policies = args.policy.clone();
    policies.dedup();
    if !(args.hv_caution_scale.is_finite() && args.hv_caution_scale > 0.0) {
        bail!(
            "--hv-caution-scale must be a positive number, got {}",
            args.hv_caution_scale
        );
    }
    if let Some(beta) = args.human_rationality
        && !(beta.is_finite() && beta > 0.0)
    {
        bail!("--human-rationality must be a positive number, got {beta}");
    }
    let mut config = WorldConfig {
        human_rationality: args.human_rationality,
        phrase_book: args.phrases.book(crate::intent_cmd::SplitArg::Heldout)?,
        ..WorldConfig::default()
    };
    for style in &mut config.game.styles {
        style.weights.ttc *= args.hv_caution_scale;
    }
    // The observed baseline runs also replay every step under each style, for the ceiling
    // printed beside the observer; the Actor-Reasoner runs have no use for it.
    let observed_config = WorldConfig {
        keep_counterfactuals: true,
        ..config.clone()
    };
    let baselines: Vec<BaselineKind> = policies.iter().filter_map(|p| p.baseline()).collect();
    let variants: Vec<evaluation::Variant> = policies.iter().filter_map(|p| p.variant()).collect();
    let jobs: Vec<(ScenarioKind, BaselineKind)> = scenarios
        .iter()
        .flat_map(|s| baselines.iter().map(move |p| (*s, *p)))
        .collect();
    // Validated before any episode runs, so a missing memory fails at once.
    let agent_setup = if variants.is_empty() {
        None
    } else {
        Some(crate::agent_eval::AgentSetup::load(
            &args.agent,
            &variants,
            hv_count,
        )?)
    };
    let total = (jobs.len() + scenarios.len() * variants.len()) as u64 * args.episodes;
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
    let run_name = match &args.name {
        Some(name) => name.clone(),
        None => default_run_name(&args),
    };
    crate::results::check_name(&run_name)?;
    let mut results_episodes = match &args.results {
        Some(dir) => Some(create_writer(&crate::results::episodes_path(
            dir, &run_name,
        ))?),
        None => None,
    };
    let mut out = args.out.as_deref().map(create_writer).transpose()?;
    let mut trajectories = args
        .trajectories
        .as_deref()
        .map(create_writer)
        .transpose()?;
    let mut all_records: Vec<EpisodeRecord> = Vec::new();
    let mut observer_rows: Vec<(ScenarioKind, &str, Vec<ObserverScore>)> = Vec::new();
    let mut reasoner_rows: Vec<ReasonerStyleRow> = Vec::new();
    // Loaded once up front so that a missing model fails before any episode runs.
    let styles_model_tag = if args.reasoner_styles && !baselines.is_empty() {
        styles_reasoner(&args)?.model_tag()
    } else {
        String::new()
    };
    for (scenario, policy) in &jobs {
        progress.set_message(format!("{scenario}/{}", policy.as_str()));
        let kind = EpisodeKind {
            scenario: *scenario,
            hv_count,
            style: None,
        };
        let record_trajectories = trajectories.is_some();
        let one = |episode: u64, reasoner: Option<&mut reasoner::Reasoner>| {
            let run = run_observed(
                kind,
                *policy,
                args.seed,
                episode,
                &observed_config,
                record_trajectories,
                reasoner,
            );
            progress.inc(1);
            run
        };
        let observed: Vec<Observed> = if args.reasoner_styles {
            // One Reasoner per worker, each taking every n-th episode.
            let workers = (rayon::current_num_threads() as u64).clamp(1, args.episodes);
            let mut numbered: Vec<(u64, Observed)> = (0..workers)
                .into_par_iter()
                .map(|worker| -> Result<Vec<(u64, Observed)>> {
                    let mut reasoner = styles_reasoner(&args)?;
                    (worker..args.episodes)
                        .step_by(workers as usize)
                        .map(|episode| one(episode, Some(&mut reasoner)).map(|r| (episode, r)))
                        .collect()
                })
                .collect::<Result<Vec<_>>>()?
                .into_iter()
                .flatten()
                .collect();
            numbered.sort_by_key(|(episode, _)| *episode);
            numbered.into_iter().map(|(_, o)| o).collect()
        } else {
            (0..args.episodes)
                .into_par_iter()
                .map(|episode| one(episode, None))
                .collect::<Result<_>>()?
        };
        let mut scores: Vec<ObserverScore> =
            (0..4).map(|_| ObserverScore::new(&OBSERVER_AT_S)).collect();
        let mut records = Vec::with_capacity(observed.len());
        let mut reasoner_score = ReasonerStyleScore::new();
        for (record, episode_scores, steps, episode_reasoner) in observed {
            reasoner_score.merge(&episode_reasoner);
            if let Some(w) = trajectories.as_mut() {
                for step in &steps {
                    serde_json::to_writer(&mut *w, step)?;
                    w.write_all(b"\n")?;
                }
            }
            for (total, s) in scores.iter_mut().zip(&episode_scores) {
                total.merge(s);
            }
            records.push(record);
        }
        observer_rows.push((*scenario, policy.as_str(), scores));
        if args.reasoner_styles {
            reasoner_rows.push(ReasonerStyleRow {
                scenario: *scenario,
                policy: policy.as_str().to_string(),
                model_tag: styles_model_tag.clone(),
                score: reasoner_score,
            });
        }
        for w in out.iter_mut().chain(results_episodes.iter_mut()) {
            write_lines(w, &records)?;
        }
        all_records.extend(records);
    }
    let mut agent_reports = Vec::new();
    let agent_model_tag = agent_setup.as_ref().and_then(|s| s.model_tag());
    let agent_memory = match (&agent_setup, &args.agent.memory) {
        (Some(setup), Some(path)) => Some(memory_info(path, setup.memory_blocks())),
        _ => None,
    };
    if let Some(mut setup) = agent_setup {
        for scenario in &scenarios {
            for variant in &variants {
                progress.set_message(format!("{scenario}/{}", variant.as_str()));
                let (records, report) = setup.run(
                    *scenario,
                    *variant,
                    args.episodes,
                    args.seed,
                    &config,
                    &progress,
                )?;
                for w in out.iter_mut().chain(results_episodes.iter_mut()) {
                    write_lines(w, &records)?;
                }
                all_records.extend(records);
                agent_reports.push(report);
            }
        }
    }
    progress.finish_and_clear();
    for mut w in out.into_iter().chain(results_episodes) {
        w.flush()?;
    }
    if let Some(mut w) = trajectories {
        w.flush()?;
    }
    let names: Vec<(ScenarioKind, &str)> = jobs
        .iter()
        .map(|(s, p)| (*s, p.as_str()))
        .chain(
            scenarios
                .iter()
                .flat_map(|s| variants.iter().map(move |v| (*s, v.as_str()))),
        )
        .collect();
    let summaries: Vec<Summary> = names
        .iter()
        .filter_map(|(scenario, name)| {
            let name = *name;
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
    if !agent_reports.is_empty() {
        print!("\n{}", crate::agent_eval::report_table(&agent_reports));
    }
    println!(
        "\nstyle observer alone (motion evidence, baseline runs), accuracy at 1 / 2 / 3 s after the interaction began; ceiling: the best accuracy any observer of motion can reach by then (a perfect observer that knows the simulator's humans, replays every step under each style, and names the likeliest of the styles still possible); pinned down: every other style ruled out:\n"
    );
    println!(
        "| scenario | policy | true style | humans | style 1 s | style 2 s | style 3 s | intent 1 s | intent 2 s | intent 3 s | ceiling 1 s | ceiling 2 s | ceiling 3 s | ceiling by the end | pinned down by 3 s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (scenario, policy, scores) in &observer_rows {
        for (k, score) in scores.iter().enumerate() {
            let label = if k == 0 {
                "all".to_string()
            } else {
                DrivingStyle::ALL[k - 1].to_string()
            };
            let ceiling = |k: usize| score.best_style_share(k).map_or("-".into(), pct);
            println!(
                "| {scenario} | {policy} | {label} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                score.style_total[0],
                pct(score.style_accuracy(0)),
                pct(score.style_accuracy(1)),
                pct(score.style_accuracy(2)),
                pct(score.intent_accuracy(0)),
                pct(score.intent_accuracy(1)),
                pct(score.intent_accuracy(2)),
                ceiling(0),
                ceiling(1),
                ceiling(2),
                ceiling(3),
                score.identified_share(2).map_or("-".into(), pct),
            );
        }
    }
    if !reasoner_rows.is_empty() {
        println!(
            "\nthe Reasoner beside the observer on the same encounters (asked at 1 / 2 / 3 s after the interaction began; the LLM's own style answer, and the verdict's, which fuses it with the observer):\n"
        );
        println!(
            "| scenario | policy | model | verdict 1 s | verdict 2 s | verdict 3 s | LLM alone 1 s | LLM alone 2 s | LLM alone 3 s |"
        );
        println!("|---|---|---|---|---|---|---|---|---|");
        for row in &reasoner_rows {
            let (verdict, llm) = crate::reasoner_styles::cells(&row.score);
            println!(
                "| {} | {} | {} | {} | {} |",
                row.scenario,
                row.policy,
                row.model_tag,
                verdict.join(" | "),
                llm.join(" | ")
            );
        }
    }
    if let Some(out) = &args.out {
        println!("\nper-episode JSON lines: {}", out.display());
    }
    if let Some(dir) = &args.results {
        let run = crate::results::RunFile {
            schema: crate::results::RUN_SCHEMA,
            name: run_name.clone(),
            command: command_line(),
            started_unix_s,
            wall_s: started.elapsed().as_secs_f64(),
            machine: crate::results::machine(),
            seed: args.seed,
            episodes: args.episodes,
            hvs: hv_count,
            hv_caution_scale: args.hv_caution_scale,
            human_rationality: args.human_rationality,
            phrases: args.phrases.describe(crate::intent_cmd::SplitArg::Heldout),
            reasoner_latency_ms: args.agent.reasoner_latency_ms,
            empty_layer: args.agent.empty_layer.to_string(),
            guard: args.agent.guard,
            model_tag: agent_model_tag,
            memory: agent_memory,
            summaries: summaries.clone(),
            agent: agent_reports.clone(),
            reasoner_styles: reasoner_rows.clone(),
            observer: observer_rows
                .iter()
                .flat_map(|(scenario, policy, scores)| {
                    scores
                        .iter()
                        .enumerate()
                        .map(|(k, score)| crate::results::ObserverRow {
                            scenario: *scenario,
                            policy: policy.to_string(),
                            true_style: k.checked_sub(1).map(|i| DrivingStyle::ALL[i]),
                            score: score.clone(),
                        })
                })
                .collect(),
        };
        let path = crate::results::write_run(dir, &run)?;
        println!(
            "results: {} (for `actor-reasoner report --results {}`)",
            path.display(),
            dir.display()
        );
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

fn write_lines(w: &mut impl Write, records: &[EpisodeRecord]) -> Result<()> {
    for record in records {
        serde_json::to_writer(&mut *w, record)?;
        w.write_all(b"\n")?;
    }
    Ok(())
}

fn default_run_name(args: &EvalArgs) -> String {
    let policies: Vec<String> = args
        .policy
        .iter()
        .filter_map(|p| p.to_possible_value().map(|v| v.get_name().to_string()))
        .collect();
    let scenario = args
        .scenario
        .to_possible_value()
        .map(|v| v.get_name().to_string())
        .unwrap_or_default();
    format!(
        "{scenario}-{}hv-{}-s{}",
        args.hvs,
        policies.join("_"),
        args.seed
    )
}

/// The command as typed, arguments with spaces quoted.
pub fn command_line() -> String {
    std::env::args()
        .enumerate()
        .map(|(i, a)| {
            let a = if i == 0 {
                "actor-reasoner".to_string()
            } else {
                a
            };
            if a.contains(char::is_whitespace) || a.is_empty() {
                format!("'{a}'")
            } else {
                a
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn memory_info(
    path: &std::path::Path,
    blocks: Vec<(ScenarioKind, DrivingStyle, usize)>,
) -> crate::results::MemoryInfo {
    let trained = std::fs::read_to_string(evaluation::train::progress_path(path))
        .ok()
        .and_then(|text| serde_json::from_str(&text).ok());
    crate::results::MemoryInfo {
        path: path.display().to_string(),
        records: blocks.iter().map(|(_, _, n)| n).sum(),
        blocks,
        trained,
    }
}

/// A buffered file for JSON lines, creating its directory.
fn create_writer(path: &std::path::Path) -> Result<std::io::BufWriter<std::fs::File>> {
    let path = prepare_output(path)?;
    Ok(std::io::BufWriter::new(
        std::fs::File::create(&path)
            .with_context(|| format!("cannot create {}", path.display()))?,
    ))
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
