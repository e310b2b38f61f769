//! `actor-reasoner bench sim`: simulator throughput on one core and on all cores.

use crate::ScenarioArg;
use crate::eval::{PolicyArg, run_one};
use anyhow::Result;
use clap::Args;
use rayon::prelude::*;
use sim::{EpisodeKind, WorldConfig};
use std::time::Instant;

#[derive(Args, Debug)]
pub struct BenchSimArgs {
    #[arg(long, value_enum, default_value = "all")]
    pub scenario: ScenarioArg,
    #[arg(long, value_enum, default_value = "idm")]
    pub policy: PolicyArg,
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Human drivers per episode (more than 1 only at the intersection).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=3))]
    pub hvs: u8,
}

struct Measured {
    episodes: u64,
    steps: u64,
    seconds: f64,
}

fn measure(
    kind: EpisodeKind,
    policy: PolicyArg,
    seed: u64,
    episodes: u64,
    full_length: bool,
    parallel: bool,
) -> Result<Measured> {
    let config = WorldConfig::default();
    let one = |episode: u64| -> Result<u64> {
        let run = run_one(
            kind,
            policy.baseline(),
            seed,
            episode,
            &config,
            full_length,
            false,
        )?;
        Ok(run.record.metrics.steps as u64)
    };
    let start = Instant::now();
    let steps: u64 = if parallel {
        (0..episodes)
            .into_par_iter()
            .map(one)
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .sum()
    } else {
        (0..episodes)
            .map(one)
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .sum()
    };
    Ok(Measured {
        episodes,
        steps,
        seconds: start.elapsed().as_secs_f64(),
    })
}

pub fn run_sim(args: BenchSimArgs) -> Result<()> {
    let cores = rayon::current_num_threads();
    let hv_count = args.hvs as usize;
    if hv_count > 1 && args.scenario != ScenarioArg::Intersection {
        anyhow::bail!("--hvs {hv_count} is only available with --scenario intersection");
    }
    println!(
        "simulator throughput, policy {:?}, {} human(s), {} episodes per row, {} core(s) available",
        args.policy, hv_count, args.episodes, cores
    );
    println!("| scenario | episode length | cores | episodes/s | steps/s | µs/step | mean steps |");
    println!("|---|---|---|---|---|---|---|");
    for scenario in args.scenario.kinds() {
        let kind = EpisodeKind {
            scenario,
            hv_count,
            style: None,
        };
        // Warm-up: builds the scenario geometry once, outside the timing.
        measure(kind, args.policy, args.seed, 10, false, false)?;
        for full_length in [true, false] {
            for parallel in [false, true] {
                let m = measure(
                    kind,
                    args.policy,
                    args.seed,
                    args.episodes,
                    full_length,
                    parallel,
                )?;
                println!(
                    "| {} | {} | {} | {:.0} | {:.0} | {:.2} | {:.1} |",
                    scenario,
                    if full_length {
                        "200 steps (forced)"
                    } else {
                        "until done"
                    },
                    if parallel { cores } else { 1 },
                    m.episodes as f64 / m.seconds,
                    m.steps as f64 / m.seconds,
                    1e6 * m.seconds / m.steps as f64,
                    m.steps as f64 / m.episodes as f64,
                );
            }
        }
    }
    Ok(())
}
