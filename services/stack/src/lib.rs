//! What the deployed Actor-Reasoner's processes share, and nothing heavier: the iceoryx2
//! topics ([`ipc`]), the stack's TOML file ([`config`]), the checks every outside input
//! passes ([`admission`]), and the supervision every service
//! loop runs under ([`service`]: systemd readiness and watchdog, status lines, logging,
//! scheduling). Each process is its own package (`services/<name>`) with a thin `main`
//! calling [`service_main`], so a process links only what it runs.

pub mod admission;
pub mod config;
pub mod ipc;
pub mod service;

use std::path::PathBuf;

#[derive(clap::Parser, Debug)]
struct ServiceArgs {
    /// The stack's TOML configuration (every key has a default; see deploy/config/).
    #[arg(long)]
    config: Option<PathBuf>,
}

/// The whole `main` of an `ar-*` binary: parse `--config`, log to stderr, run the service.
pub fn service_main(
    name: service::ServiceName,
    run: fn(&config::StackConfig) -> Result<(), service::ServiceError>,
) -> anyhow::Result<()> {
    use anyhow::Context;
    use clap::Parser;
    let args = ServiceArgs::parse();
    service::init_logging();
    let config = config::StackConfig::load_or_default(args.config.as_deref())?;
    run(&config).with_context(|| format!("{} failed", name.binary()))
}
