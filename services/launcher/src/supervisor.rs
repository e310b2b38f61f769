//! The stack as separate processes, supervised.
//!
//! Each service runs as `EXE service NAME --config FILE`, where `EXE` is the `actor-reasoner`
//! executable that asked (so the processes are always of one build); its stdout carries status
//! lines, its stderr goes to a log file. A service that dies is restarted (a few times); SIGINT/SIGTERM stop everything
//! cleanly. With `--world` the simulator drives the stack and the launch ends with it.

use crate::error::{Context, LaunchError, Result, bail};
use stack::service::ServiceName;
use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How a launch runs.
#[derive(Clone, Debug)]
pub struct LaunchOptions {
    /// The stack's TOML configuration; `None`: every key's default.
    pub config: Option<PathBuf>,
    /// Also run the simulator (`ar-world`); the launch ends when its episodes are done.
    pub world: bool,
    /// Where the services' logs go.
    pub logs: PathBuf,
    /// Restarts allowed per service before the launch gives up on it.
    pub max_restarts: u32,
    /// Redraw the status block in place (the output is a terminal); else print it every 5 s.
    pub redraw: bool,
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn request_stop(_signal: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// SIGINT and SIGTERM ask the supervisor to stop its services (they get SIGTERM in turn).
pub fn install_stop_handler() {
    let handler = request_stop as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

pub fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

struct Managed {
    name: ServiceName,
    child: Child,
    restarts: u32,
    exited: Option<std::process::ExitStatus>,
}

/// Status lines of every service, as their stdout readers saw them.
pub type Statuses = Arc<Mutex<BTreeMap<&'static str, String>>>;

pub struct Supervisor {
    exe: PathBuf,
    config: Option<PathBuf>,
    logs: PathBuf,
    max_restarts: u32,
    services: Vec<Managed>,
    pub statuses: Statuses,
}

impl Supervisor {
    /// A supervisor that runs the services as `exe service NAME`.
    pub fn new(
        exe: &Path,
        config: Option<PathBuf>,
        logs: &Path,
        max_restarts: u32,
    ) -> Result<Self> {
        std::fs::create_dir_all(logs)
            .with_context(|| format!("creating the log directory {}", logs.display()))?;
        Ok(Self {
            exe: exe.to_path_buf(),
            config,
            logs: logs.to_path_buf(),
            max_restarts,
            services: Vec::new(),
            statuses: Arc::new(Mutex::new(BTreeMap::new())),
        })
    }

    pub fn log_path(&self, name: ServiceName) -> PathBuf {
        self.logs.join(format!("{}.log", name.binary()))
    }

    fn spawn(&self, name: ServiceName) -> Result<Child> {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.log_path(name))
            .with_context(|| format!("opening {}", self.log_path(name).display()))?;
        let mut command = Command::new(&self.exe);
        command.arg("service").arg(name.short());
        if let Some(config) = &self.config {
            command.arg("--config").arg(config);
        }
        let mut child = command
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting {}", name.binary()))?;
        if let Some(stdout) = child.stdout.take() {
            let statuses = Arc::clone(&self.statuses);
            let key = name.short();
            std::thread::spawn(move || {
                for line in std::io::BufReader::new(stdout)
                    .lines()
                    .map_while(Result::ok)
                {
                    if let Some(text) = line
                        .strip_prefix("status ")
                        .and_then(|rest| rest.split_once(": "))
                        .map(|(_, text)| text.to_string())
                        && let Ok(mut map) = statuses.lock()
                    {
                        map.insert(key, text);
                    }
                }
            });
        }
        Ok(child)
    }

    pub fn start(&mut self, name: ServiceName) -> Result<()> {
        let child = self.spawn(name)?;
        self.services.push(Managed {
            name,
            child,
            restarts: 0,
            exited: None,
        });
        Ok(())
    }

    /// The process id of each running service, and how often it was restarted.
    pub fn running(&self) -> Vec<(ServiceName, u32, u32)> {
        self.services
            .iter()
            .filter(|s| s.exited.is_none())
            .map(|s| (s.name, s.child.id(), s.restarts))
            .collect()
    }

    pub fn status_of(&self, name: ServiceName) -> Option<String> {
        self.statuses.lock().ok()?.get(name.short()).cloned()
    }

    /// Waits until every started service has reported (each reports when ready).
    pub fn wait_ready(&mut self, timeout: Duration) -> Result<()> {
        let started = Instant::now();
        loop {
            self.poll()?;
            let waiting: Vec<&str> = self
                .services
                .iter()
                .filter(|s| self.status_of(s.name).is_none())
                .map(|s| s.name.binary())
                .collect();
            if waiting.is_empty() {
                return Ok(());
            }
            if stop_requested() {
                bail!("stopped while waiting for {}", waiting.join(", "));
            }
            if started.elapsed() > timeout {
                bail!(
                    "not ready after {timeout:?}: {} (logs in {})",
                    waiting.join(", "),
                    self.logs.display()
                );
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Notices exited services and restarts the ones that died; `Ok(Some(status))` when
    /// the world (which is not restarted) has finished.
    pub fn poll(&mut self) -> Result<Option<std::process::ExitStatus>> {
        let mut world_done = None;
        for index in 0..self.services.len() {
            let service = &mut self.services[index];
            if service.exited.is_some() {
                continue;
            }
            let Some(status) = service.child.try_wait()? else {
                continue;
            };
            let name = service.name;
            if name == ServiceName::World {
                service.exited = Some(status);
                world_done = Some(status);
                continue;
            }
            if stop_requested() {
                service.exited = Some(status);
                continue;
            }
            if service.restarts >= self.max_restarts {
                service.exited = Some(status);
                bail!(
                    "{} died ({status}) {} times; giving up (log: {})",
                    name.binary(),
                    service.restarts + 1,
                    self.log_path(name).display()
                );
            }
            let restarts = service.restarts + 1;
            tracing::warn!(
                "{} died ({status}); restarting (log: {})",
                name.binary(),
                self.log_path(name).display()
            );
            if let Ok(mut map) = self.statuses.lock() {
                map.remove(name.short());
            }
            let child = self.spawn(name)?;
            self.services[index] = Managed {
                name,
                child,
                restarts,
                exited: None,
            };
        }
        Ok(world_done)
    }

    /// SIGTERM to every running service; SIGKILL after `grace`.
    pub fn stop(&mut self, grace: Duration) {
        for s in self.services.iter().filter(|s| s.exited.is_none()) {
            // SAFETY: signalling our own child.
            unsafe {
                libc::kill(s.child.id() as libc::pid_t, libc::SIGTERM);
            }
        }
        let started = Instant::now();
        for s in self.services.iter_mut().filter(|s| s.exited.is_none()) {
            loop {
                if let Ok(Some(status)) = s.child.try_wait() {
                    s.exited = Some(status);
                    break;
                }
                if started.elapsed() > grace {
                    tracing::warn!("{} did not stop within {grace:?}: killed", s.name.binary());
                    let _ = s.child.kill();
                    s.exited = s.child.wait().ok();
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }

    /// One line per service: its latest status.
    pub fn status_block(&self) -> Vec<String> {
        self.services
            .iter()
            .map(|s| {
                let state = match (s.exited, self.status_of(s.name)) {
                    (Some(status), _) => format!("exited ({status})"),
                    (None, Some(text)) => text,
                    (None, None) => "starting".into(),
                };
                let restarts = if s.restarts > 0 {
                    format!(" [restarted {}x]", s.restarts)
                } else {
                    String::new()
                };
                format!("{:>13}{restarts}: {state}", s.name.binary())
            })
            .collect()
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(5));
    }
}

/// Redraws the status block in place on a terminal; elsewhere prints it every few seconds.
struct StatusView {
    tty: bool,
    drawn: usize,
    last_print: Option<Instant>,
}

impl StatusView {
    fn show(&mut self, lines: &[String], out: &mut dyn Write) {
        if self.tty {
            if self.drawn > 0 {
                let _ = write!(out, "\x1b[{}A", self.drawn);
            }
            let width = 160;
            for line in lines {
                let shown: String = line.chars().take(width).collect();
                let _ = writeln!(out, "\x1b[2K{shown}");
            }
            self.drawn = lines.len();
        } else if self
            .last_print
            .is_none_or(|t| t.elapsed() >= Duration::from_secs(5))
        {
            for line in lines {
                let _ = writeln!(out, "{line}");
            }
            self.last_print = Some(Instant::now());
        }
        let _ = out.flush();
    }
}

/// Starts the stack from `exe` as `args` say and supervises it until SIGINT/SIGTERM (or, with
/// the simulator, until its episodes are done), showing the services' status on `out`.
pub fn launch(args: &LaunchOptions, exe: &Path, out: &mut dyn Write) -> Result<()> {
    install_stop_handler();
    if let Some(path) = &args.config {
        // Checked here too, so a bad key is one clear error rather than five dying services.
        stack::config::StackConfig::load(path)?;
    }
    let mut supervisor = Supervisor::new(exe, args.config.clone(), &args.logs, args.max_restarts)?;
    for name in ServiceName::STACK {
        supervisor.start(name)?;
    }
    writeln!(
        out,
        "starting {} services (logs in {})",
        ServiceName::STACK.len(),
        args.logs.display()
    )?;
    supervisor.wait_ready(Duration::from_secs(300))?;
    if args.world {
        supervisor.start(ServiceName::World)?;
    }
    let mut view = StatusView {
        tty: args.redraw,
        drawn: 0,
        last_print: None,
    };
    let result = loop {
        if stop_requested() {
            break Ok(());
        }
        match supervisor.poll() {
            Ok(Some(status)) if status.success() => break Ok(()),
            Ok(Some(status)) => {
                break Err(LaunchError::Failed(format!("ar-world failed: {status}")));
            }
            Ok(None) => {}
            Err(e) => break Err(e),
        }
        view.show(&supervisor.status_block(), out);
        std::thread::sleep(Duration::from_millis(250));
    };
    view.show(&supervisor.status_block(), out);
    writeln!(out, "stopping")?;
    supervisor.stop(Duration::from_secs(5));
    result
}
