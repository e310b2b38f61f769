//! The systemd notification protocol, as systemd would see it: a service started with
//! NOTIFY_SOCKET and WATCHDOG_USEC sends READY=1, STATUS=..., keeps pinging WATCHDOG=1 at
//! least twice per watchdog period, and STOPPING=1 on SIGTERM.

mod common;

use common::{Stack, binary, one_at_a_time};
use std::os::unix::net::UnixDatagram;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn a_service_speaks_sd_notify() {
    let _serial = one_at_a_time();
    let stack = Stack::without_actor("sd-notify");
    let socket_path = stack.path("notify.sock");
    let socket = UnixDatagram::bind(&socket_path).expect("notify socket");
    socket
        .set_read_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    let watchdog = Duration::from_millis(800);
    let mut child = Command::new(binary("actuation"))
        .arg("--config")
        .arg(&stack.config_path)
        .env("NOTIFY_SOCKET", &socket_path)
        .env("WATCHDOG_USEC", watchdog.as_micros().to_string())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start");
    let mut messages: Vec<(Instant, String)> = Vec::new();
    let mut buffer = [0u8; 4096];
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(4) {
        if let Ok(n) = socket.recv(&mut buffer) {
            messages.push((
                Instant::now(),
                String::from_utf8_lossy(&buffer[..n]).into_owned(),
            ));
        }
    }
    // SAFETY: signalling our own child.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGTERM);
    }
    let stop_started = Instant::now();
    while stop_started.elapsed() < Duration::from_secs(3) {
        if let Ok(n) = socket.recv(&mut buffer) {
            messages.push((
                Instant::now(),
                String::from_utf8_lossy(&buffer[..n]).into_owned(),
            ));
        }
        if let Ok(Some(_)) = child.try_wait() {
            break;
        }
    }
    let status = child.wait().expect("exit");
    assert!(status.success(), "{status}");
    let has = |text: &str| messages.iter().any(|(_, m)| m.lines().any(|l| l == text));
    assert!(has("READY=1"), "{messages:?}");
    assert!(
        messages.iter().any(|(_, m)| m.starts_with("STATUS=")),
        "{messages:?}"
    );
    assert!(has("STOPPING=1"), "{messages:?}");
    let pings: Vec<Instant> = messages
        .iter()
        .filter(|(_, m)| m.lines().any(|l| l == "WATCHDOG=1"))
        .map(|(at, _)| *at)
        .collect();
    assert!(pings.len() >= 4, "{} watchdog pings in 4 s", pings.len());
    let longest_gap = pings.windows(2).map(|w| w[1] - w[0]).max().expect("pings");
    assert!(
        longest_gap < watchdog,
        "a watchdog gap of {longest_gap:?} would have let systemd kill it"
    );
}
