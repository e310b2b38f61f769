//! `calibrate`'s engine: maximum-entropy IRL of the humans' safety weight and rationality over
//! recorded trajectories (`eval --trajectories`), per style when every step is labelled,
//! printed beside the values of the population that drove them (for `mixed`, its medians).

use crate::EvalError;
use crate::error::Result;
use ipc_schema::{DrivingStyle, HumanPopulation};
use reasoner::calibration::{CalibrationSettings, TrajectoryStep, calibrate, reference_ratio};
use std::io::{BufRead, Write};
use std::path::Path;

/// The steps of a JSON-lines trajectory file; blank lines are skipped, a bad line is named.
pub fn read_trajectories(path: &Path) -> Result<Vec<TrajectoryStep>> {
    let file = std::fs::File::open(path).map_err(EvalError::io(path))?;
    let mut steps: Vec<TrajectoryStep> = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(EvalError::io(path))?;
        if line.trim().is_empty() {
            continue;
        }
        let step = serde_json::from_str(&line).map_err(|e| EvalError::File {
            path: path.to_path_buf(),
            detail: format!("line {}: not a trajectory step: {e}", i + 1),
        })?;
        steps.push(step);
    }
    if steps.is_empty() {
        return Err(EvalError::File {
            path: path.to_path_buf(),
            detail: "no trajectory steps".into(),
        });
    }
    Ok(steps)
}

/// What a style's humans of `humans` are, from the world's own configuration: (target speed,
/// rationality when the population states one). A mixed human's safety ratio is the
/// reference's times three independent log-normal factors of median 1 (threshold, TTC weight,
/// over destination weight), so its median is the reference's; its rationality at the
/// reference's destination weight is its beta times one such factor, so its median is the
/// beta's.
fn population_values(
    config: &sim::WorldConfig,
    humans: HumanPopulation,
    style: DrivingStyle,
) -> (f64, Option<f64>) {
    match humans {
        HumanPopulation::Reference => (config.game.style(style).target_speed_mps, None),
        HumanPopulation::Mixed => {
            let spreads = config.mixed_population.spreads(style);
            (
                spreads.target_speed_mps.centre(),
                Some(spreads.rationality.centre()),
            )
        }
    }
}

/// The fit per style (or over all steps when some are unlabelled) as a markdown table, the
/// values of the population `humans` in brackets; `target_speed_mps` is for unlabelled humans.
pub fn write_calibration(
    steps: &[TrajectoryStep],
    humans: HumanPopulation,
    target_speed_mps: f64,
    iterations: usize,
    out: &mut impl Write,
) -> Result<()> {
    let config = sim::WorldConfig::default();
    let game = &config.game;
    let what = match humans {
        HumanPopulation::Reference => "the reference's values",
        HumanPopulation::Mixed => "the mixed population's medians",
    };
    writeln!(
        out,
        "maximum-entropy IRL over {} recorded steps; {what} in brackets",
        steps.len()
    )?;
    writeln!(
        out,
        "| humans | steps used | w_ttc * threshold / w_dest | braking distance (m) | beta (at the reference w_dest) | mean log-likelihood |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|")?;
    let groups: Vec<Option<DrivingStyle>> = if steps.iter().all(|s| s.style.is_some()) {
        DrivingStyle::ALL.iter().map(|s| Some(*s)).collect()
    } else {
        vec![None]
    };
    for group in groups {
        let selected: Vec<TrajectoryStep> = steps
            .iter()
            .filter(|s| group.is_none() || s.style == group)
            .cloned()
            .collect();
        let truth = group.map(|style| population_values(&config, humans, style));
        let (target, w_dest) = match group.zip(truth) {
            Some((style, (target, _))) => (target, game.style(style).weights.destination_distance),
            None => (
                target_speed_mps,
                game.style(DrivingStyle::General)
                    .weights
                    .destination_distance,
            ),
        };
        let settings = CalibrationSettings {
            horizon_s: game.horizon_s,
            dt_s: 0.1,
            target_speed_mps: target,
            max_decel_mps2: 4.0,
            accel_noise_mps2: 0.3,
            iterations,
        };
        let label = group.map_or("all (unlabelled)".to_string(), |s| s.to_string());
        let Some(fit) = calibrate(&selected, &settings, w_dest) else {
            writeln!(out, "| {label} | 0 | - | - | - | - |")?;
            continue;
        };
        let reference = group.map(|s| reference_ratio(game, s));
        let bracket = |x: Option<f64>| x.map(|v| format!(" [{v:.2}]")).unwrap_or_default();
        writeln!(
            out,
            "| {label} | {} | {:.2}{} | {:.1}{} | {:.2}{} | {:.3} |",
            fit.steps_used,
            fit.safety_ratio,
            bracket(reference),
            fit.braking_distance_m,
            bracket(reference.map(|r| 2.0 * r / game.horizon_s)),
            fit.beta_at_reference_scale,
            bracket(truth.and_then(|(_, beta)| beta)),
            fit.mean_log_likelihood
        )?;
    }
    Ok(())
}
