//! A real stack for the tests: the `ar-*` binaries as separate processes under a private
//! iceoryx2 prefix, UDP and zenoh on loopback ports picked free, a memory trained once per
//! test binary by the Reasoner (deployment mode: its decisions from the evidence).

#![allow(dead_code)]

use memory_index::MemoryStore;
use std::collections::HashMap;
use std::io::BufRead;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

/// The stack tests share two cores: one at a time.
pub fn one_at_a_time() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// The binary of `service` (`perception`, `actor`, ...).
pub fn binary(service: &str) -> PathBuf {
    stack_tests::binary(&format!("ar-{service}"))
}

fn free_udp_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    s.local_addr().expect("addr").port()
}

fn free_tcp_port() -> u16 {
    let s = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    s.local_addr().expect("addr").port()
}

/// The default models must be installed (never skipped).
pub fn require_models() {
    let dir = model_fetch::default_cache_dir();
    for file in model_fetch::default_files() {
        let state = model_fetch::check(&dir, &file).expect("cache readable");
        assert_eq!(
            state,
            model_fetch::FileState::Present,
            "{} in {} is {state:?}: run `cargo run --release -- models fetch` first",
            file.name,
            dir.display()
        );
    }
}

/// The memory a deployed vehicle starts with: the shipped one (trained by the Reasoner in
/// simulation), imported into the model cache once.
pub fn memory() -> PathBuf {
    static MEMORY: OnceLock<PathBuf> = OnceLock::new();
    MEMORY
        .get_or_init(|| {
            require_models();
            let path = evaluation::shipped_memory::ensure_shipped_memory().expect("shipped memory");
            assert!(
                MemoryStore::open_read_only(&path)
                    .and_then(|s| s.count())
                    .expect("shipped memory")
                    > 0,
                "the shipped memory is empty"
            );
            path
        })
        .clone()
}

/// A zenoh client session to a peer on loopback `port` (a remote monitor of the bridge).
pub fn zenoh_client(port: u16) -> zenoh::Session {
    use zenoh::Wait;
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"client\"").expect("mode");
    config
        .insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .expect("connect");
    config
        .insert_json5("scouting/multicast/enabled", "false")
        .expect("scouting");
    zenoh::open(config).wait().expect("zenoh session")
}

pub struct Stack {
    pub dir: PathBuf,
    pub config_path: PathBuf,
    pub prefix: String,
    pub v2v_port: u16,
    /// The ego's own state (`perception.ego_listen`).
    pub ego_port: u16,
    pub zenoh_port: u16,
    children: HashMap<String, Child>,
}

impl Stack {
    /// A stack configuration in a fresh directory, with the trained memory; `extra` is
    /// appended to the TOML.
    pub fn new(test: &str, extra: &str) -> Self {
        Self::with_memory(test, extra, &memory())
    }

    /// A stack whose Actor is not started (no memory is trained for it).
    pub fn without_actor(test: &str) -> Self {
        Self::without_actor_with(test, "")
    }

    pub fn without_actor_with(test: &str, extra: &str) -> Self {
        Self::with_memory(test, extra, std::path::Path::new("no-memory.sqlite"))
    }

    fn with_memory(test: &str, extra: &str, memory: &std::path::Path) -> Self {
        static COUNTER: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let prefix = format!("art{}x{n}_", std::process::id());
        let dir = std::env::temp_dir().join(format!("ar-stack-{test}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("test dir");
        let v2v_port = free_udp_port();
        let ego_port = free_udp_port();
        let zenoh_port = free_tcp_port();
        let config = format!(
            r#"[ipc]
prefix = "{prefix}"
# A private iceoryx2 directory, as the deployed units have (not the shared /tmp/iceoryx2).
root_dir = "{root_dir}"
vehicle = "testcar"

[perception]
listen = "127.0.0.1:{v2v_port}"
ego_listen = "127.0.0.1:{ego_port}"

[perception.limits]
# The world runs at twice real time: each vehicle's CAMs come at 20 a second.
max_cams_per_station_per_s = 40.0

[reasoner]
weights = "f32"

[actor]
memory = "{memory}"
empty_layer = "nearest"
# As deployed (deploy/config/stack.toml).
guard = true
verdict_timeout_ms = 1000

[world]
v2v_target = "127.0.0.1:{v2v_port}"
ego_target = "127.0.0.1:{ego_port}"
summary = "{summary}"
speed = 2.0
start_timeout_s = 90.0
# The process tests send what an OBU forwards; the bare framing has tests of its own.
gn_btp_headers = true

[bridge]
listen = ["tcp/127.0.0.1:{zenoh_port}"]
{extra}"#,
            memory = memory.display(),
            root_dir = dir.join("iceoryx2").display(),
            summary = dir.join("summary.jsonl").display(),
        );
        let config_path = dir.join("stack.toml");
        std::fs::write(&config_path, config).expect("config");
        Self {
            dir,
            config_path,
            prefix,
            v2v_port,
            ego_port,
            zenoh_port,
            children: HashMap::new(),
        }
    }

    /// Adds `line` (a `key = value`) to `[section]` of the configuration, before any start.
    pub fn configure(&self, section: &str, line: &str) {
        let text = std::fs::read_to_string(&self.config_path).expect("config");
        let header = format!("[{section}]\n");
        assert!(text.contains(&header), "no [{section}] in the test config");
        std::fs::write(
            &self.config_path,
            text.replacen(&header, &format!("{header}{line}\n"), 1),
        )
        .expect("config");
    }

    pub fn ipc(&self) -> stack::ipc::IpcSettings {
        stack::ipc::IpcSettings {
            prefix: self.prefix.clone(),
            vehicle: "testcar".into(),
            root_dir: Some(self.dir.join("iceoryx2")),
        }
    }

    pub fn out_path(&self, service: &str) -> PathBuf {
        self.dir.join(format!("{service}.out"))
    }

    pub fn start(&mut self, service: &str) {
        let out = std::fs::File::create(self.out_path(service)).expect("stdout file");
        let err = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.dir.join(format!("{service}.err")))
            .expect("stderr file");
        let child = Command::new(binary(service))
            .arg("--config")
            .arg(&self.config_path)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {service}: {e}"));
        self.children.insert(service.to_string(), child);
    }

    /// Waits for the service's first status line (it prints one when ready).
    pub fn wait_ready(&mut self, service: &str, timeout: Duration) {
        let started = Instant::now();
        loop {
            if self.last_status(service).is_some() {
                return;
            }
            if let Some(child) = self.children.get_mut(service)
                && let Ok(Some(status)) = child.try_wait()
            {
                panic!("{service} exited with {status}:\n{}", self.log(service));
            }
            assert!(
                started.elapsed() < timeout,
                "{service} not ready after {timeout:?}:\n{}",
                self.log(service)
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    pub fn start_all(&mut self, services: &[&str]) {
        for s in services {
            self.start(s);
        }
        for s in services {
            self.wait_ready(s, Duration::from_secs(120));
        }
    }

    pub fn last_status(&self, service: &str) -> Option<String> {
        let file = std::fs::File::open(self.out_path(service)).ok()?;
        std::io::BufReader::new(file)
            .lines()
            .map_while(Result::ok)
            .filter(|l| l.starts_with("status "))
            .last()
    }

    pub fn log(&self, service: &str) -> String {
        let err =
            std::fs::read_to_string(self.dir.join(format!("{service}.err"))).unwrap_or_default();
        let tail: Vec<&str> = err.lines().rev().take(20).collect();
        tail.into_iter().rev().collect::<Vec<_>>().join("\n")
    }

    pub fn signal(&mut self, service: &str, signal: i32) {
        let child = self.children.get(service).expect("running");
        // SAFETY: sending a signal to our own child process.
        unsafe {
            libc::kill(child.id() as i32, signal);
        }
    }

    /// SIGKILL, as a crash would: no clean-up of its shared memory.
    pub fn kill(&mut self, service: &str) {
        self.signal(service, libc::SIGKILL);
        if let Some(mut child) = self.children.remove(service) {
            let _ = child.wait();
        }
    }

    /// Waits for a service to exit by itself; its exit status.
    pub fn wait_exit(&mut self, service: &str, timeout: Duration) -> std::process::ExitStatus {
        let started = Instant::now();
        loop {
            let child = self.children.get_mut(service).expect("running");
            if let Ok(Some(status)) = child.try_wait() {
                self.children.remove(service);
                return status;
            }
            assert!(
                started.elapsed() < timeout,
                "{service} still running after {timeout:?}:\n{}",
                self.log(service)
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// SIGTERM to every service; each must exit cleanly within 5 s.
    pub fn stop_all(&mut self) -> Vec<(String, std::process::ExitStatus)> {
        let names: Vec<String> = self.children.keys().cloned().collect();
        for name in &names {
            self.signal(name, libc::SIGTERM);
        }
        names
            .iter()
            .map(|n| (n.clone(), self.wait_exit(n, Duration::from_secs(5))))
            .collect()
    }

    pub fn summaries(&self) -> Vec<serde_json::Value> {
        std::fs::read_to_string(self.dir.join("summary.jsonl"))
            .unwrap_or_default()
            .lines()
            .map(|l| serde_json::from_str(l).expect("summary line"))
            .collect()
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

/// Removes the iceoryx2 files of `prefix` (every process of it is gone): a killed process
/// leaves its resources behind, and iceoryx2 keeps a management file per prefix.
fn remove_ipc_files(prefix: &str) {
    fn walk(dir: &std::path::Path, prefix: &str) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                walk(&path, prefix);
                // A node's own directory, once empty, goes too (never the shared ones).
                if dir.ends_with("nodes") {
                    let _ = std::fs::remove_dir(&path);
                }
            } else if entry.file_name().to_string_lossy().starts_with(prefix) {
                let _ = std::fs::remove_file(&path);
            }
        }
    }
    walk(std::path::Path::new("/dev/shm"), prefix);
    walk(std::path::Path::new("/tmp/iceoryx2"), prefix);
}

impl Drop for Stack {
    fn drop(&mut self) {
        for (_, mut child) in self.children.drain() {
            let _ = child.kill();
            let _ = child.wait();
        }
        remove_ipc_files(&self.prefix);
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// A test's own iceoryx2 subscriber on the stack's outputs (real shared memory).
pub struct Probe {
    _ipc: stack::ipc::Ipc,
    commands: stack::ipc::Inbox<ipc_schema::ActorCommand>,
    verdicts: stack::ipc::Inbox<ipc_schema::ReasonerVerdict>,
    actuation: stack::ipc::Inbox<ipc_schema::ActuationState>,
    pub seen_commands: Vec<(Instant, ipc_schema::ActorCommand)>,
    pub seen_verdicts: Vec<(Instant, ipc_schema::ReasonerVerdict)>,
    pub seen_actuation: Vec<(Instant, ipc_schema::ActuationState)>,
}

impl Probe {
    pub fn new(stack: &Stack) -> Self {
        let ipc = stack::ipc::Ipc::open("test-probe", &stack.ipc()).expect("probe node");
        Self {
            commands: ipc.subscriber().expect("commands"),
            verdicts: ipc.subscriber().expect("verdicts"),
            actuation: ipc.subscriber().expect("actuation"),
            _ipc: ipc,
            seen_commands: Vec::new(),
            seen_verdicts: Vec::new(),
            seen_actuation: Vec::new(),
        }
    }

    /// Reads what arrived, for about `period`.
    pub fn pump(&mut self, period: Duration) {
        let _ = self.actuation.wait(period);
        let now = Instant::now();
        let (c, v, a) = (
            &mut self.seen_commands,
            &mut self.seen_verdicts,
            &mut self.seen_actuation,
        );
        self.commands.drain(|m| c.push((now, m))).expect("commands");
        self.verdicts.drain(|m| v.push((now, m))).expect("verdicts");
        self.actuation
            .drain(|m| a.push((now, m)))
            .expect("actuation");
    }

    /// Commands seen after `t`.
    pub fn commands_after(&self, t: Instant) -> usize {
        self.seen_commands.iter().filter(|(at, _)| *at > t).count()
    }

    /// Pumps until `done` holds or `timeout` passes.
    pub fn pump_until(&mut self, timeout: Duration, mut done: impl FnMut(&Probe) -> bool) -> bool {
        let started = Instant::now();
        while started.elapsed() < timeout {
            self.pump(Duration::from_millis(20));
            if done(self) {
                return true;
            }
        }
        false
    }
}
