//! `bench sim`: simulator throughput on one core and on all cores.

use crate::{EvalError, Result};
use ipc_schema::ScenarioKind;
use rayon::prelude::*;
use sim::{BaselineKind, EpisodeKind, WorldConfig};
use std::io::Write;
use std::time::Instant;

/// What `bench sim` measures.
#[derive(Clone, Debug)]
pub struct SimOptions {
    pub scenarios: Vec<ScenarioKind>,
    pub policy: BaselineKind,
    pub episodes: u64,
    pub seed: u64,
    /// Human drivers per episode (more than 1 only at the intersection).
    pub hv_count: usize,
}

struct Measured {
    episodes: u64,
    steps: u64,
    seconds: f64,
}

fn measure(
    kind: EpisodeKind,
    policy: BaselineKind,
    seed: u64,
    episodes: u64,
    full_length: bool,
    parallel: bool,
) -> Result<Measured> {
    let config = WorldConfig::default();
    let one = |episode: u64| -> Result<u64> {
        let run =
            sim::run_baseline_episode(kind, policy, seed, episode, &config, full_length, false)?;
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

/// Episodes per second on one core and on all cores, each scenario run to completion and
/// forced to its full length.
pub fn run_sim(args: &SimOptions, out: &mut dyn Write) -> Result<()> {
    let cores = rayon::current_num_threads();
    let hv_count = args.hv_count;
    if hv_count == 0 || hv_count > sim::episode::MAX_HUMANS {
        return Err(EvalError::invalid(format!(
            "--hvs {hv_count}: 1 to {} human drivers",
            sim::episode::MAX_HUMANS
        )));
    }
    writeln!(
        out,
        "simulator throughput, policy {:?}, {} human(s), {} episodes per row, {} core(s) available",
        args.policy, hv_count, args.episodes, cores
    )?;
    writeln!(
        out,
        "| scenario | episode length | cores | episodes/s | steps/s | µs/step | mean steps |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|")?;
    for &scenario in &args.scenarios {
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
                writeln!(
                    out,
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
                )?;
            }
        }
    }
    Ok(())
}
