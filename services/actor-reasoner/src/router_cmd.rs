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

/// Where the shipped zenoh templates are: installed, or in this repository.
fn default_templates() -> PathBuf {
    let installed = PathBuf::from("/usr/local/share/doc/actor-reasoner/deploy/zenoh");
    if installed.is_dir() {
        installed
    } else {
        PathBuf::from("deploy/zenoh")
    }
}

#[derive(clap::Subcommand, Debug)]
pub enum CredentialsCommand {
    /// On the router's machine: users.txt, router.json5 with one login per vehicle confined to
    /// av/<vehicle>/**, bridge-to-router-<vehicle>.json5 for each vehicle (copy it there),
    /// monitor-remote.json5 and operator-remote.json5.
    Router {
        /// A vehicle's name (its `[ipc] vehicle`); repeat for each.
        #[arg(long = "vehicle", required = true)]
        vehicles: Vec<String>,
        /// The templates (deploy/zenoh).
        #[arg(long)]
        templates: Option<PathBuf>,
        /// Where the router's files go.
        #[arg(long, default_value = "/etc/actor-reasoner/zenoh")]
        out: PathBuf,
    },
    /// For simulated runs in secured V2V mode: a fleet authority's secret (v2v-authority.secret,
    /// for `[world] sign_with`) and the trust store that trusts it (v2v-authorities.hex, for
    /// `[perception] trust_store`). Kept when present.
    V2v {
        /// Where the secret and the trust store go.
        #[arg(long, default_value = "/etc/actor-reasoner")]
        out: PathBuf,
    },
    /// On a vehicle, for monitors on its own network: users.txt (monitor, operator) and
    /// bridge-acl.json5.
    Local {
        /// The templates (deploy/zenoh).
        #[arg(long)]
        templates: Option<PathBuf>,
        /// Where the vehicle's zenoh files go.
        #[arg(long, default_value = "/etc/actor-reasoner/zenoh")]
        out: PathBuf,
    },
}

pub fn credentials(what: CredentialsCommand) -> Result<()> {
    let written = match what {
        CredentialsCommand::Router {
            vehicles,
            templates,
            out,
        } => monitor::fleet::generate_router(
            &templates.unwrap_or_else(default_templates),
            &vehicles,
            &out,
        )?,
        CredentialsCommand::V2v { out } => v2v_authority(&out)?,
        CredentialsCommand::Local { templates, out } => {
            monitor::fleet::generate_local(&templates.unwrap_or_else(default_templates), &out)?
        }
    };
    for path in written {
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// The simulated fleet's authority in `out`: its secret (0600) and a trust store for it.
fn v2v_authority(out: &std::path::Path) -> Result<Vec<PathBuf>> {
    use anyhow::Context;
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let secret_path = out.join("v2v-authority.secret");
    if !secret_path.exists() {
        let secret = monitor::fleet::random_hex(32)?;
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&secret_path)
            .with_context(|| format!("creating {}", secret_path.display()))?;
        std::io::Write::write_all(&mut file, format!("{secret}\n").as_bytes())?;
    }
    let secret = v2v::security::Authority::read_secret(&secret_path).map_err(anyhow::Error::msg)?;
    let authority = v2v::security::Authority::simulated_fleet(&secret)
        .context("the secret is not a P-256 scalar: delete it and run again")?;
    let hex = v2v::security::hex(authority.certificate());
    let store = out.join("v2v-authorities.hex");
    std::fs::write(
        &store,
        format!("# The simulated fleet's authority (actor-reasoner credentials v2v)\n{hex}\n"),
    )
    .with_context(|| format!("writing {}", store.display()))?;
    Ok(vec![secret_path, store])
}
