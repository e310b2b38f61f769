//! `actor-reasoner calibrate`: fit the humans' safety weight and rationality by maximum-entropy
//! IRL from recorded trajectories.

use anyhow::Result;
use clap::Args;
use evaluation::calibration_runs;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// JSON lines of per-step human states and accelerations (`eval --trajectories` writes them).
    #[arg(long)]
    pub trajectories: PathBuf,
    /// The population that drove them, whose values the fit is printed beside: `reference`
    /// or `mixed` (its medians; record with `eval --humans mixed --trajectories`, which keeps
    /// each mixed human's options and reaction time from the simulator).
    #[arg(long, default_value_t = ipc_schema::HumanPopulation::default())]
    pub humans: ipc_schema::HumanPopulation,
    /// Target speed of unlabelled humans (labelled ones use their style's).
    #[arg(long, default_value_t = 10.0)]
    pub target_speed: f64,
    /// Gradient steps of the maximum-entropy fit.
    #[arg(long, default_value_t = 400)]
    pub iterations: usize,
}

pub fn run(args: CalibrateArgs) -> Result<()> {
    let steps = calibration_runs::read_trajectories(&args.trajectories)?;
    calibration_runs::write_calibration(
        &steps,
        args.humans,
        args.target_speed,
        args.iterations,
        &mut std::io::stdout().lock(),
    )?;
    Ok(())
}
