//! What every service loop shares. Each process package (`ar-perception`, `ar-reasoner`,
//! `ar-actor`, `ar-actuation`, `ar-world`, `ar-bridge`) has a `run(&StackConfig) ->
//! Result<(), ServiceError>` that opens its inputs and outputs (named at the top of its
//! library), tells systemd it is ready, and loops until SIGTERM/SIGINT, pinging the watchdog
//! and reporting a one-line status.
//!
//! Status lines go to stdout as `status <service>: <text>` (what `launch` shows); logs go
//! to stderr through `tracing`.

use std::io::Write;
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Ipc(#[from] crate::ipc::IpcError),
    #[error("{what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    #[error("{0}")]
    Setup(String),
}

impl ServiceError {
    pub fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> ServiceError {
        let what = what.into();
        move |source| ServiceError::Io { what, source }
    }
}

/// The services a stack runs, by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ServiceName {
    Perception,
    Reasoner,
    Actor,
    Actuation,
    World,
    Bridge,
}

impl ServiceName {
    pub const STACK: [ServiceName; 5] = [
        ServiceName::Perception,
        ServiceName::Reasoner,
        ServiceName::Actor,
        ServiceName::Actuation,
        ServiceName::Bridge,
    ];

    pub fn binary(self) -> &'static str {
        match self {
            ServiceName::Perception => "ar-perception",
            ServiceName::Reasoner => "ar-reasoner",
            ServiceName::Actor => "ar-actor",
            ServiceName::Actuation => "ar-actuation",
            ServiceName::World => "ar-world",
            ServiceName::Bridge => "ar-bridge",
        }
    }

    pub fn short(self) -> &'static str {
        self.binary().trim_start_matches("ar-")
    }
}

/// systemd notification, watchdog and the status line of one service.
pub struct Supervision {
    service: &'static str,
    watchdog: Option<Duration>,
    last_ping: Instant,
    last_status: Instant,
    status_period: Duration,
}

impl Supervision {
    pub fn new(service: &'static str) -> Self {
        Self {
            service,
            watchdog: sd_notify::watchdog_enabled(),
            last_ping: Instant::now(),
            last_status: Instant::now(),
            status_period: Duration::from_millis(500),
        }
    }

    /// The longest a loop may sleep between two [`Supervision::tick`]s.
    pub fn max_sleep(&self) -> Duration {
        self.watchdog.map_or(Duration::from_millis(200), |w| {
            (w / 4).min(Duration::from_millis(200))
        })
    }

    pub fn ready(&mut self, status: &str) {
        let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
        tracing::info!("{}: ready ({status})", self.service);
        self.status(status);
    }

    /// Pings the watchdog when due; true when a status line is due.
    pub fn tick(&mut self) -> bool {
        if let Some(w) = self.watchdog
            && self.last_ping.elapsed() >= w / 2
        {
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
            self.last_ping = Instant::now();
        }
        self.last_status.elapsed() >= self.status_period
    }

    pub fn status(&mut self, text: &str) {
        self.last_status = Instant::now();
        let _ = sd_notify::notify(&[sd_notify::NotifyState::Status(text)]);
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "status {}: {text}", self.service);
        let _ = out.flush();
    }

    pub fn stopping(&mut self) {
        let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
        tracing::info!("{}: stopping", self.service);
    }
}

/// Logs to stderr, filtered by `RUST_LOG` (default `info`).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// SCHED_FIFO at `priority` for this process (0: leave the normal scheduler). Without the
/// privilege it warns and goes on: a slower chain, not a dead one.
pub fn set_realtime(service: &str, priority: u8) {
    if priority == 0 {
        return;
    }
    let param = libc::sched_param {
        sched_priority: libc::c_int::from(priority),
    };
    // SAFETY: a valid sched_param; pid 0 is this process.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        tracing::info!("{service}: SCHED_FIFO priority {priority}");
    } else {
        tracing::warn!(
            "{service}: could not set SCHED_FIFO priority {priority} ({}); running with the normal scheduler",
            std::io::Error::last_os_error()
        );
    }
}

/// Makes the calling thread a background one: the normal scheduler at nice 10, whatever
/// the process runs at (a thread inherits SCHED_FIFO; Linux keeps policy and nice per
/// thread), so it never holds up the real-time loop it serves.
pub fn run_this_thread_in_background(what: &str) {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: a valid sched_param; pid 0 is this thread; SCHED_OTHER needs no privilege.
    let scheduled = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) } == 0;
    // SAFETY: plain integers; PRIO_PROCESS with 0 is this thread on Linux; raising nice
    // needs no privilege.
    let niced = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, 10) } == 0;
    if !(scheduled && niced) {
        tracing::warn!(
            "{what}: could not move to the background ({}): it competes with the loop",
            std::io::Error::last_os_error()
        );
    }
}

/// Pins the calling thread to `core` (the Actor's tick must not be moved around by the
/// scheduler while the Reasoner saturates the other cores).
pub fn pin_to_core(core: usize) -> Result<(), ServiceError> {
    if core >= crate::config::MAX_CPU_CORES {
        return Err(ServiceError::Setup(format!(
            "CPU core {core}: cores are numbered below {}",
            crate::config::MAX_CPU_CORES
        )));
    }
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it; the call
    // reads it and affects only this thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(core, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(ServiceError::Setup(format!(
                "pinning to CPU core {core}: {}",
                std::io::Error::last_os_error()
            )));
        }
    }
    Ok(())
}
