//! The deployed stack end to end: separate processes, real iceoryx2 shared memory, real UDP
//! and zenoh on loopback, the real models and a memory the Reasoner trained.

mod common;

use common::{Probe, Stack, one_at_a_time};
use ipc_schema::ActuationStatus;
use std::time::{Duration, Instant};
use zenoh::Wait;

const SERVICES: [&str; 5] = ["perception", "reasoner", "actor", "actuation", "bridge"];

fn outcome(summary: &serde_json::Value) -> (String, bool) {
    let m = &summary["record"]["metrics"];
    (
        m["outcome"].as_str().unwrap_or("?").to_string(),
        !m["collision"].is_null(),
    )
}

#[test]
fn an_intersection_episode_through_the_whole_stack() {
    let _serial = one_at_a_time();
    let mut stack = Stack::new("episode", "");
    stack.start_all(&SERVICES);
    // A remote monitor on loopback, through the bridge.
    let session = common::zenoh_client(stack.zenoh_port);
    let remote = session
        .declare_subscriber("av/testcar/command")
        .wait()
        .expect("zenoh subscriber");
    let mut probe = Probe::new(&stack);
    stack.start("world");
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(120) {
        probe.pump(Duration::from_millis(20));
        if stack.summaries().len() == 1 {
            break;
        }
    }
    let status = stack.wait_exit("world", Duration::from_secs(10));
    assert!(status.success(), "world: {status}\n{}", stack.log("world"));
    let summaries = stack.summaries();
    assert_eq!(summaries.len(), 1, "one episode summary");
    let (result, collided) = outcome(&summaries[0]);
    assert!(!collided, "the AV collided: {}", summaries[0]);
    assert_eq!(result, "success", "{}", summaries[0]);
    assert_eq!(
        summaries[0]["steps_without_actuation"].as_u64(),
        Some(0),
        "actuation answered every step"
    );

    // What the processes produced, seen on shared memory.
    assert!(
        probe.seen_commands.len() > 100,
        "{} commands",
        probe.seen_commands.len()
    );
    assert!(
        probe
            .seen_commands
            .iter()
            .any(|(_, c)| c.memory_record_id != ipc_schema::NO_MEMORY_RECORD),
        "some command came from a memory record"
    );
    let hops_complete = probe.seen_commands.iter().all(|(_, c)| {
        let t = &c.header.trace;
        matches!(
            (
                t.at(ipc_schema::HopStage::ScenePublished),
                t.at(ipc_schema::HopStage::ActorReceived),
                t.at(ipc_schema::HopStage::CommandPublished)
            ),
            (Some(a), Some(b), Some(c)) if a <= b && b <= c
        )
    });
    assert!(hops_complete, "every command carries its hops in order");
    assert!(!probe.seen_verdicts.is_empty(), "the Reasoner answered");
    let shown: Vec<String> = probe
        .seen_actuation
        .iter()
        .filter_map(|(_, a)| a.ehmi.as_str().ok().map(str::to_string))
        .filter(|t| !t.is_empty())
        .collect();
    assert!(!shown.is_empty(), "actuation showed eHMI messages");
    let world_saw: Vec<String> = summaries[0]["ehmi_messages"]
        .as_array()
        .expect("ehmi list")
        .iter()
        .filter_map(|v| v.as_str().map(str::to_string))
        .collect();
    assert!(
        world_saw.iter().all(|m| shown.contains(m)),
        "the world saw {world_saw:?}, actuation showed {shown:?}"
    );

    // And through zenoh, as JSON with a schema version.
    let mut remote_commands = 0;
    while let Ok(Some(sample)) = remote.try_recv() {
        let json: serde_json::Value =
            serde_json::from_slice(&sample.payload().to_bytes()).expect("JSON command");
        assert_eq!(json["schema_version"], 1);
        remote_commands += 1;
    }
    assert!(
        remote_commands > 10,
        "{remote_commands} commands over zenoh"
    );

    for (name, status) in stack.stop_all() {
        assert!(status.success(), "{name} did not stop cleanly: {status}");
    }
}

#[test]
fn the_actor_goes_on_when_the_reasoner_dies_and_the_reasoner_rejoins() {
    let _serial = one_at_a_time();
    let mut stack = Stack::new("reasoner-dies", "");
    stack.start_all(&SERVICES[..4]);
    let mut probe = Probe::new(&stack);
    stack.start("world");
    assert!(
        probe.pump_until(Duration::from_secs(60), |p| !p.seen_verdicts.is_empty()),
        "no verdict: {}",
        stack.log("reasoner")
    );
    stack.kill("reasoner");
    let killed = Instant::now();
    while stack.summaries().is_empty() && killed.elapsed() < Duration::from_secs(60) {
        probe.pump(Duration::from_millis(20));
    }
    let summaries = stack.summaries();
    assert_eq!(summaries.len(), 1);
    let (_, collided) = outcome(&summaries[0]);
    assert!(
        !collided,
        "collision after the Reasoner died: {}",
        summaries[0]
    );
    let after = probe.commands_after(killed);
    assert!(
        after > 20,
        "the Actor kept commanding: {after} commands after the kill"
    );
    let status = stack.last_status("actor").unwrap_or_default();
    assert!(status.contains("REASONER LOST"), "actor status: {status}");

    // A restarted Reasoner rejoins the topics its killed predecessor left behind.
    stack.wait_exit("world", Duration::from_secs(10));
    let verdicts_before = probe.seen_verdicts.len();
    stack.start("reasoner");
    stack.wait_ready("reasoner", Duration::from_secs(120));
    stack.start("world");
    assert!(
        probe.pump_until(Duration::from_secs(60), |p| p.seen_verdicts.len()
            > verdicts_before),
        "the restarted Reasoner published nothing: {}",
        stack.log("reasoner")
    );
    stack.stop_all();
}

#[test]
fn actuation_brakes_to_a_stop_when_the_actor_dies() {
    let _serial = one_at_a_time();
    let mut stack = Stack::new("actor-dies", "");
    stack.start_all(&["perception", "actor", "actuation"]);
    let mut probe = Probe::new(&stack);
    stack.start("world");
    assert!(
        probe.pump_until(Duration::from_secs(60), |p| p
            .seen_actuation
            .iter()
            .any(|(_, a)| a.status() == Ok(ActuationStatus::Nominal))),
        "actuation never followed a command"
    );
    // Killed while the throttle is open: the fail-safe must close it, not wait for it.
    assert!(
        probe.pump_until(Duration::from_secs(30), |p| p
            .seen_actuation
            .last()
            .is_some_and(
                |(_, a)| a.status() == Ok(ActuationStatus::Nominal) && a.throttle_fraction > 0.0
            )),
        "the car never accelerated"
    );
    stack.kill("actor");
    let killed = Instant::now();
    assert!(
        probe.pump_until(Duration::from_secs(10), |p| p.seen_actuation.iter().any(
            |(at, a)| *at > killed && a.status() == Ok(ActuationStatus::StaleCommandBraking)
        )),
        "no fail-safe braking"
    );
    let braking_at = probe
        .seen_actuation
        .iter()
        .find(|(at, a)| *at > killed && a.status() == Ok(ActuationStatus::StaleCommandBraking))
        .map(|(at, _)| *at)
        .expect("braking seen");
    // Deadline 300 ms, plus one 10 ms output period and scheduling slack.
    let reaction = braking_at - killed;
    assert!(
        reaction <= Duration::from_millis(300 + 200),
        "braking began {reaction:?} after the Actor died"
    );
    let braking: Vec<f64> = probe
        .seen_actuation
        .iter()
        .filter(|(at, a)| *at >= braking_at && a.status() != Ok(ActuationStatus::Nominal))
        .map(|(_, a)| a.applied_acceleration_mps2)
        .collect();
    assert!(
        braking.iter().all(|a| *a <= 1e-9),
        "no throttle while braking"
    );
    // The restarted Actor takes over again.
    stack.start("actor");
    stack.wait_ready("actor", Duration::from_secs(60));
    let restarted = Instant::now();
    assert!(
        probe.pump_until(Duration::from_secs(20), |p| p
            .seen_commands
            .iter()
            .any(|(at, _)| *at > restarted)),
        "the restarted Actor did not command"
    );
    stack.stop_all();
}
