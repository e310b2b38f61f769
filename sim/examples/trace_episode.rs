//! Prints one episode step by step: `cargo run --release -p sim --example trace_episode --
//! SCENARIO HV_COUNT POLICY RUN_SEED EPISODE`.

use ipc_schema::ScenarioKind;
use sim::{BaselineKind, EpisodeKind, WorldConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let usage = "usage: trace_episode SCENARIO HV_COUNT POLICY RUN_SEED EPISODE";
    let [_, scenario, hvs, policy, seed, episode] = args.as_slice() else {
        return Err(usage.into());
    };
    let scenario: ScenarioKind = scenario.parse()?;
    let policy: BaselineKind = policy.parse()?;
    let episode: u64 = episode.parse()?;
    let kind = EpisodeKind {
        scenario,
        hv_count: hvs.parse()?,
        style: None,
    };
    let config = WorldConfig::default();
    let run =
        sim::run_baseline_episode(kind, policy, seed.parse()?, episode, &config, false, true)?;
    println!("{}", serde_json::to_string_pretty(&run.record.spec)?);
    for p in &run.trajectory {
        println!(
            "t={:5.1} id={} x={:7.2} y={:7.2} v={:5.2} a={:5.2} active={}",
            p.time_s, p.vehicle_id, p.x_m, p.y_m, p.speed_mps, p.accel_mps2, p.active
        );
    }
    println!("{}", serde_json::to_string_pretty(&run.record.metrics)?);
    for i in &run.record.instructions {
        println!(
            "{:5.1}s vehicle {} says {:?} ({})",
            i.time_s, i.vehicle_id, i.text, i.intent
        );
    }
    Ok(())
}
