//! The report's comparison sections: targets, the ablation, the three-human intersection,
//! every run, and each shifted run beside the same policy unshifted.

use super::*;
use sim::stats::{PairedDifference, PairedOutcomes};

/// The targets, each with where we stand.
pub(super) fn targets(md: &mut String, rows: &[Row]) -> Result<()> {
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
            dangerous_cell(s),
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
pub(super) fn ablation(
    md: &mut String,
    rows: &[&Row],
    plot_dir: &Path,
    plot_link: &str,
) -> Result<()> {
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

pub(super) fn three_human_section(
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
            collision_cell(s),
            s.interactions,
            dangerous_cell(s),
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

/// Each policy against the first policy in the paper's order (the full method where it ran)
/// on the same episodes of the same run conditions: McNemar's exact test on success and on
/// episodes with a dangerous interaction, and on the episodes both left, the time to exit
/// paired (mean difference, Wilcoxon signed-rank test), so that a difference is claimed only
/// where the paired episodes support it.
pub(super) fn paired_comparisons(md: &mut String, rows: &[Row]) -> Result<()> {
    let seeds = |r: &Row| -> Vec<u64> { r.summary.episode_successes.iter().map(|e| e.0).collect() };
    let outcomes =
        |r: &Row| -> Vec<bool> { r.summary.episode_successes.iter().map(|e| e.1).collect() };
    let mut lines = Vec::new();
    for r in rows {
        if r.summary.episode_successes.is_empty() {
            continue;
        }
        // The reference of its group: same scenario, humans and episodes, lowest policy order.
        let same_episodes = |b: &&Row| {
            b.summary.scenario == r.summary.scenario
                && b.summary.hv_count == r.summary.hv_count
                && std::ptr::eq(b.run, r.run)
                && seeds(b) == seeds(r)
        };
        let Some(reference) = rows.iter().filter(same_episodes).min_by_key(|b| b.order()) else {
            continue;
        };
        if std::ptr::eq(reference.summary, r.summary) {
            continue;
        }
        let Some(paired) = PairedOutcomes::of(&outcomes(reference), &outcomes(r)) else {
            continue;
        };
        lines.push(format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | `{}` |",
            r.summary.scenario,
            r.summary.hv_count,
            reference.label(),
            r.label(),
            paired.pairs,
            paired.only_first,
            paired.only_second,
            crate::tables::p_value(paired.p_value()),
            if paired.p_value() < 0.05 { "yes" } else { "no" },
            paired_exit_cell(reference.summary, r.summary),
            paired_dangerous_cell(reference.summary, r.summary),
            r.run.name
        ));
    }
    if lines.is_empty() {
        return Ok(());
    }
    writeln!(
        md,
        "## Paired comparisons

Each policy against the first of its run in the paper's order, on the same episodes (same \
seeds). Success: 'only A' counts the episodes A succeeded in and B did not; p: McNemar's exact \
test; a difference counts at p < 0.05. Time to exit: A minus B in seconds on the episodes both \
left, mean [95 % interval], p of the Wilcoxon signed-rank test (negative: A is faster). \
Dangerous: episodes with a dangerous interaction under A only / under B only, McNemar's p.
"
    )?;
    writeln!(
        md,
        "| scenario | humans | A | B | episodes | only A | only B | p | differ | exit A - B (s) | dangerous only A / only B | run |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    )?;
    for line in lines {
        writeln!(md, "{line}")?;
    }
    writeln!(md)?;
    Ok(())
}

/// Time to exit of A minus B on the episodes both left: mean [interval], Wilcoxon's p.
fn paired_exit_cell(a: &Summary, b: &Summary) -> String {
    if a.episode_exits_s.len() != b.episode_exits_s.len() {
        return "-".into();
    }
    let both: Vec<(f64, f64)> = a
        .episode_exits_s
        .iter()
        .zip(&b.episode_exits_s)
        .filter_map(|(x, y)| Some(((*x)?, (*y)?)))
        .collect();
    match PairedDifference::of(&both) {
        None => "-".into(),
        Some(d) => format!(
            "{:+.2} [{:+.2}, {:+.2}] of {}, p {}",
            d.mean,
            d.ci95[0],
            d.ci95[1],
            d.pairs,
            crate::tables::p_value(d.p_value)
        ),
    }
}

/// Episodes with a dangerous interaction under A only / B only, McNemar's p.
fn paired_dangerous_cell(a: &Summary, b: &Summary) -> String {
    match PairedOutcomes::of(&a.episode_dangerous, &b.episode_dangerous) {
        Some(d) if !a.episode_dangerous.is_empty() => format!(
            "{} / {}, p {}",
            d.only_first,
            d.only_second,
            crate::tables::p_value(d.p_value())
        ),
        _ => "-".into(),
    }
}

pub(super) fn every_run(md: &mut String, rows: &[Row]) -> Result<()> {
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
            success_cell(s),
            collision_cell(s),
            s.deadlocks,
            s.timeouts,
            dangerous_cell(s),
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
pub(super) fn generalisation(md: &mut String, rows: &[Row]) -> Result<()> {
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
                dangerous_cell(b.summary),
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
            collision_cell(s),
            dangerous_cell(s),
        )?;
    }
    writeln!(md)?;
    Ok(())
}
