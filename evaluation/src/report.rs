//! `actor-reasoner report --results DIR`: the paper's tables and figures from our own runs.
//!
//! Reads the run files `eval --results DIR` wrote (and `bench retrieval --json` if present) and
//! writes one markdown report with SVG plots beside it. Nothing is measured here: every number
//! is read from a run file, and every run file names the command that made it.

use crate::agent_runs::AgentReport;
use crate::error::{EvalError, Result, prepare_output};
use crate::run_file::{RETRIEVAL_BENCH_FILE, RetrievalBench, RunFile, read_runs, utc_date};
use ipc_schema::ScenarioKind;
use sim::Summary;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Policies in the order the paper's figures list them.
const POLICY_ORDER: [&str; 8] = [
    "actor-reasoner",
    "ar-no-instructions",
    "ar-no-partition",
    "ar-no-two-layer",
    "reasoner-only",
    "game",
    "idm",
    "naive",
];

fn is_agent(policy: &str) -> bool {
    policy.starts_with("ar-") || policy == "actor-reasoner"
}

/// The paper's number for a policy in the one-human ablation (its Section V-C and Fig. 3).
fn paper_success(policy: &str) -> &'static str {
    match policy {
        "actor-reasoner" => "intersection 94 %, merge 100 %, roundabout between",
        "ar-no-partition" => "-15 points on average (-22 at the roundabout)",
        "ar-no-two-layer" => "-10 points on average",
        "ar-no-instructions" => "-5 points on average",
        "reasoner-only" => "Llama3-7B alone 98 % at 2.6 s/step (its base-model table)",
        _ => "not reported",
    }
}

/// The paper's 3-HV intersection figures: (dangerous rate, speed avg / max / min).
fn paper_three_humans(policy: &str) -> Option<(&'static str, &'static str)> {
    match policy {
        "actor-reasoner" => Some(("1 %", "4.0 / 5 / 0.27")),
        "game" => Some(("2 %", "2.5 / 5 / 0.18")),
        "idm" => Some(("3 % (P-IDM)", "2.9 / 5 / 0.12")),
        "reasoner-only" => Some(("11 % (DiLu)", "4.9 / 5 / 4.2")),
        _ => None,
    }
}

/// One summary with the run it came from.
struct Row<'a> {
    run: &'a RunFile,
    summary: &'a Summary,
}

impl Row<'_> {
    /// The policy with whatever makes this run differ from the paper's set-up.
    fn label(&self) -> String {
        let mut label = self.summary.policy.clone();
        let mut notes = Vec::new();
        if is_agent(&self.summary.policy) && self.run.empty_layer != "slower" {
            notes.push(format!("empty layer: {}", self.run.empty_layer));
        }
        if is_agent(&self.summary.policy) && self.run.guard {
            notes.push("guarded".into());
        }
        if self.run.phrases != "reference sentences" {
            notes.push(self.run.phrases.clone());
        }
        if self.run.hv_caution_scale != 1.0 {
            notes.push(format!("HV caution x{}", self.run.hv_caution_scale));
        }
        if let Some(beta) = self.run.human_rationality {
            notes.push(format!("Boltzmann HVs beta {beta}"));
        }
        if !notes.is_empty() {
            label = format!("{label} ({})", notes.join(", "));
        }
        label
    }

    fn order(&self) -> usize {
        POLICY_ORDER
            .iter()
            .position(|p| *p == self.summary.policy)
            .unwrap_or(POLICY_ORDER.len())
    }
}

fn pct(x: f64) -> String {
    format!("{:.1} %", 100.0 * x)
}

fn success_cell(s: &Summary) -> String {
    format!("{} ({}/{})", pct(s.success_rate()), s.successes, s.episodes)
}

fn speeds(s: &Summary) -> String {
    format!(
        "{:.2} / {:.2} / {:.2}",
        s.speed_avg_mps, s.speed_max_mps, s.speed_min_mps
    )
}

fn pet_cell(s: &Summary) -> String {
    s.pet_quantiles_s
        .map(|q| format!("{:.2} / {:.2} / {:.2}", q[0], q[2], q[4]))
        .unwrap_or_else(|| "-".into())
}

/// Every row, ordered: one human before three, scenario, policy, then label.
fn rows(runs: &[RunFile]) -> Vec<Row<'_>> {
    let mut rows: Vec<Row> = runs
        .iter()
        .flat_map(|run| {
            run.summaries
                .iter()
                .map(move |summary| Row { run, summary })
        })
        .collect();
    rows.sort_by_key(|r| {
        (
            r.summary.hv_count,
            ScenarioKind::ALL
                .iter()
                .position(|s| *s == r.summary.scenario),
            r.order(),
            r.label(),
        )
    });
    rows
}

fn agent_report<'a>(run: &'a RunFile, summary: &Summary) -> Option<&'a AgentReport> {
    run.agent
        .iter()
        .find(|a| a.scenario == summary.scenario && a.policy == summary.policy)
}

/// Writes the report of the runs in `results` to `out` (default `results/RESULTS.md`), its
/// plots in a folder beside it, with `notes` (markdown) appended; where it wrote, and how many
/// runs it read.
pub fn write(results: &Path, out: Option<&Path>, notes: Option<&Path>) -> Result<(PathBuf, usize)> {
    let runs = read_runs(results)?;
    let out = out.map_or_else(|| results.join("RESULTS.md"), Path::to_path_buf);
    let out = prepare_output(&out)?;
    let stem = out
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("RESULTS")
        .to_lowercase();
    let plot_dir_name = format!("{stem}-plots");
    let plot_dir = out.with_file_name(&plot_dir_name);
    std::fs::create_dir_all(&plot_dir).map_err(EvalError::io(&plot_dir))?;
    let bench_path = results.join(RETRIEVAL_BENCH_FILE);
    let bench: Option<RetrievalBench> = match std::fs::read_to_string(&bench_path) {
        Ok(text) => Some(serde_json::from_str(&text).map_err(|e| EvalError::File {
            path: bench_path.clone(),
            detail: format!("not the output of `bench retrieval --json`: {e}"),
        })?),
        Err(_) => None,
    };
    let notes = notes
        .map(|path| std::fs::read_to_string(path).map_err(EvalError::io(path)))
        .transpose()?;
    let text = render(
        &runs,
        bench.as_ref(),
        notes.as_deref(),
        &plot_dir,
        &plot_dir_name,
    )?;
    std::fs::write(&out, text).map_err(EvalError::io(&out))?;
    Ok((out, runs.len()))
}

/// The whole report; plots are written into `plot_dir` and linked as `plot_link/NAME.svg`.
pub fn render(
    runs: &[RunFile],
    bench: Option<&RetrievalBench>,
    notes: Option<&str>,
    plot_dir: &Path,
    plot_link: &str,
) -> Result<String> {
    let rows = rows(runs);
    let one_human: Vec<&Row> = rows.iter().filter(|r| r.summary.hv_count == 1).collect();
    let three_humans: Vec<&Row> = rows.iter().filter(|r| r.summary.hv_count > 1).collect();
    let first_day = runs.iter().map(|r| r.started_unix_s).min().unwrap_or(0);
    let last_day = runs.iter().map(|r| r.started_unix_s).max().unwrap_or(0);
    let episodes: usize = rows.iter().map(|r| r.summary.episodes).sum();
    let mut md = String::new();
    writeln!(md, "# Results: the Actor-Reasoner on our own stack\n")?;
    writeln!(
        md,
        "Written by `actor-reasoner report` from {} runs ({} episodes), run {} to {}. Every number \
         below is read from a run file of `actor-reasoner eval --results`; the section \"How each \
         run was made\" gives the exact command, seed, model and memory behind it.\n",
        runs.len(),
        episodes,
        utc_date(first_day),
        utc_date(last_day)
    )?;
    targets(&mut md, &rows)?;
    ablation(&mut md, &one_human, plot_dir, plot_link)?;
    if !three_humans.is_empty() {
        three_human_section(&mut md, &three_humans, plot_dir, plot_link)?;
    }
    generalisation(&mut md, &rows)?;
    every_run(&mut md, &rows)?;
    accuracy(&mut md, runs, plot_dir, plot_link)?;
    timing(&mut md, &rows, bench)?;
    provenance(&mut md, runs)?;
    if let Some(notes) = notes {
        writeln!(md, "## Reading the numbers\n\n{}", notes.trim_end())?;
    }
    Ok(md)
}

/// The targets, each with where we stand.
fn targets(md: &mut String, rows: &[Row]) -> Result<()> {
    writeln!(md, "## Targets and where we stand\n")?;
    writeln!(md, "| target | measured | met |\n|---|---|---|")?;
    let nominal_full = |hvs: usize| {
        rows.iter()
            .filter(move |r| {
                r.summary.policy == "actor-reasoner"
                    && r.summary.hv_count == hvs
                    && r.run.is_nominal()
            })
            .collect::<Vec<_>>()
    };
    let full = nominal_full(1);
    if full.is_empty() {
        writeln!(
            md,
            "| success >= 99 % in every scenario (full Actor-Reasoner) | no run | - |"
        )?;
    }
    for row in &full {
        writeln!(
            md,
            "| success >= 99 %: {}, {} | {} | {} |",
            row.summary.scenario,
            row.label(),
            success_cell(row.summary),
            yes_no(row.summary.success_rate() >= 0.99)
        )?;
    }
    let collisions: usize = rows
        .iter()
        .filter(|r| r.run.is_nominal())
        .map(|r| r.summary.collisions)
        .sum();
    let episodes: usize = rows
        .iter()
        .filter(|r| r.run.is_nominal())
        .map(|r| r.summary.episodes)
        .sum();
    let agent_collisions: usize = rows
        .iter()
        .filter(|r| r.run.is_nominal() && is_agent(&r.summary.policy))
        .map(|r| r.summary.collisions)
        .sum();
    writeln!(
        md,
        "| no collision in any evaluation episode | {collisions} collisions in {episodes} episodes of every policy ({agent_collisions} by Actor-Reasoner variants) | {} |",
        yes_no(collisions == 0)
    )?;
    for row in nominal_full(3) {
        let s = row.summary;
        writeln!(
            md,
            "| 3-HV intersection ({}): dangerous < 1 % | {} of {} interactions | {} |",
            row.label(),
            pct(s.dangerous_rate()),
            s.interactions,
            yes_no(s.dangerous_rate() < 0.01)
        )?;
        writeln!(
            md,
            "| 3-HV intersection ({}): speed avg >= 4.0, min > 1 m/s | {} m/s (avg / max / min) | {} |",
            row.label(),
            speeds(s),
            yes_no(s.speed_avg_mps >= 4.0 && s.speed_min_mps > 1.0)
        )?;
    }
    writeln!(md)?;
    Ok(())
}

fn yes_no(ok: bool) -> &'static str {
    if ok { "yes" } else { "**no**" }
}

/// Success per scenario and variant with one human: the paper's ablation figure.
fn ablation(md: &mut String, rows: &[&Row], plot_dir: &Path, plot_link: &str) -> Result<()> {
    writeln!(
        md,
        "## Success rate per scenario and variant (one human driver)\n\n\
         Success: the AV leaves the scenario without collision, deadlock or timeout. Humans of \
         random style, unperturbed.\n"
    )?;
    let nominal: Vec<&&Row> = rows.iter().filter(|r| r.run.is_nominal()).collect();
    let mut labels: Vec<(usize, String)> = Vec::new();
    for r in &nominal {
        let key = (r.order(), r.label());
        if !labels.contains(&key) {
            labels.push(key);
        }
    }
    labels.sort();
    writeln!(
        md,
        "| policy | intersection | roundabout | merge | paper |\n|---|---|---|---|---|"
    )?;
    let mut bars: Vec<(String, Vec<Option<f64>>)> = Vec::new();
    for (_, label) in &labels {
        let mut cells = Vec::new();
        let mut values = Vec::new();
        for scenario in ScenarioKind::ALL {
            // Several runs of the same row: the one with most episodes stands.
            let best = nominal
                .iter()
                .filter(|r| r.summary.scenario == *scenario && &r.label() == label)
                .max_by_key(|r| r.summary.episodes);
            cells.push(best.map_or("-".to_string(), |r| success_cell(r.summary)));
            values.push(best.map(|r| r.summary.success_rate()));
        }
        let policy = label.split(' ').next().unwrap_or(label);
        writeln!(
            md,
            "| {label} | {} | {} | {} | {} |",
            cells[0],
            cells[1],
            cells[2],
            paper_success(policy)
        )?;
        bars.push((label.clone(), values));
    }
    if !bars.is_empty() {
        let name = "success_by_variant.svg";
        crate::plots::success_by_variant(&plot_dir.join(name), &bars)?;
        writeln!(
            md,
            "\n![success per scenario and variant]({plot_link}/{name})"
        )?;
    }
    writeln!(md)?;
    Ok(())
}

fn three_human_section(
    md: &mut String,
    rows: &[&Row],
    plot_dir: &Path,
    plot_link: &str,
) -> Result<()> {
    writeln!(
        md,
        "## Intersection with three human drivers\n\n\
         Dangerous (the paper's definition): when the first of the two vehicles leaves the \
         conflict zone, the second is inside it or less than a vehicle length from it and still \
         moving. PET: post-encroachment time at the conflict point (s). Speeds: per-episode \
         average, maximum and minimum AV speed, averaged over episodes (m/s).\n"
    )?;
    writeln!(
        md,
        "| method | episodes | success | collisions | interactions | dangerous | PET < 1.5 s | PET p5 / p50 / p95 (s) | speed avg / max / min | paper dangerous | paper speed avg / max / min |\n|---|---|---|---|---|---|---|---|---|---|---|"
    )?;
    let mut group = Vec::new();
    for r in rows {
        let s = r.summary;
        let (paper_danger, paper_speed) = if r.run.is_nominal() {
            paper_three_humans(&s.policy).unwrap_or(("-", "-"))
        } else {
            ("-", "-")
        };
        writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {paper_danger} | {paper_speed} |",
            r.label(),
            s.episodes,
            success_cell(s),
            s.collisions,
            s.interactions,
            pct(s.dangerous_rate()),
            pct(s.risky_pet_rate()),
            pet_cell(s),
            speeds(s),
        )?;
        if r.run.is_nominal() {
            group.push(s);
        }
    }
    if !group.is_empty() {
        let name = "pet_intersection_3hv.svg";
        crate::plots::pet_histogram(&plot_dir.join(name), "intersection, three humans", &group)?;
        writeln!(
            md,
            "\n![PET distribution, three humans]({plot_link}/{name})"
        )?;
    }
    writeln!(md)?;
    Ok(())
}

fn every_run(md: &mut String, rows: &[Row]) -> Result<()> {
    writeln!(
        md,
        "## Every row\n\nIncluding the generalisation runs (held-out phrasings, perturbed or \
         boundedly rational humans).\n"
    )?;
    writeln!(
        md,
        "| scenario | humans | policy | episodes | success | collisions | deadlocks | timeouts | dangerous | PET p5 / p50 / p95 (s) | speed avg / max / min (m/s) | time to exit (s) | run |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )?;
    for r in rows {
        let s = r.summary;
        writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | `{}` |",
            s.scenario,
            s.hv_count,
            r.label(),
            s.episodes,
            pct(s.success_rate()),
            s.collisions,
            s.deadlocks,
            s.timeouts,
            pct(s.dangerous_rate()),
            pet_cell(s),
            speeds(s),
            s.time_to_exit_mean_s
                .map_or("-".to_string(), |t| format!("{t:.1}")),
            r.run.name
        )?;
    }
    writeln!(md)?;
    Ok(())
}

/// Runs under conditions training never saw (phrasings kept out of training, humans whose
/// caution is scaled, boundedly rational humans), each beside the same policy's nominal run.
fn generalisation(md: &mut String, rows: &[Row]) -> Result<()> {
    let shifted = |r: &Row| !r.run.is_nominal() || r.run.phrases != "reference sentences";
    let moved: Vec<&Row> = rows.iter().filter(|r| shifted(r)).collect();
    if moved.is_empty() {
        return Ok(());
    }
    writeln!(
        md,
        "## Generalisation\n\nEach run under a shift beside the same policy on the same \
         scenario, seed and humans' count, unshifted (the largest such run); the change is in \
         points of success and of dangerous encounters.\n"
    )?;
    writeln!(
        md,
        "| scenario | humans | policy under the shift | success | collisions | dangerous | unshifted success | unshifted dangerous | change (success / dangerous) |\n|---|---|---|---|---|---|---|---|---|"
    )?;
    for r in moved {
        let s = r.summary;
        let base = rows
            .iter()
            .filter(|b| {
                !shifted(b)
                    && b.summary.scenario == s.scenario
                    && b.summary.hv_count == s.hv_count
                    && b.summary.policy == s.policy
                    && b.run.seed == r.run.seed
                    && b.run.guard == r.run.guard
                    && b.run.empty_layer == r.run.empty_layer
            })
            .max_by_key(|b| b.summary.episodes);
        let (base_success, base_danger, change) = match base {
            Some(b) => (
                success_cell(b.summary),
                pct(b.summary.dangerous_rate()),
                format!(
                    "{:+.1} / {:+.1}",
                    100.0 * (s.success_rate() - b.summary.success_rate()),
                    100.0 * (s.dangerous_rate() - b.summary.dangerous_rate())
                ),
            ),
            None => ("-".into(), "-".into(), "no unshifted run".into()),
        };
        writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {base_success} | {base_danger} | {change} |",
            s.scenario,
            s.hv_count,
            r.label(),
            success_cell(s),
            s.collisions,
            pct(s.dangerous_rate()),
        )?;
    }
    writeln!(md)?;
    Ok(())
}

fn accuracy_cell(correct: u64, total: u64) -> String {
    if total == 0 {
        "-".into()
    } else {
        format!("{:.0} % ({total})", 100.0 * correct as f64 / total as f64)
    }
}

/// The Reasoner's (and the motion observer's) style and intent against the simulator's truth.
fn accuracy(md: &mut String, runs: &[RunFile], plot_dir: &Path, plot_link: &str) -> Result<()> {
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
            if a.policy == "actor-reasoner"
                && run.hvs == 1
                && !lines.iter().any(|(l, _)| *l == label)
            {
                let share = |k: usize| {
                    (a.style_total[k] > 0)
                        .then(|| a.style_correct[k] as f64 / a.style_total[k] as f64)
                };
                lines.push((label, [share(0), share(1), share(2)]));
            }
        }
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
    }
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
    if !lines.is_empty() {
        let name = "style_accuracy_over_time.svg";
        crate::plots::accuracy_over_time(&plot_dir.join(name), &lines)?;
        writeln!(md, "\n![style accuracy over time]({plot_link}/{name})")?;
    }
    writeln!(md)?;
    Ok(())
}

/// Retrieval against reasoning, and retrieval against memory size.
fn timing(md: &mut String, rows: &[Row], bench: Option<&RetrievalBench>) -> Result<()> {
    writeln!(
        md,
        "## Retrieval time against reasoning time\n\n\
         Wall time on the machine named in the run's provenance. The Actor retrieves every \
         0.1 s step; the Reasoner's verdict takes the wall time shown (deployment mode; \
         training mode for reasoner-only).\n"
    )?;
    writeln!(
        md,
        "| scenario | humans | policy | retrievals | retrieval p50 / p99 (us) | Reasoner calls | Reasoner p50 (ms) | reasoning / retrieval at p50 | memory fallbacks | guard changed (yield / defer / go) |\n|---|---|---|---|---|---|---|---|---|---|"
    )?;
    for r in rows {
        let Some(a) = agent_report(r.run, r.summary) else {
            continue;
        };
        let ratio = match (a.reasoner_p50_ms, a.retrieval_p50_us) {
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
            figure(a.reasoner_p50_ms),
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

fn provenance(md: &mut String, runs: &[RunFile]) -> Result<()> {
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
