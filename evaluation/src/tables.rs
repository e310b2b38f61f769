//! The tables `eval` prints (also valid markdown): the summary of every (scenario, policy),
//! the style observer beside its ceiling, and the Reasoner beside the observer.

use crate::reasoner_styles::ReasonerStyleRow;
use crate::run_file::ObserverRow;
use sim::Summary;
use sim::stats::{PairedOutcomes, rate_with_interval};
use std::fmt::Write as _;

/// The observer table, with the sentence that says what its columns mean.
pub fn observer_table(rows: &[ObserverRow]) -> String {
    let mut out = String::from(
        "style observer alone (motion evidence, baseline runs, the first `--observed-episodes` of each row), accuracy at 1 / 2 / 3 s after the interaction began; ceiling: the best accuracy any observer of motion can reach by then (a perfect observer that knows the simulator's humans, replays every step under each style, and names for each set of styles still possible the one most often true in it, learned on the other half of the episodes; with mixed humans the Bayes-optimal observer that knows the population, estimated by replaying 200 humans drawn per style); pinned down: every other style ruled out (mixed: 99 % sure of the true style):\n\n\
         | scenario | policy | true style | humans | style 1 s | style 2 s | style 3 s | intent 1 s | intent 2 s | intent 3 s | ceiling 1 s | ceiling 2 s | ceiling 3 s | ceiling by the end | pinned down by 3 s |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for row in rows {
        let score = &row.score;
        let label = row.true_style.map_or("all".to_string(), |s| s.to_string());
        let ceiling = |k: usize| score.best_style_share(k).map_or("-".into(), pct);
        let _ = writeln!(
            out,
            "| {} | {} | {label} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            row.scenario,
            row.policy,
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
    out
}

/// The Reasoner beside the observer (`eval --reasoner-styles`).
pub fn reasoner_styles_table(rows: &[ReasonerStyleRow]) -> String {
    let mut out = String::from(
        "the Reasoner beside the observer on the same encounters (asked at 1 / 2 / 3 s after the interaction began; the LLM's own style answer, and the verdict's, which fuses it with the observer):\n\n\
         | scenario | policy | model | verdict 1 s | verdict 2 s | verdict 3 s | LLM alone 1 s | LLM alone 2 s | LLM alone 3 s |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    for row in rows {
        let (verdict, llm) = crate::reasoner_styles::cells(&row.score);
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} |",
            row.scenario,
            row.policy,
            row.model_tag,
            verdict.join(" | "),
            llm.join(" | ")
        );
    }
    out
}

pub fn pct(x: f64) -> String {
    format!("{:.1}%", 100.0 * x)
}

/// The summary as a fixed-width text table (also valid Markdown).
pub fn summary_table(summaries: &[Summary]) -> String {
    let header = [
        "scenario",
        "hvs",
        "policy",
        "episodes",
        "success [95% CI]",
        "collisions [95% CI]",
        "deadlocks",
        "timeouts",
        "interactions",
        "dangerous [95% CI]",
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
                rate_with_interval(s.successes, s.episodes),
                rate_with_interval(s.collisions, s.episodes),
                s.deadlocks.to_string(),
                s.timeouts.to_string(),
                s.interactions.to_string(),
                rate_with_interval(s.dangerous, s.interactions),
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

/// Every pair of policies run on the same episodes of a (scenario, humans) cell, compared by
/// McNemar's exact test on their successes; `None` when no cell has two such policies.
pub fn paired_table(summaries: &[Summary]) -> Option<String> {
    let mut out = String::from(
        "paired comparison on the same episodes (McNemar's exact test on success; 'only A' counts episodes A succeeded in and B did not):\n\n\
         | scenario | hvs | A | B | episodes | success A | success B | only A | only B | p-value |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut any = false;
    for (i, a) in summaries.iter().enumerate() {
        for b in &summaries[i + 1..] {
            let same_cell = a.scenario == b.scenario && a.hv_count == b.hv_count;
            let seeds = |s: &Summary| s.episode_successes.iter().map(|e| e.0).collect::<Vec<_>>();
            if !same_cell || a.episode_successes.is_empty() || seeds(a) != seeds(b) {
                continue;
            }
            let outcomes =
                |s: &Summary| s.episode_successes.iter().map(|e| e.1).collect::<Vec<_>>();
            let Some(paired) = PairedOutcomes::of(&outcomes(a), &outcomes(b)) else {
                continue;
            };
            any = true;
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                a.scenario,
                a.hv_count,
                a.policy,
                b.policy,
                paired.pairs,
                pct(a.success_rate()),
                pct(b.success_rate()),
                paired.only_first,
                paired.only_second,
                p_value(paired.p_value())
            );
        }
    }
    any.then_some(out)
}

/// A p-value as a reader scans it: small ones in scientific notation.
pub fn p_value(p: f64) -> String {
    if p < 1e-3 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}
