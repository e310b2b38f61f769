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
use sim::stats::rate_with_interval;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

mod accuracy;
mod sections;

use accuracy::{accuracy, provenance, timing};
use sections::{
    ablation, every_run, generalisation, paired_comparisons, targets, three_human_section,
};

/// Policies in the order the paper's figures list them.
const POLICY_ORDER: [&str; 10] = [
    "actor-reasoner",
    "ar-no-instructions",
    "ar-no-partition",
    "ar-no-two-layer",
    "reasoner-only",
    "guard",
    "ppo",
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
        "ppo" => Some(("not given", "3.9 / 4.7 / 2.7")),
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
        if is_agent(&self.summary.policy) && self.run.ehmi == ipc_schema::EhmiSource::Rule {
            notes.push("rule eHMI".into());
        }
        if self.run.humans != ipc_schema::HumanPopulation::Reference {
            notes.push(format!("{} humans", self.run.humans));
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

/// Success rate with its 95 % Wilson interval and the counts behind it.
fn success_cell(s: &Summary) -> String {
    format!(
        "{} ({}/{})",
        rate_with_interval(s.successes, s.episodes),
        s.successes,
        s.episodes
    )
}

/// Collisions per episode with its 95 % Wilson interval.
fn collision_cell(s: &Summary) -> String {
    format!(
        "{} ({})",
        rate_with_interval(s.collisions, s.episodes),
        s.collisions
    )
}

/// Dangerous interactions with its 95 % Wilson interval.
fn dangerous_cell(s: &Summary) -> String {
    rate_with_interval(s.dangerous, s.interactions)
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

/// What [`write`] wrote.
pub struct Written {
    pub report: PathBuf,
    pub plots: PathBuf,
    pub runs: usize,
}

/// Writes the report of the runs in `results` to `out` (default `results/RESULTS.md`), its
/// plots in a folder beside it, with `notes` (markdown) appended.
pub fn write(results: &Path, out: Option<&Path>, notes: Option<&Path>) -> Result<Written> {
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
    Ok(Written {
        report: out,
        plots: plot_dir,
        runs: runs.len(),
    })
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
    paired_comparisons(&mut md, &rows)?;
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
