//! The report's measurement sections: style and intent accuracy over time, retrieval against
//! reasoning time, and how each run was made.

use super::*;

fn accuracy_cell(correct: u64, total: u64) -> String {
    if total == 0 {
        "-".into()
    } else {
        format!("{:.0} % ({total})", 100.0 * correct as f64 / total as f64)
    }
}

/// The Reasoner's (and the motion observer's) style and intent against the simulator's truth.
pub(super) fn accuracy(
    md: &mut String,
    runs: &[RunFile],
    plot_dir: &Path,
    plot_link: &str,
) -> Result<()> {
    writeln!(
        md,
        "## Style and intent against the simulator's ground truth, over time\n\n\
         The latest verdict that had landed (after the Reasoner's latency) at 1, 2 and 3 s after \
         the episode began, against the human's true style and against who went through the \
         conflict first. Beside it, the motion observer alone on the baseline runs, \
         timed from the start of the interaction, and the ceiling any observer of motion faces: \
         the accuracy of a perfect observer that knows the simulator's humans, replays each step \
         under every style, and names the likeliest of the styles whose motion would have been \
         the same so far.\n"
    )?;
    writeln!(
        md,
        "| scenario | humans | source | style 1 s | style 2 s | style 3 s | intent 1 s | intent 2 s | intent 3 s | run |\n|---|---|---|---|---|---|---|---|---|---|"
    )?;
    let mut lines: Vec<(String, [Option<f64>; 3])> = Vec::new();
    for run in runs.iter().filter(|r| r.is_nominal()) {
        agent_rows(md, run, &mut lines)?;
        observer_rows(md, run)?;
    }
    reasoner_style_rows(md, runs)?;
    words_section(md, runs)?;
    if !lines.is_empty() {
        let name = "style_accuracy_over_time.svg";
        crate::plots::accuracy_over_time(&plot_dir.join(name), &lines)?;
        writeln!(md, "\n![style accuracy over time]({plot_link}/{name})")?;
    }
    writeln!(md)?;
    Ok(())
}

/// The Actor-Reasoner runs' verdicts over time; the full method's first run per scenario also
/// becomes a line of the plot.
fn agent_rows(
    md: &mut String,
    run: &RunFile,
    lines: &mut Vec<(String, [Option<f64>; 3])>,
) -> Result<()> {
    for a in &run.agent {
        writeln!(
            md,
            "| {} | {} | Reasoner verdict ({}) | {} | {} | {} | {} | {} | {} | `{}` |",
            a.scenario,
            run.hvs,
            a.policy,
            accuracy_cell(a.style_correct[0], a.style_total[0]),
            accuracy_cell(a.style_correct[1], a.style_total[1]),
            accuracy_cell(a.style_correct[2], a.style_total[2]),
            accuracy_cell(a.intent_correct[0], a.intent_total[0]),
            accuracy_cell(a.intent_correct[1], a.intent_total[1]),
            accuracy_cell(a.intent_correct[2], a.intent_total[2]),
            run.name
        )?;
        let label = format!("{} Reasoner verdict", a.scenario);
        // One line per scenario: the first run (by name) of the full method.
        if a.policy == "actor-reasoner" && run.hvs == 1 && !lines.iter().any(|(l, _)| *l == label) {
            let share = |k: usize| {
                (a.style_total[k] > 0).then(|| a.style_correct[k] as f64 / a.style_total[k] as f64)
            };
            lines.push((label, [share(0), share(1), share(2)]));
        }
    }
    Ok(())
}

/// The motion observer on baseline runs, and the ceiling where the run measured it.
fn observer_rows(md: &mut String, run: &RunFile) -> Result<()> {
    for o in run.observer.iter().filter(|o| o.true_style.is_none()) {
        let s = &o.score;
        let cell = |k: usize, correct: &[usize], total: &[usize]| {
            accuracy_cell(
                correct.get(k).copied().unwrap_or(0) as u64,
                total.get(k).copied().unwrap_or(0) as u64,
            )
        };
        writeln!(
            md,
            "| {} | {} | motion observer ({} runs) | {} | {} | {} | {} | {} | {} | `{}` |",
            o.scenario,
            run.hvs,
            o.policy,
            cell(0, &s.style_correct, &s.style_total),
            cell(1, &s.style_correct, &s.style_total),
            cell(2, &s.style_correct, &s.style_total),
            cell(0, &s.intent_correct, &s.intent_total),
            cell(1, &s.intent_correct, &s.intent_total),
            cell(2, &s.intent_correct, &s.intent_total),
            run.name
        )?;
        if s.best_style_share(0).is_some() {
            let ceiling = |k: usize| {
                s.best_style_share(k)
                    .map_or("-".into(), |x| format!("{:.0} %", 100.0 * x))
            };
            writeln!(
                md,
                "| {} | {} | ceiling: perfect observer of motion ({} runs) | {} | {} | {} | - | - | - | `{}` |",
                o.scenario,
                run.hvs,
                o.policy,
                ceiling(0),
                ceiling(1),
                ceiling(2),
                run.name
            )?;
        }
    }
    Ok(())
}

/// The Reasoner asked beside the observer: the fused verdict and the LLM's own answer.
fn reasoner_style_rows(md: &mut String, runs: &[RunFile]) -> Result<()> {
    for run in runs.iter().filter(|r| r.is_nominal()) {
        for row in &run.reasoner_styles {
            let score = &row.score;
            let n = score.total.len();
            let verdict: Vec<String> = (0..n)
                .map(|k| accuracy_cell(score.verdict_correct[k], score.total[k]))
                .collect();
            let llm: Vec<String> = (0..n)
                .map(|k| accuracy_cell(score.llm_correct[k], score.llm_answered[k]))
                .collect();
            for (source, cells) in [
                ("Reasoner verdict beside the observer", verdict),
                ("LLM alone (its own style answer)", llm),
            ] {
                writeln!(
                    md,
                    "| {} | {} | {source} ({} runs, {}) | {} | - | - | - | `{}` |",
                    row.scenario,
                    run.hvs,
                    row.policy,
                    row.model_tag,
                    cells.join(" | "),
                    run.name
                )?;
            }
        }
    }
    Ok(())
}

/// Every spoken instruction as the intent model understood it.
fn words_section(md: &mut String, runs: &[RunFile]) -> Result<()> {
    let heard: Vec<(&RunFile, &crate::agent_runs::AgentReport)> = runs
        .iter()
        .flat_map(|run| run.agent.iter().map(move |a| (run, a)))
        .filter(|(_, a)| a.words_read.iter().flatten().sum::<u64>() > 0)
        .collect();
    if !heard.is_empty() {
        writeln!(
            md,
            "\nThe words themselves: every instruction the simulated humans spoke, as the Reasoner \
             understood it (the instruction intent model) against what the speaking rule meant.\n\n\
             | scenario | humans | policy | phrasings | understood (rush<->yield reversed) | run |\n|---|---|---|---|---|---|"
        )?;
        for (run, a) in heard {
            writeln!(
                md,
                "| {} | {} | {} | {} | {} | `{}` |",
                a.scenario,
                run.hvs,
                a.policy,
                run.phrases,
                crate::agent_runs::words_understood(&a.words_read),
                run.name
            )?;
        }
    }
    Ok(())
}

/// Retrieval against reasoning, and retrieval against memory size.
pub(super) fn timing(md: &mut String, rows: &[Row], bench: Option<&RetrievalBench>) -> Result<()> {
    writeln!(
        md,
        "## Retrieval time against reasoning time\n\n\
         Wall time on the machine named in the run's provenance. The Actor retrieves every \
         0.1 s step; the Reasoner's verdict takes the wall time shown (deployment mode; \
         training mode for reasoner-only).\n"
    )?;
    writeln!(
        md,
        "| scenario | humans | policy | retrievals | retrieval p50 / p99 (us) | Reasoner calls | Reasoner p50 over model calls (ms) | reasoning / retrieval at p50 | memory fallbacks | guard changed (yield / defer / go) |\n|---|---|---|---|---|---|---|---|---|---|"
    )?;
    for r in rows {
        let Some(a) = agent_report(r.run, r.summary) else {
            continue;
        };
        // Older run files: every call's p50.
        let reasoner_p50_ms = a.model_p50_ms.or(a.reasoner_p50_ms);
        let ratio = match (reasoner_p50_ms, a.retrieval_p50_us) {
            (Some(reasoning_ms), Some(retrieval_us)) if retrieval_us > 0.0 => {
                format!("{:.0}x", reasoning_ms * 1e3 / retrieval_us)
            }
            _ => "-".into(),
        };
        let figure = crate::agent_runs::figure;
        writeln!(
            md,
            "| {} | {} | {} | {} | {} / {} | {} | {} | {ratio} | {:.1} % | {} |",
            a.scenario,
            r.summary.hv_count,
            r.label(),
            a.retrievals,
            figure(a.retrieval_p50_us),
            figure(a.retrieval_p99_us),
            a.reasoner_calls,
            figure(reasoner_p50_ms),
            100.0 * a.fallbacks as f64 / a.retrievals.max(1) as f64,
            if r.run.guard {
                let [y, d, g] = a.guard_overrides;
                let share = |n: u64| 100.0 * n as f64 / a.retrievals.max(1) as f64;
                format!("{:.1} / {:.1} / {:.1} %", share(y), share(d), share(g))
            } else {
                "off".to_string()
            }
        )?;
    }
    retrieval_against_memory_size(md, bench)
}

/// The retrieval benchmark's rows, partitioned beside unpartitioned, per memory size.
fn retrieval_against_memory_size(md: &mut String, bench: Option<&RetrievalBench>) -> Result<()> {
    writeln!(md, "\n## Retrieval time against memory size\n")?;
    match bench {
        None => writeln!(
            md,
            "No `{RETRIEVAL_BENCH_FILE}` in the results directory: run `actor-reasoner bench \
             retrieval --json DIR/{RETRIEVAL_BENCH_FILE}`.\n"
        )?,
        Some(bench) => {
            writeln!(
                md,
                "Synthetic memories of growing size built from simulated scenes; the \
                 unpartitioned memory holds all three style blocks in one. `{}` on {}.\n",
                bench.command, bench.machine
            )?;
            writeln!(
                md,
                "| records per style block | search | partitioned p50 / p99 (us) | unpartitioned p50 / p99 (us) | partition saves at p50 |\n|---|---|---|---|---|"
            )?;
            let mut keys: Vec<(usize, String)> = bench
                .rows
                .iter()
                .map(|r| (r.records_per_block, r.search.clone()))
                .collect();
            keys.sort();
            keys.dedup();
            for (n, search) in keys {
                let find = |partitioned: bool| {
                    bench.rows.iter().find(|r| {
                        r.records_per_block == n
                            && r.search == search
                            && r.partitioned == partitioned
                    })
                };
                let (Some(p), Some(u)) = (find(true), find(false)) else {
                    continue;
                };
                writeln!(
                    md,
                    "| {n} | {search} | {:.2} / {:.2} | {:.2} / {:.2} | {:.0} % |",
                    p.p50_us,
                    p.p99_us,
                    u.p50_us,
                    u.p99_us,
                    100.0 * (u.p50_us - p.p50_us) / u.p50_us.max(1e-9)
                )?;
            }
            writeln!(
                md,
                "\nThe paper: partitioning made retrieval 12 % faster on average (19 % at best).\n"
            )?;
        }
    }
    Ok(())
}

pub(super) fn provenance(md: &mut String, runs: &[RunFile]) -> Result<()> {
    writeln!(md, "## How each run was made\n")?;
    for run in runs {
        writeln!(
            md,
            "- `{}` ({}; {:.0} s on {}):\n  `{}`",
            run.name,
            utc_date(run.started_unix_s),
            run.wall_s,
            run.machine,
            run.command
        )?;
        let mut facts = vec![
            format!("seed {}", run.seed),
            format!("{} episodes per row", run.episodes),
            format!("{} human(s)", run.hvs),
            format!("humans speak: {}", run.phrases),
        ];
        if let Some(tag) = &run.model_tag {
            facts.push(format!("Reasoner model {tag}"));
        }
        if run
            .summaries
            .iter()
            .any(|s| is_agent(&s.policy) || s.policy == "reasoner-only")
        {
            facts.push(match run.reasoner_latency_ms {
                Some(ms) => format!("Reasoner latency fixed at {ms} ms of simulated time"),
                None => "Reasoner latency as measured per call".to_string(),
            });
        }
        if let Some(memory) = &run.memory {
            let trained = memory
                .trained
                .as_ref()
                .map(|t| format!("; trained with {t}"))
                .unwrap_or_default();
            let mut blocks: Vec<String> = Vec::new();
            for scenario in ScenarioKind::ALL {
                let per_style: Vec<String> = memory
                    .blocks
                    .iter()
                    .filter(|(s, _, _)| s == scenario)
                    .map(|(_, style, n)| format!("{style} {n}"))
                    .collect();
                blocks.push(format!("{scenario}: {}", per_style.join(", ")));
            }
            facts.push(format!(
                "memory `{}` with {} records ({}){trained}",
                memory.path,
                memory.records,
                blocks.join("; ")
            ));
        }
        writeln!(md, "  {}.", facts.join("; "))?;
    }
    writeln!(md)?;
    Ok(())
}
