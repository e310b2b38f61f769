//! A monitor on a real zenoh session over loopback: it sees a vehicle that starts after it,
//! goes quiet when the vehicle disappears, and sees it again when it comes back on the
//! same endpoint.

use ipc_schema::mirror::{BridgeHealthJson, JSON_SCHEMA_VERSION};
use monitor::{VehicleSubscription, subscription_config};
use std::time::{Duration, Instant};
use zenoh::Wait;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .expect("port")
        .local_addr()
        .expect("addr")
        .port()
}

/// A stand-in for `ar-bridge`'s zenoh side: a peer listening on loopback.
fn vehicle(port: u16) -> zenoh::Session {
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"").expect("mode");
    config
        .insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .expect("listen");
    config
        .insert_json5("scouting/multicast/enabled", "false")
        .expect("scouting");
    zenoh::open(config).wait().expect("vehicle session")
}

fn heartbeat(uptime_s: f64) -> Vec<u8> {
    serde_json::to_vec(&BridgeHealthJson {
        schema_version: JSON_SCHEMA_VERSION,
        monotonic_ns: ipc_schema::monotonic_ns(),
        uptime_s,
        topics: vec![],
        remote_instructions_accepted: 0,
        remote_instructions_refused: 0,
        actuation_lost: false,
    })
    .expect("JSON")
}

/// Publishes heartbeats until the observer has one with this uptime, or `limit` passes.
fn until_seen(
    observer: &mut VehicleSubscription,
    session: &zenoh::Session,
    uptime_s: f64,
    limit: Duration,
) -> bool {
    let started = Instant::now();
    while started.elapsed() < limit {
        session
            .put("av/testcar/health", heartbeat(uptime_s))
            .wait()
            .expect("put");
        observer.pump(Duration::from_millis(100)).expect("pump");
        if observer
            .view
            .health
            .as_ref()
            .is_some_and(|h| h.message.uptime_s == uptime_s)
        {
            return true;
        }
    }
    false
}

#[test]
fn the_monitor_follows_a_vehicle_that_starts_late_disappears_and_comes_back() {
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    // The monitor first: nothing listens on the port yet.
    let mut observer = VehicleSubscription::open(
        subscription_config(Some(&endpoint), None).expect("config"),
        "testcar",
    )
    .expect("the monitor starts without a vehicle");
    assert_eq!(observer.pump(Duration::from_millis(300)).expect("pump"), 0);
    assert!(observer.view.silent_for(Instant::now()).is_none());

    let first = vehicle(port);
    assert!(
        until_seen(&mut observer, &first, 1.0, Duration::from_secs(20)),
        "the monitor connected to a vehicle that started after it"
    );
    first.close().wait().expect("close");
    drop(first);
    std::thread::sleep(Duration::from_millis(1_200));
    observer.pump(Duration::from_millis(100)).expect("pump");
    let silence = observer.view.silent_for(Instant::now()).expect("had data");
    assert!(silence >= Duration::from_secs(1), "{silence:?}");
    assert_eq!(
        observer.view.health.as_ref().map(|h| h.message.uptime_s),
        Some(1.0),
        "the last known state is kept"
    );

    let second = vehicle(port);
    assert!(
        until_seen(&mut observer, &second, 2.0, Duration::from_secs(20)),
        "the monitor reconnected to the vehicle that came back"
    );
    assert_eq!(observer.view.refused, 0);
}
