//! Hung services (SIGSTOP: alive, holding their shared memory, doing nothing), one at a time,
//! and the stack's reaction within its deadline: a hung actuation noticed by the Actor and the
//! bridge and the vehicle braking on its own; a hung Actor, perception or vehicle bringing a
//! controlled stop that never brakes less than it began; a hung Reasoner or bridge changing
//! nothing for the vehicle. Real processes, real iceoryx2, zenoh on loopback.

mod common;

use common::{Probe, Stack, one_at_a_time};
use ipc_schema::ActuationStatus;
use ipc_schema::mirror::BridgeHealthJson;
use std::sync::mpsc;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Scheduling slack on two shared cores, added to each deadline.
const SLACK: Duration = Duration::from_millis(200);

fn nominal(a: &ipc_schema::ActuationState) -> bool {
    a.status() == Ok(ActuationStatus::Nominal)
}

/// Pumps until actuation has followed fresh commands for `settled` without a break: the car
/// is driving an episode (between episodes, and after a hang, actuation has braked).
fn wait_inside_an_episode(probe: &mut Probe, settled: Duration) {
    let started = Instant::now();
    loop {
        probe.pump(Duration::from_millis(20));
        let since_break = probe
            .seen_actuation
            .iter()
            .rev()
            .take_while(|(_, a)| nominal(a))
            .last()
            .map(|(at, _)| *at);
        let stale_before = probe.seen_actuation.iter().any(|(_, a)| !nominal(a));
        if stale_before && since_break.is_some_and(|t| t.elapsed() >= settled) {
            return;
        }
        assert!(
            started.elapsed() < Duration::from_secs(90),
            "no episode start seen"
        );
    }
}

/// Hangs `service`; actuation must begin its controlled stop within `deadline` and, once
/// braking, never apply throttle nor reduce its braking; then the service goes on.
fn hang_and_expect_a_controlled_stop(
    stack: &mut Stack,
    probe: &mut Probe,
    service: &str,
    deadline: Duration,
) {
    wait_inside_an_episode(probe, Duration::from_millis(300));
    stack.signal(service, libc::SIGSTOP);
    let hung = Instant::now();
    let braking = probe.pump_until(deadline + Duration::from_secs(2), |p| {
        p.seen_actuation
            .iter()
            .any(|(at, a)| *at > hung && !nominal(a))
    });
    let braking_at = probe
        .seen_actuation
        .iter()
        .find(|(at, a)| *at > hung && !nominal(a))
        .map(|(at, _)| *at);
    probe.pump(Duration::from_millis(700));
    stack.signal(service, libc::SIGCONT);
    let resumed = Instant::now();
    assert!(braking, "{service} hung: no controlled stop");
    let reaction = braking_at.expect("braking seen") - hung;
    eprintln!("{service} hung: controlled stop after {reaction:?} (deadline {deadline:?})");
    assert!(
        reaction <= deadline + SLACK,
        "{service} hung: braking began after {reaction:?} (deadline {deadline:?})"
    );
    let applied: Vec<f64> = probe
        .seen_actuation
        .iter()
        .filter(|(at, a)| *at >= braking_at.expect("seen") && *at < resumed && !nominal(a))
        .map(|(_, a)| a.applied_acceleration_mps2)
        .collect();
    assert!(
        applied.iter().all(|a| *a <= 0.0),
        "{service} hung: throttle while braking: {applied:?}"
    );
    assert!(
        applied.windows(2).all(|w| w[1] <= w[0] + 1e-9),
        "{service} hung: braking reduced: {applied:?}"
    );
    assert!(
        probe.pump_until(Duration::from_secs(10), |p| p
            .seen_actuation
            .iter()
            .any(|(at, a)| *at > resumed && nominal(a))),
        "{service} resumed: actuation never followed commands again"
    );
}

#[test]
fn a_hung_actor_perception_or_vehicle_brings_a_controlled_stop_and_a_hung_reasoner_does_not() {
    let _serial = one_at_a_time();
    let mut stack = Stack::new("hung-chain", "");
    stack.configure("world", "episodes = 20");
    stack.start_all(&["perception", "reasoner", "actor", "actuation", "bridge"]);
    let mut probe = Probe::new(&stack);
    stack.start("world");
    wait_inside_an_episode(&mut probe, Duration::from_millis(300));

    // The Reasoner and the bridge are off the control path: hung, the car drives on.
    stack.signal("reasoner", libc::SIGSTOP);
    stack.signal("bridge", libc::SIGSTOP);
    let hung = Instant::now();
    probe.pump_until(Duration::from_secs(1), |_| false);
    stack.signal("reasoner", libc::SIGCONT);
    stack.signal("bridge", libc::SIGCONT);
    let commands = probe.commands_after(hung);
    assert!(
        commands > 20,
        "{commands} commands while the Reasoner and the bridge hung"
    );

    let deadline = Duration::from_millis(300);
    hang_and_expect_a_controlled_stop(&mut stack, &mut probe, "actor", deadline);
    // No scenes: no commands.
    hang_and_expect_a_controlled_stop(&mut stack, &mut probe, "perception", deadline);
    // No CAMs: the ego state ages past actor.max_scene_age_ms (200 ms), then no commands.
    hang_and_expect_a_controlled_stop(
        &mut stack,
        &mut probe,
        "world",
        Duration::from_millis(200) + deadline,
    );
    let status = stack.last_status("actor").unwrap_or_default();
    assert!(
        status.contains("with an old ego state"),
        "actor status: {status}"
    );
    stack.stop_all();
}

#[test]
fn a_hung_actuation_is_noticed_by_the_actor_and_the_bridge_and_the_vehicle_brakes_itself() {
    let _serial = one_at_a_time();
    let mut stack = Stack::new("actuation-hangs", "");
    stack.start_all(&["perception", "actor", "actuation", "bridge"]);
    let session = common::zenoh_client(stack.zenoh_port);
    let (health_tx, health_rx) = mpsc::channel();
    let _health = session
        .declare_subscriber(ar_bridge::health_key("testcar"))
        .callback(move |sample| {
            if let Ok(h) = serde_json::from_slice::<BridgeHealthJson>(&sample.payload().to_bytes())
            {
                let _ = health_tx.send((Instant::now(), h.actuation_lost));
            }
        })
        .wait()
        .expect("health subscriber");
    let mut probe = Probe::new(&stack);
    stack.start("world");
    assert!(
        probe.pump_until(Duration::from_secs(60), |p| p
            .seen_actuation
            .iter()
            .any(|(_, a)| nominal(a))),
        "actuation never followed a command"
    );
    probe.pump(Duration::from_millis(500));
    stack.signal("actuation", libc::SIGSTOP);
    let hung = Instant::now();
    let noticed = probe.pump_until(Duration::from_secs(3), |p| {
        p.seen_commands
            .iter()
            .any(|(at, c)| *at > hung && c.actuation_lost())
    });
    probe.pump(Duration::from_millis(800));
    stack.signal("actuation", libc::SIGCONT);
    let resumed = Instant::now();
    assert!(
        noticed,
        "the Actor never marked its commands actuation_lost"
    );
    let timeout = Duration::from_millis(100);
    let actor_reaction = probe
        .seen_commands
        .iter()
        .find(|(at, c)| *at > hung && c.actuation_lost())
        .map(|(at, _)| *at - hung)
        .expect("seen");
    let bridge_reaction = health_rx
        .try_iter()
        .find(|(at, lost)| *at > hung && *lost)
        .map(|(at, _)| at - hung);
    eprintln!(
        "actuation hung: the Actor noticed after {actor_reaction:?}, the bridge after {bridge_reaction:?}"
    );
    assert!(
        actor_reaction <= timeout + SLACK,
        "the Actor noticed after {actor_reaction:?}"
    );
    assert!(
        bridge_reaction.is_some_and(|r| r <= timeout + SLACK),
        "the bridge reported actuation lost after {bridge_reaction:?}"
    );
    assert!(
        probe.pump_until(Duration::from_secs(5), |p| p.seen_commands.iter().any(
            |(at, c)| *at > resumed + Duration::from_millis(200) && !c.actuation_lost()
        )),
        "actuation resumed: commands still say it is lost"
    );
    let started = Instant::now();
    while stack.summaries().is_empty() && started.elapsed() < Duration::from_secs(60) {
        probe.pump(Duration::from_millis(50));
    }
    let summaries = stack.summaries();
    assert_eq!(summaries.len(), 1, "the episode ended");
    // Hung for about 0.9 s, 50 ms a step (world.speed 2): the vehicle braked itself.
    let ecu_steps = summaries[0]["ecu_braking_steps"].as_u64().unwrap_or(0);
    eprintln!("actuation hung: the vehicle braked itself for {ecu_steps} steps");
    assert!(
        (8..=30).contains(&ecu_steps),
        "{ecu_steps} steps braked by the vehicle itself: {}",
        summaries[0]
    );
    stack.stop_all();
}
