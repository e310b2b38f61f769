//! `actor-reasoner calibrate`: fit the humans' safety weight and rationality by maximum-entropy
//! IRL from recorded trajectories.

use anyhow::{Context, Result, bail};
use clap::Args;
use ipc_schema::DrivingStyle;
use reasoner::calibration::{CalibrationSettings, TrajectoryStep, calibrate, reference_ratio};
use std::io::BufRead;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// JSON lines of per-step human states and accelerations (`eval --trajectories` writes them).
    #[arg(long)]
    pub trajectories: PathBuf,
    /// Target speed of unlabelled humans (labelled ones use their style's).
    #[arg(long, default_value_t = 10.0)]
    pub target_speed: f64,
    /// Gradient steps of the maximum-entropy fit.
    #[arg(long, default_value_t = 400)]
    pub iterations: usize,
}

pub fn run(args: CalibrateArgs) -> Result<()> {
    let file = std::fs::File::open(&args.trajectories)
        .with_context(|| format!("cannot open {}", args.trajectories.display()))?;
    let mut steps: Vec<TrajectoryStep> = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| {
            format!(
                "{}: cannot read line {}",
                args.trajectories.display(),
                i + 1
            )
        })?;
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str(&line) {
            Ok(step) => steps.push(step),
            Err(e) => bail!(
                "{} line {}: not a trajectory step: {e}",
                args.trajectories.display(),
                i + 1
            ),
        }
    }
    if steps.is_empty() {
        bail!("{}: no trajectory steps", args.trajectories.display());
    }
    let game = sim::WorldConfig::default().game;
    println!(
        "maximum-entropy IRL over {} recorded steps; reference values in brackets",
        steps.len()
    );
    println!(
        "| humans | steps used | w_ttc * threshold / w_dest | braking distance (m) | beta (at the reference w_dest) | mean log-likelihood |"
    );
    println!("|---|---|---|---|---|---|");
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
        let (target, w_dest) = match group {
            Some(style) => (
                game.style(style).target_speed_mps,
                game.style(style).weights.destination_distance,
            ),
            None => (
                args.target_speed,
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
            iterations: args.iterations,
        };
        let label = group.map_or("all (unlabelled)".to_string(), |s| s.to_string());
        let Some(fit) = calibrate(&selected, &settings, w_dest) else {
            println!("| {label} | 0 | - | - | - | - |");
            continue;
        };
        let reference = group.map(|s| reference_ratio(&game, s));
        let bracket = |x: Option<f64>| x.map(|v| format!(" [{v:.2}]")).unwrap_or_default();
        println!(
            "| {label} | {} | {:.2}{} | {:.1}{} | {:.2} | {:.3} |",
            fit.steps_used,
            fit.safety_ratio,
            bracket(reference),
            fit.braking_distance_m,
            bracket(reference.map(|r| 2.0 * r / game.horizon_s)),
            fit.beta_at_reference_scale,
            fit.mean_log_likelihood
        );
    }
    Ok(())
}
