//! The learning curve: a CSV of every iteration and an SVG of success, collision and return.

use crate::IterationRecord;
use plotters::prelude::*;
use std::path::Path;

pub fn write_csv(curve: &[IterationRecord], path: &Path) -> std::io::Result<()> {
    let mut text = String::from(
        "iteration,episodes,transitions,mean_return,success_rate,collision_rate,dangerous_per_episode,policy_loss,value_loss,entropy\n",
    );
    for r in curve {
        text.push_str(&format!(
            "{},{},{},{:.4},{:.4},{:.4},{:.4},{:.5},{:.5},{:.4}\n",
            r.iteration,
            r.episodes,
            r.transitions,
            r.mean_return,
            r.success_rate,
            r.collision_rate,
            r.dangerous_per_episode,
            r.policy_loss,
            r.value_loss,
            r.entropy
        ));
    }
    std::fs::write(path, text)
}

/// Success and collision shares of the sampled episodes per iteration (left axis, 0 to 1).
pub fn plot_svg(curve: &[IterationRecord], path: &Path) -> Result<(), String> {
    let root = SVGBackend::new(path, (800, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let last = curve.last().map_or(1, |r| r.iteration.max(1));
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "PPO learning curve (sampled training episodes)",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(0..last, 0.0f64..1.0)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("iteration")
        .y_desc("share of episodes")
        .draw()
        .map_err(|e| e.to_string())?;
    for (label, color, value) in [
        (
            "success",
            GREEN,
            (|r: &IterationRecord| r.success_rate) as fn(&IterationRecord) -> f64,
        ),
        ("collision", RED, |r: &IterationRecord| r.collision_rate),
    ] {
        chart
            .draw_series(LineSeries::new(
                curve.iter().map(|r| (r.iteration, value(r))),
                color.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}
