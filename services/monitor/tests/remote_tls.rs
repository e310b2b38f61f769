//! The remote set-up as `actor-reasoner credentials router` writes it from the shipped
//! templates (deploy/zenoh): router.json5 (TLS, logins, access control per vehicle),
//! bridge-to-router-<vehicle>.json5 on each vehicle, monitor-remote.json5 and
//! operator-remote.json5. Real zenoh sessions over TLS on loopback, with certificates made for
//! the test: the monitor sees the vehicle, cannot instruct it, an operator can, another
//! vehicle can neither hear its instructions nor speak for it, and a wrong password cannot
//! log in.

use ipc_schema::mirror::{BridgeHealthJson, JSON_SCHEMA_VERSION};
use monitor::{VehicleSubscription, subscription_config};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use zenoh::Wait;

fn shipped(name: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy/zenoh")
        .join(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A CA and a router certificate for 127.0.0.1, as PEM files in `dir`.
fn certificates(dir: &Path) {
    let ca_key = rcgen::KeyPair::generate().expect("CA key");
    let mut ca_params = rcgen::CertificateParams::new(Vec::<String>::new()).expect("CA params");
    ca_params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    ca_params
        .distinguished_name
        .push(rcgen::DnType::CommonName, "actor-reasoner test CA");
    let ca = rcgen::CertifiedIssuer::self_signed(ca_params, ca_key).expect("CA");
    let router_key = rcgen::KeyPair::generate().expect("router key");
    let router = rcgen::CertificateParams::new(vec!["127.0.0.1".to_string()])
        .expect("router params")
        .signed_by(&router_key, &ca)
        .expect("router certificate");
    std::fs::write(dir.join("ca-cert.pem"), ca.pem()).expect("write");
    std::fs::write(dir.join("router-cert.pem"), router.pem()).expect("write");
    std::fs::write(dir.join("router-key.pem"), router_key.serialize_pem()).expect("write");
}

/// A shipped file with its paths pointed into `dir`, written to `dir/templates`.
fn adapted(dir: &Path, name: &str) -> PathBuf {
    let mut text =
        shipped(name).replace("/etc/actor-reasoner/zenoh/", &format!("{}/", dir.display()));
    text = text.replace(
        "\"ca-cert.pem\"",
        &format!("\"{}/ca-cert.pem\"", dir.display()),
    );
    let path = dir.join("templates").join(name);
    std::fs::write(&path, text).expect("write");
    path
}

fn set(config: &mut zenoh::Config, key: &str, value: &str) {
    config
        .insert_json5(key, value)
        .unwrap_or_else(|e| panic!("{key}: {e}"));
}

/// A session from a file, connecting to the router; with `fail_fast` it gives up in 3 s
/// instead of retrying for ever.
fn session(
    file: &Path,
    endpoint: &str,
    user: &str,
    password: &str,
    fail_fast: bool,
) -> zenoh::Result<zenoh::Session> {
    let mut config = zenoh::Config::from_file(file)?;
    set(
        &mut config,
        "connect/endpoints",
        &format!("[\"{endpoint}\"]"),
    );
    set(
        &mut config,
        "transport/auth/usrpwd",
        &format!("{{ user: \"{user}\", password: \"{password}\" }}"),
    );
    if fail_fast {
        set(&mut config, "connect/timeout_ms", "3000");
        set(&mut config, "connect/exit_on_failure", "true");
    }
    zenoh::open(config).wait()
}

fn heartbeat() -> Vec<u8> {
    serde_json::to_vec(&BridgeHealthJson {
        schema_version: JSON_SCHEMA_VERSION,
        monotonic_ns: ipc_schema::monotonic_ns(),
        uptime_s: 1.0,
        topics: vec![],
        remote_instructions_accepted: 0,
        remote_instructions_refused: 0,
        actuation_lost: false,
    })
    .expect("JSON")
}

#[test]
fn through_the_tls_router_monitors_only_watch_and_operators_may_instruct() {
    let dir = std::env::temp_dir().join(format!("ar-tls-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    certificates(&dir);
    std::fs::create_dir_all(dir.join("templates")).expect("templates");
    for name in [
        "router.json5",
        "bridge-to-router.json5",
        "monitor-remote.json5",
    ] {
        adapted(&dir, name);
    }
    let vehicles = ["testcar".to_string(), "othercar".to_string()];
    monitor::fleet::generate_router(&dir.join("templates"), &vehicles, &dir).expect("credentials");
    let users = monitor::fleet::read_users(&dir.join("users.txt")).expect("users");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .expect("port")
        .local_addr()
        .expect("addr")
        .port();
    let endpoint = format!("tls/127.0.0.1:{port}");

    let router_file = dir.join("router.json5");
    let mut router_config = zenoh::Config::from_file(&router_file).expect("router config");
    set(
        &mut router_config,
        "listen/endpoints",
        &format!("[\"{endpoint}\"]"),
    );
    let _router = zenoh::open(router_config).wait().expect("router starts");

    let vehicle_file = dir.join("bridge-to-router-testcar.json5");
    let vehicle = session(&vehicle_file, &endpoint, "testcar", &users["testcar"], true)
        .expect("the vehicle logs in over TLS");
    let instructions = vehicle
        .declare_subscriber("av/testcar/instruction/remote")
        .wait()
        .expect("subscriber");
    let health = vehicle
        .declare_publisher("av/testcar/health")
        .wait()
        .expect("publisher");

    let monitor_file = dir.join("monitor-remote.json5");
    let mut observer = VehicleSubscription::open(
        subscription_config(Some(&endpoint), Some(&monitor_file)).expect("monitor config"),
        "testcar",
    )
    .expect("the monitor logs in over TLS");
    // The vehicle learns that someone listens (the bridge sends only then), and the
    // monitor receives.
    let started = Instant::now();
    while observer.view.health.is_none() && started.elapsed() < Duration::from_secs(20) {
        if health.matching_status().wait().is_ok_and(|m| m.matching()) {
            health.put(heartbeat()).wait().expect("put");
        }
        observer.pump(Duration::from_millis(100)).expect("pump");
    }
    assert!(
        observer.view.health.is_some(),
        "the monitor received the vehicle's heartbeat"
    );
    assert_eq!(observer.view.refused, 0);

    // The monitor identity tries to instruct the vehicle: the router drops it.
    let monitor = session(&monitor_file, &endpoint, "monitor", &users["monitor"], true)
        .expect("monitor session");
    let operator = session(
        &monitor_file,
        &endpoint,
        "operator",
        &users["operator"],
        true,
    )
    .expect("operator session");
    // Another vehicle of the fleet, listening in on this one's instructions.
    let other = session(
        &dir.join("bridge-to-router-othercar.json5"),
        &endpoint,
        "othercar",
        &users["othercar"],
        true,
    )
    .expect("the other vehicle logs in");
    let eavesdropper = other
        .declare_subscriber("av/testcar/instruction/remote")
        .wait()
        .expect("declaring is local");
    std::thread::sleep(Duration::from_millis(500));
    for _ in 0..5 {
        monitor
            .put(
                "av/testcar/instruction/remote",
                b"from the monitor".to_vec(),
            )
            .wait()
            .expect("the put itself is accepted locally");
    }
    let refused = instructions
        .recv_timeout(Duration::from_millis(1_500))
        .expect("receive");
    assert!(
        refused.is_none(),
        "a monitor's instruction reached the vehicle"
    );
    let started = Instant::now();
    let mut delivered = None;
    while delivered.is_none() && started.elapsed() < Duration::from_secs(10) {
        operator
            .put(
                "av/testcar/instruction/remote",
                b"from the operator".to_vec(),
            )
            .wait()
            .expect("put");
        delivered = instructions
            .recv_timeout(Duration::from_millis(300))
            .expect("receive");
    }
    let delivered = delivered.expect("the operator's instruction reached the vehicle");
    assert_eq!(
        delivered.payload().to_bytes().as_ref(),
        b"from the operator"
    );
    assert!(
        eavesdropper
            .recv_timeout(Duration::from_millis(500))
            .expect("receive")
            .is_none(),
        "another vehicle heard this one's instructions"
    );
    other_vehicle_speaks_only_for_itself(&monitor, &other);

    assert!(
        session(&monitor_file, &endpoint, "monitor", "wrong-password", true).is_err(),
        "a wrong password must not log in"
    );
    let plain = format!("tcp/127.0.0.1:{port}");
    assert!(
        session(&monitor_file, &plain, "monitor", &users["monitor"], true).is_err(),
        "plain TCP must not reach the TLS listener"
    );
}

/// `other` (vehicle othercar) publishes on its own keys, which `monitor` receives, and on
/// testcar's, which the router drops.
fn other_vehicle_speaks_only_for_itself(monitor: &zenoh::Session, other: &zenoh::Session) {
    let own = monitor
        .declare_subscriber("av/othercar/health")
        .wait()
        .expect("subscriber");
    let forged = monitor
        .declare_subscriber("av/testcar/health")
        .wait()
        .expect("subscriber");
    let started = Instant::now();
    let mut heard_own = false;
    let mut heard_forged = false;
    while started.elapsed() < Duration::from_secs(10) && !heard_own {
        other
            .put("av/othercar/health", b"own".to_vec())
            .wait()
            .expect("put");
        other
            .put("av/testcar/health", b"forged".to_vec())
            .wait()
            .expect("the put itself is accepted locally");
        heard_own = own
            .recv_timeout(Duration::from_millis(300))
            .expect("receive")
            .is_some();
        while let Ok(Some(sample)) = forged.try_recv() {
            heard_forged |= sample.payload().to_bytes().as_ref() == b"forged";
        }
    }
    assert!(heard_own, "the other vehicle's own health did not arrive");
    std::thread::sleep(Duration::from_millis(300));
    while let Ok(Some(sample)) = forged.try_recv() {
        heard_forged |= sample.payload().to_bytes().as_ref() == b"forged";
    }
    assert!(!heard_forged, "one vehicle published as another");
}
