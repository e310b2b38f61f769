//! `actor-reasoner record` and `replay`: a vehicle's zenoh topics to MCAP and back.

use crate::launch::{install_stop_handler, stop_requested};
use anyhow::{Context, Result, bail};
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;
use zenoh::Wait;

#[derive(Args, Debug)]
pub struct RecordArgs {
    /// The MCAP file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// The bridge (or router) to connect to.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub connect: String,
    #[arg(long, default_value = "av1")]
    pub vehicle: String,
    /// Stop after this long (default: at Ctrl-C).
    #[arg(long)]
    pub seconds: Option<f64>,
}

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// An MCAP file written by `record`.
    pub file: PathBuf,
    /// Times the recorded pace.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Where monitors connect to the replay.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub listen: String,
}

fn session(mode: &str, key: &str, endpoint: &str) -> Result<zenoh::Session> {
    let mut config = zenoh::Config::default();
    let endpoints = serde_json::to_string(&[endpoint])?;
    for (k, v) in [
        ("mode", format!("\"{mode}\"")),
        (key, endpoints),
        ("scouting/multicast/enabled", "false".to_string()),
    ] {
        config
            .insert_json5(k, &v)
            .map_err(|e| anyhow::anyhow!("zenoh config {k}: {e}"))?;
    }
    zenoh::open(config)
        .wait()
        .map_err(|e| anyhow::anyhow!("zenoh session on {endpoint}: {e}"))
}

pub fn run_record(args: RecordArgs) -> Result<()> {
    install_stop_handler();
    crate::prepare_output(&args.out)?;
    let session = session("client", "connect/endpoints", &args.connect)?;
    let started = Instant::now();
    println!(
        "recording av/{}/* from {} into {} (Ctrl-C stops)",
        args.vehicle,
        args.connect,
        args.out.display()
    );
    let counts = stack::recording::record(&session, &args.vehicle, &args.out, |_| {
        stop_requested()
            || args
                .seconds
                .is_some_and(|s| started.elapsed().as_secs_f64() >= s)
    })
    .with_context(|| format!("recording into {}", args.out.display()))?;
    for (topic, n) in &counts {
        println!("  {topic}: {n} messages");
    }
    Ok(())
}

pub fn run_replay(args: ReplayArgs) -> Result<()> {
    if !(args.speed.is_finite() && args.speed > 0.0) {
        bail!("--speed must be a positive number, got {}", args.speed);
    }
    install_stop_handler();
    let session = session("peer", "listen/endpoints", &args.listen)?;
    println!(
        "replaying {} on {} at {}x",
        args.file.display(),
        args.listen,
        args.speed
    );
    let sent = stack::recording::replay(&session, &args.file, args.speed, stop_requested)
        .with_context(|| format!("replaying {}", args.file.display()))?;
    println!("{sent} messages replayed");
    Ok(())
}
