//! `actor-reasoner record` and `replay`: a vehicle's topics (zenoh, or iceoryx2 on the
//! vehicle) to MCAP, and MCAP back onto zenoh.

use anyhow::{Context, Result, bail};
use clap::Args;
use launcher::supervisor::{install_stop_handler, stop_requested};
use std::path::PathBuf;
use std::time::Instant;
use zenoh::Wait;

#[derive(Args, Debug)]
pub struct RecordArgs {
    /// The MCAP file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// The bridge, replay or router to connect to [default without --zenoh-config:
    /// tcp/127.0.0.1:7447].
    #[arg(long, conflicts_with = "local")]
    pub connect: Option<String>,
    /// A zenoh configuration file (router, TLS, credentials): see deploy/zenoh/.
    #[arg(long, conflicts_with = "local")]
    pub zenoh_config: Option<PathBuf>,
    /// Record straight from iceoryx2 on the vehicle (every message, no bridge needed).
    #[arg(long)]
    pub local: bool,
    /// The stack's configuration (with --local: which iceoryx2 prefix and vehicle).
    #[arg(long, requires = "local")]
    pub config: Option<PathBuf>,
    /// The vehicle [default: av1, or the configuration's with --local].
    #[arg(long)]
    pub vehicle: Option<String>,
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

/// The replayer's session: a peer listening where monitors connect.
fn listening_peer(endpoint: &str) -> Result<zenoh::Session> {
    let mut config = zenoh::Config::default();
    let endpoints = serde_json::to_string(&[endpoint])?;
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", endpoints),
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
    let started = Instant::now();
    let out_of_time = |seconds: Option<f64>| {
        stop_requested() || seconds.is_some_and(|s| started.elapsed().as_secs_f64() >= s)
    };
    let counts = if args.local {
        let config = stack::config::StackConfig::load_or_default(args.config.as_deref())?;
        let vehicle = args.vehicle.unwrap_or_else(|| config.ipc.vehicle.clone());
        let ipc = stack::ipc::Ipc::open("ar-record", &config.ipc_settings())
            .context("opening the vehicle's shared memory")?;
        println!(
            "recording vehicle {vehicle} from iceoryx2 (prefix {:?}) into {} (Ctrl-C stops)",
            config.ipc.prefix,
            args.out.display()
        );
        let (counts, corrupt) =
            recorder::record_local(&ipc, &vehicle, &args.out, |_| out_of_time(args.seconds))
                .with_context(|| format!("recording into {}", args.out.display()))?;
        if corrupt > 0 {
            println!("  {corrupt} corrupt messages not recorded");
        }
        counts
    } else {
        let vehicle = args.vehicle.unwrap_or_else(|| "av1".to_string());
        let config =
            monitor::subscription_config(args.connect.as_deref(), args.zenoh_config.as_deref())?;
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| anyhow::anyhow!("opening the zenoh session: {e}"))?;
        println!(
            "recording av/{vehicle}/* from {} into {} (Ctrl-C stops)",
            args.connect
                .as_deref()
                .unwrap_or("the configured endpoints"),
            args.out.display()
        );
        recorder::record(&session, &vehicle, &args.out, |_| out_of_time(args.seconds))
            .with_context(|| format!("recording into {}", args.out.display()))?
    };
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
    let session = listening_peer(&args.listen)?;
    println!(
        "replaying {} on {} at {}x",
        args.file.display(),
        args.listen,
        args.speed
    );
    let sent = recorder::replay(&session, &args.file, args.speed, stop_requested)
        .with_context(|| format!("replaying {}", args.file.display()))?;
    println!("{sent} messages replayed");
    Ok(())
}
