//! The deployed Actor-Reasoner: the processes of design.md as library code, so the `ar-*`
//! binaries, `actor-reasoner launch` and the tests run the same loops.
//!
//! - [`ipc`]: the iceoryx2 topics every process shares.
//! - [`v2v`]: ETSI CAMs and instruction messages over UDP, and the gate that checks them.
//! - [`perception`]: CAMs to tracks on the map's routes to scene frames.
//! - [`service`]: the loops of `ar-perception`, `ar-reasoner`, `ar-actor`, `ar-actuation`,
//!   `ar-world`; [`bridge`]: `ar-bridge` to zenoh.
//! - [`config`]: the stack's TOML file.

pub mod bridge;
pub mod config;
pub mod ipc;
pub mod perception;
pub mod recording;
pub mod service;
pub mod v2v;

use std::path::PathBuf;

#[derive(clap::Parser, Debug)]
struct ServiceArgs {
    /// The stack's TOML configuration (every key has a default; see deploy/config/).
    #[arg(long)]
    config: Option<PathBuf>,
}

/// The whole `main` of an `ar-*` binary: parse `--config`, log to stderr, run the service.
pub fn service_main(name: service::ServiceName) -> anyhow::Result<()> {
    use anyhow::Context;
    use clap::Parser;
    let args = ServiceArgs::parse();
    service::init_logging();
    let config = config::StackConfig::load_or_default(args.config.as_deref())?;
    service::run(name, &config).with_context(|| format!("{} failed", name.binary()))
}
