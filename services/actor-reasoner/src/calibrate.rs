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
        args.target_speed,
        args.iterations,
        &mut std::io::stdout().lock(),
    )?;
    Ok(())
}
