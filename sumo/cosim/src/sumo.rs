//! The installed SUMO and one running `sumo` server.

use crate::CosimError;
use std::net::{Ipv4Addr, SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use traci::Client;

/// How long `sumo` may take to open its TraCI port.
const START_TIMEOUT: Duration = Duration::from_secs(20);

/// Ports tried before giving up when each turns out taken.
const PORT_ATTEMPTS: u32 = 3;

/// How long SUMO may take to answer the version check once its port is open.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);

/// How long one TraCI answer may take (a step of a small network takes well under 1 ms).
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(30);

/// SUMO as `models fetch` installs it.
#[derive(Clone, Debug)]
pub struct SumoInstall {
    root: PathBuf,
}

impl SumoInstall {
    /// The checked install in the model cache; an error naming `actor-reasoner models fetch`
    /// when it is missing or damaged.
    pub fn locate() -> Result<SumoInstall, CosimError> {
        let root = model_fetch::installed_tree(&model_fetch::SUMO)?;
        Ok(SumoInstall { root })
    }

    /// `SUMO_HOME`: where SUMO finds its data (schemas, type maps).
    pub fn home(&self) -> PathBuf {
        self.root.join("sumo")
    }

    pub fn sumo(&self) -> PathBuf {
        self.home().join("bin").join("sumo")
    }

    pub fn netconvert(&self) -> PathBuf {
        self.home().join("bin").join("netconvert")
    }

    pub fn version(&self) -> &'static str {
        model_fetch::SUMO.version
    }
}

/// A `sumo` process serving TraCI on a loopback port; killed when dropped.
pub struct SumoProcess {
    child: Child,
    log: PathBuf,
}

impl SumoProcess {
    /// Starts `sumo -c config` with `args`, connects to it and checks its TraCI version. Its
    /// output goes to `log`.
    pub fn start(
        install: &SumoInstall,
        config: &Path,
        args: &[String],
        log: &Path,
    ) -> Result<(SumoProcess, Client), CosimError> {
        // The port is free when picked and bound by SUMO a moment later: another process can
        // take it in between (SUMO then exits with "Address already in use"); pick again.
        let mut attempt = 0;
        loop {
            attempt += 1;
            match Self::start_on(install, config, args, log, free_port()?) {
                Err(CosimError::SumoExited { output, .. })
                    if attempt < PORT_ATTEMPTS && output.contains("Address already in use") =>
                {
                    tracing::warn!("SUMO's TraCI port was taken; trying another");
                }
                result => return result,
            }
        }
    }

    fn start_on(
        install: &SumoInstall,
        config: &Path,
        args: &[String],
        log: &Path,
        port: u16,
    ) -> Result<(SumoProcess, Client), CosimError> {
        let log_file = std::fs::File::create(log).map_err(CosimError::io(log))?;
        let err_file = log_file.try_clone().map_err(CosimError::io(log))?;
        let child = Command::new(install.sumo())
            .env("SUMO_HOME", install.home())
            .arg("-c")
            .arg(config)
            .args(["--remote-port", &port.to_string()])
            .args(args)
            .stdin(Stdio::null())
            .stdout(log_file)
            .stderr(err_file)
            .spawn()
            .map_err(|source| CosimError::Spawn {
                program: install.sumo(),
                source,
            })?;
        let mut process = SumoProcess {
            child,
            log: log.to_path_buf(),
        };
        let client = process.connect(port)?;
        Ok((process, client))
    }

    /// Connects once the port is open, or tells why SUMO exited before it was.
    fn connect(&mut self, port: u16) -> Result<Client, CosimError> {
        let addr = SocketAddr::from((Ipv4Addr::LOCALHOST, port));
        let started = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().map_err(CosimError::io(&self.log))? {
                return Err(CosimError::SumoExited {
                    status: status.to_string(),
                    output: self.output_tail(),
                });
            }
            match Client::connect(addr, HANDSHAKE_TIMEOUT) {
                // Whoever listens must be our SUMO: another listener on the port (SUMO then
                // exits, the port taken) never answers the version check.
                Ok(mut client) => {
                    return match client.version() {
                        Ok(_) => {
                            client.set_timeout(ANSWER_TIMEOUT)?;
                            Ok(client)
                        }
                        Err(error) => {
                            std::thread::sleep(Duration::from_millis(50));
                            match self.exit_status() {
                                Some(status) => Err(CosimError::SumoExited {
                                    status,
                                    output: self.output_tail(),
                                }),
                                None => Err(CosimError::Traci(error)),
                            }
                        }
                    };
                }
                Err(error) if started.elapsed() > START_TIMEOUT => {
                    return Err(CosimError::Traci(error));
                }
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }

    /// The end of SUMO's output, for error messages.
    pub fn output_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
        lines[lines.len().saturating_sub(8)..].join("\n")
    }

    /// Waits for SUMO to exit after a close command (it writes its outputs first).
    pub fn wait(mut self, timeout: Duration) -> Result<(), CosimError> {
        let started = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().map_err(CosimError::io(&self.log))? {
                return if status.success() {
                    Ok(())
                } else {
                    Err(CosimError::SumoExited {
                        status: status.to_string(),
                        output: self.output_tail(),
                    })
                };
            }
            if started.elapsed() > timeout {
                return Err(CosimError::SumoExited {
                    status: format!("still running {timeout:?} after it was closed"),
                    output: self.output_tail(),
                });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// How SUMO exited, if it has.
    pub fn exit_status(&mut self) -> Option<String> {
        self.child.try_wait().ok().flatten().map(|s| s.to_string())
    }
}

impl Drop for SumoProcess {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

/// A loopback port free now (SUMO binds it a moment later; a clash shows as SUMO exiting).
fn free_port() -> Result<u16, CosimError> {
    let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0))
        .map_err(CosimError::io(Path::new("127.0.0.1:0")))?;
    let port = listener
        .local_addr()
        .map_err(CosimError::io(Path::new("127.0.0.1:0")))?
        .port();
    Ok(port)
}

/// The network a configuration runs on: the file it names when that exists, else one built
/// into `work_dir` by netconvert from the `.netccfg` recipe of the same name beside it (how the
/// shipped scenarios come, from plain node and edge files). The second value says whether
/// SUMO must be told the built file (`--net-file`).
pub fn network_for(
    install: &SumoInstall,
    config: &Path,
    work_dir: &Path,
) -> Result<(PathBuf, bool), CosimError> {
    let named = crate::files::net_file_of(config)?;
    if named.exists() {
        return Ok((named, false));
    }
    let file_name = named
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let recipe =
        named.with_file_name(file_name.trim_end_matches(".net.xml").to_string() + ".netccfg");
    if !recipe.exists() {
        return Err(CosimError::BadFile {
            path: named,
            detail: format!(
                "the network {} names is missing, and there is no {} to build it from",
                config.display(),
                recipe.display()
            ),
        });
    }
    std::fs::create_dir_all(work_dir).map_err(CosimError::io(work_dir))?;
    let built = work_dir.join(&file_name);
    let recipe_dir = recipe.parent().unwrap_or(Path::new("."));
    if newer_than_its_sources(&built, recipe_dir) {
        return Ok((built, true));
    }
    let output = Command::new(install.netconvert())
        .env("SUMO_HOME", install.home())
        .current_dir(recipe_dir)
        .arg("-c")
        .arg(recipe.file_name().unwrap_or_default())
        .arg("-o")
        .arg(std::path::absolute(&built).map_err(CosimError::io(&built))?)
        .output()
        .map_err(|source| CosimError::Spawn {
            program: install.netconvert(),
            source,
        })?;
    if !output.status.success() {
        return Err(CosimError::BadFile {
            path: recipe,
            detail: format!(
                "netconvert failed: {}",
                String::from_utf8_lossy(&output.stderr).trim()
            ),
        });
    }
    Ok((built, true))
}

/// Whether `built` exists and no file beside the recipe changed after it was written.
fn newer_than_its_sources(built: &Path, recipe_dir: &Path) -> bool {
    let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    let Some(built_at) = modified(built) else {
        return false;
    };
    std::fs::read_dir(recipe_dir)
        .map(|entries| {
            entries
                .flatten()
                .all(|e| modified(&e.path()).is_some_and(|t| t <= built_at))
        })
        .unwrap_or(false)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The retry in [`SumoProcess::start`] keys on SUMO's own words for a taken port.
    #[test]
    fn a_taken_port_is_told_as_sumos_address_in_use() {
        let install = SumoInstall::locate().unwrap_or_else(|e| panic!("{e}"));
        let taken = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).expect("a listener");
        let port = taken.local_addr().expect("its address").port();
        let config =
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/sumo/merge/merge.sumocfg");
        let dir = std::env::temp_dir().join(format!("ar-cosim-port-{}", std::process::id()));
        let (net, _) = network_for(&install, &config, &dir).expect("network");
        let args = ["--net-file".to_string(), net.display().to_string()];
        match SumoProcess::start_on(&install, &config, &args, &dir.join("sumo.log"), port) {
            Err(CosimError::SumoExited { output, .. }) => {
                assert!(output.contains("Address already in use"), "{output}");
            }
            Err(other) => panic!("{other}"),
            Ok(_) => panic!("SUMO served on a taken port"),
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
