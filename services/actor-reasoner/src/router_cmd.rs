//! `actor-reasoner router`: a zenoh router from a configuration file (deploy/zenoh/router.json5:
//! TLS, logins, access control), for monitors that reach vehicles from another site. zenohd
//! runs the same file; this saves installing it.

use anyhow::{Result, bail};
use clap::Args;
use launcher::supervisor::{install_stop_handler, stop_requested};
use std::path::PathBuf;
use std::time::Duration;
use zenoh::Wait;

#[derive(Args, Debug)]
pub struct RouterArgs {
    /// The router's zenoh configuration (mode must be "router").
    #[arg(long)]
    pub config: PathBuf,
}

pub fn run(args: RouterArgs) -> Result<()> {
    let config = zenoh::Config::from_file(&args.config)
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.config.display()))?;
    let mode = config
        .get_json("mode")
        .map_err(|e| anyhow::anyhow!("{}: mode: {e}", args.config.display()))?;
    if mode.trim_matches('"') != "router" {
        bail!(
            "{}: mode is {mode}, a router needs mode \"router\"",
            args.config.display()
        );
    }
    let listening = config
        .get_json("listen/endpoints")
        .unwrap_or_else(|_| "its configured endpoints".to_string());
    install_stop_handler();
    let session = zenoh::open(config)
        .wait()
        .map_err(|e| anyhow::anyhow!("starting the router: {e}"))?;
    println!(
        "router {} listening on {listening} (Ctrl-C stops)",
        session.zid()
    );
    while !stop_requested() {
        std::thread::sleep(Duration::from_millis(100));
    }
    session
        .close()
        .wait()
        .map_err(|e| anyhow::anyhow!("closing the router: {e}"))?;
    println!("router stopped");
    Ok(())
}
