//! SVG plots of an evaluation: PET histograms per policy, one episode's trajectories and speeds;
//! and the report's: success per scenario and variant, accuracy over time.

use crate::error::{EvalError, Result};
use ipc_schema::{DrivingStyle, ScenarioKind};
use plotters::prelude::*;
use sim::episode::TrajectoryPoint;
use sim::{BaselineKind, EpisodeRecord, EpisodeRun, Summary};
use std::path::{Path, PathBuf};
use world_model::scenario::Scenario;

fn plot_err<E: std::fmt::Debug>(e: E) -> EvalError {
    EvalError::invalid(format!("plotting failed: {e:?}"))
}

/// The series labels in a framed, lightly opaque box.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<()> {
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.85))
        .position(position)
        .draw()
        .map_err(plot_err)
}

const PET_BIN_S: f64 = 0.5;
const PET_MAX_S: f64 = 10.0;

fn policy_colour(index: usize) -> RGBColor {
    [BLUE, RED, GREEN, MAGENTA, CYAN][index % 5]
}

fn style_colour(style: Option<DrivingStyle>) -> RGBColor {
    match style {
        None => RGBColor(20, 60, 200),
        Some(DrivingStyle::Aggressive) => RGBColor(210, 40, 40),
        Some(DrivingStyle::General) => RGBColor(230, 150, 20),
        Some(DrivingStyle::Conservative) => RGBColor(40, 150, 60),
    }
}

/// Writes every plot of an evaluation; `rerun` replays one episode with its trajectory.
pub fn write_all(
    dir: &Path,
    summaries: &[Summary],
    records: &[EpisodeRecord],
    rerun: impl Fn(ScenarioKind, BaselineKind, u64) -> Result<EpisodeRun>,
) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let mut scenarios: Vec<ScenarioKind> = summaries.iter().map(|s| s.scenario).collect();
    scenarios.dedup();
    for scenario in scenarios {
        let group: Vec<&Summary> = summaries
            .iter()
            .filter(|s| s.scenario == scenario)
            .collect();
        let hv_count = group.first().map_or(1, |s| s.hv_count);
        let path = dir.join(format!("pet_{scenario}_hv{hv_count}.svg"));
        pet_histogram(&path, &scenario.to_string(), &group)?;
        written.push(path);
        for summary in &group {
            // Episode drawings re-run the episode: baselines only (an Actor-Reasoner episode
            // costs Reasoner calls; its PET histogram is drawn above).
            let Ok(policy) = summary.policy.parse::<BaselineKind>() else {
                continue;
            };
            // The first episode in which the AV and the human actually met at the conflict.
            let episode = records
                .iter()
                .filter(|r| r.scenario == scenario && r.policy == summary.policy)
                .find(|r| r.metrics.interactions.iter().any(|i| i.pet_s.is_some()))
                .map_or(0, |r| r.episode);
            let run = rerun(scenario, policy, episode)?;
            let path = dir.join(format!(
                "episode_{scenario}_{}_{episode}.svg",
                summary.policy
            ));
            episode_plot(&path, &run)?;
            written.push(path);
        }
    }
    Ok(written)
}

pub fn pet_histogram(path: &Path, title: &str, group: &[&Summary]) -> Result<()> {
    let bins = (PET_MAX_S / PET_BIN_S) as usize;
    let shares: Vec<Vec<f64>> = group
        .iter()
        .map(|s| {
            let mut counts = vec![0usize; bins];
            for &pet in &s.pets_s {
                let bin = ((pet.max(0.0) / PET_BIN_S) as usize).min(bins - 1);
                counts[bin] += 1;
            }
            let n = s.pets_s.len().max(1) as f64;
            counts.into_iter().map(|c| 100.0 * c as f64 / n).collect()
        })
        .collect();
    let y_max = shares.iter().flatten().copied().fold(1.0, f64::max) * 1.15;
    let root = SVGBackend::new(path, (900, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("PET at AV-human conflicts: {title}"),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..PET_MAX_S, 0.0..y_max)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("post-encroachment time (s); last bin holds everything longer, first bin PET <= 0")
        .y_desc("share of encounters (%)")
        .draw()
        .map_err(plot_err)?;
    let k = group.len().max(1) as f64;
    for (p, (summary, share)) in group.iter().zip(&shares).enumerate() {
        let colour = policy_colour(p);
        let width = PET_BIN_S / k;
        let bars = share.iter().enumerate().map(move |(b, &v)| {
            let x0 = b as f64 * PET_BIN_S + p as f64 * width;
            Rectangle::new([(x0, 0.0), (x0 + width * 0.9, v)], colour.filled())
        });
        let label = format!(
            "{} (dangerous {:.1}%, PET<1.5 s {:.1}%, n={})",
            summary.policy,
            100.0 * summary.dangerous_rate(),
            100.0 * summary.risky_pet_rate(),
            summary.pets_s.len()
        );
        chart
            .draw_series(bars)
            .map_err(plot_err)?
            .label(label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], colour.filled()));
    }
    chart
        .draw_series(LineSeries::new(
            vec![
                (world_model::kinematics::RISKY_PET_S, 0.0),
                (world_model::kinematics::RISKY_PET_S, y_max),
            ],
            BLACK.stroke_width(1),
        ))
        .map_err(plot_err)?;
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

fn vehicle_label(id: u32, style: Option<DrivingStyle>) -> String {
    match style {
        None => "AV".to_string(),
        Some(style) => format!("HV {id} ({style})"),
    }
}

fn episode_plot(path: &Path, run: &EpisodeRun) -> Result<()> {
    let mut ids: Vec<u32> = run.trajectory.iter().map(|p| p.vehicle_id).collect();
    ids.sort_unstable();
    ids.dedup();
    let root = SVGBackend::new(path, (1200, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let (left, right) = root.split_horizontally(580);
    episode_map(&left, run, &ids)?;
    episode_speeds(&right, run, &ids)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

type Panel<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

/// The human's style by vehicle id (none for the AV).
fn style_of(run: &EpisodeRun, id: u32) -> Option<DrivingStyle> {
    if id == 0 {
        None
    } else {
        run.record.spec.hvs.get(id as usize - 1).map(|(_, s)| *s)
    }
}

/// One vehicle's points while it was in the world.
fn trace(run: &EpisodeRun, id: u32) -> Vec<&TrajectoryPoint> {
    run.trajectory
        .iter()
        .filter(|p| p.vehicle_id == id && p.active)
        .collect()
}

/// The left panel: the map with each vehicle's path.
fn episode_map(left: &Panel<'_>, run: &EpisodeRun, ids: &[u32]) -> Result<()> {
    let record = &run.record;
    let scenario = Scenario::get(record.scenario);
    let (x_range, y_range) = match record.scenario {
        ScenarioKind::Merge => (0.0..160.0, -30.0..30.0),
        _ => (-70.0..70.0, -70.0..70.0),
    };
    let title = format!(
        "{} episode {} under {}: {:?}",
        record.scenario, record.episode, record.policy, record.metrics.outcome
    );
    let mut map = ChartBuilder::on(left)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(x_range, y_range)
        .map_err(plot_err)?;
    map.configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()
        .map_err(plot_err)?;
    for route in &scenario.routes {
        map.draw_series(LineSeries::new(
            route.path.points().iter().map(|p| (p.x, p.y)),
            RGBColor(215, 215, 215).stroke_width(1),
        ))
        .map_err(plot_err)?;
    }
    for &id in ids {
        let colour = style_colour(style_of(run, id));
        let points = trace(run, id);
        let name = vehicle_label(id, style_of(run, id));
        map.draw_series(LineSeries::new(
            points.iter().map(|p| (p.x_m, p.y_m)),
            colour.stroke_width(2),
        ))
        .map_err(plot_err)?
        .label(name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
        // A dot every second shows where each vehicle was at the same time.
        map.draw_series(
            points
                .iter()
                .filter(|p| ((p.time_s * 10.0).round() as i64) % 10 == 0)
                .map(|p| Circle::new((p.x_m, p.y_m), 3, colour.filled())),
        )
        .map_err(plot_err)?;
    }
    map.configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.85))
        .draw()
        .map_err(plot_err)?;
    Ok(())
}

/// The right panel: speeds over time, with what the humans said.
fn episode_speeds(right: &Panel<'_>, run: &EpisodeRun, ids: &[u32]) -> Result<()> {
    let record = &run.record;
    let t_max = run.trajectory.last().map_or(1.0, |p| p.time_s).max(1.0);
    let v_max = run
        .trajectory
        .iter()
        .map(|p| p.speed_mps)
        .fold(1.0, f64::max)
        * 1.1;
    let mut speed = ChartBuilder::on(right)
        .caption("speed over time (dots: one per second)", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(0.0..t_max, 0.0..v_max)
        .map_err(plot_err)?;
    speed
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("speed (m/s)")
        .draw()
        .map_err(plot_err)?;
    for &id in ids {
        let colour = style_colour(style_of(run, id));
        speed
            .draw_series(LineSeries::new(
                trace(run, id).iter().map(|p| (p.time_s, p.speed_mps)),
                colour.stroke_width(2),
            ))
            .map_err(plot_err)?
            .label(vehicle_label(id, style_of(run, id)))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
    }
    for event in &record.instructions {
        speed
            .draw_series(std::iter::once(Text::new(
                format!("\"{}\"", event.text),
                (event.time_s, v_max * 0.95),
                ("sans-serif", 12),
            )))
            .map_err(plot_err)?;
    }
    speed
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.85))
        .draw()
        .map_err(plot_err)?;
    Ok(())
}

const SERIES_COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// Grouped bars: one group per scenario, one bar per variant.
pub fn success_by_variant(path: &Path, bars: &[(String, Vec<Option<f64>>)]) -> Result<()> {
    let root = SVGBackend::new(path, (960, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let groups = ScenarioKind::ALL.len();
    let mut chart = ChartBuilder::on(&root)
        .caption("Success rate per scenario and variant", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..groups as f64, 0.0..115.0)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(groups * 2 + 1)
        .x_label_formatter(&|x| {
            let k = (*x - 0.5).round();
            if (*x - 0.5 - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < groups {
                ScenarioKind::ALL[k as usize].to_string()
            } else {
                String::new()
            }
        })
        .y_desc("success (%)")
        .draw()
        .map_err(plot_err)?;
    let width = 0.8 / bars.len().max(1) as f64;
    for (b, (label, values)) in bars.iter().enumerate() {
        let colour = SERIES_COLOURS[b % SERIES_COLOURS.len()];
        let rects = values.iter().enumerate().filter_map(move |(g, v)| {
            let v = (*v)? * 100.0;
            let x0 = g as f64 + 0.1 + b as f64 * width;
            Some(Rectangle::new(
                [(x0, 0.0), (x0 + width * 0.9, v)],
                colour.filled(),
            ))
        });
        chart
            .draw_series(rects)
            .map_err(plot_err)?
            .label(label.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], colour.filled()));
    }
    draw_legend(&mut chart, SeriesLabelPosition::LowerRight)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

/// Accuracy at 1, 2 and 3 s, one line per series.
pub fn accuracy_over_time(path: &Path, lines: &[(String, [Option<f64>; 3])]) -> Result<()> {
    let root = SVGBackend::new(path, (800, 440)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Style of the latest landed verdict against the truth",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.5..3.5, 0.0..105.0)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("time since the episode began (s)")
        .y_desc("style accuracy (%)")
        .draw()
        .map_err(plot_err)?;
    for (i, (label, values)) in lines.iter().enumerate() {
        let colour = SERIES_COLOURS[i % SERIES_COLOURS.len()];
        let points: Vec<(f64, f64)> = values
            .iter()
            .enumerate()
            .filter_map(|(k, v)| v.map(|v| (k as f64 + 1.0, 100.0 * v)))
            .collect();
        chart
            .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
            .map_err(plot_err)?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], colour));
        chart
            .draw_series(
                points
                    .into_iter()
                    .map(|p| Circle::new(p, 4, colour.filled())),
            )
            .map_err(plot_err)?;
    }
    draw_legend(&mut chart, SeriesLabelPosition::LowerRight)?;
    root.present().map_err(plot_err)?;
    Ok(())
}
