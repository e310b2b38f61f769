//! A flood of instructions over V2V, 10 000 a second from several stations (the real humans'
//! among them), with perception's rate limits opened so that all of it reaches the Actor: its
//! tick must stay inside its period (the embedder runs on the reader thread, never on the
//! tick). Real processes, real UDP on loopback, real iceoryx2, the real models.

mod common;

use common::{Probe, Stack, one_at_a_time};
use std::collections::HashSet;
use std::time::{Duration, Instant};
use v2v::instruction::InstructionMessage;

const FLOOD_PER_S: u64 = 10_000;
const FLOOD_FOR: Duration = Duration::from_secs(8);
/// Invented stations besides the real humans.
const INVENTED_STATIONS: u32 = 7;

/// The stations of the humans in the scenes the stack publishes.
fn humans_seen(stack: &Stack, within: Duration) -> HashSet<u32> {
    let ipc = stack::ipc::Ipc::open("test-flood-scenes", &stack.ipc()).expect("node");
    let scenes = ipc.subscriber::<ipc_schema::SceneFrame>().expect("scenes");
    let mut seen = HashSet::new();
    let started = Instant::now();
    while seen.is_empty() && started.elapsed() < within {
        let _ = scenes.wait(Duration::from_millis(50));
        scenes
            .drain(|s| {
                if let Ok(others) = s.others() {
                    seen.extend(others.iter().map(|o| o.vehicle_id));
                }
            })
            .expect("drain");
    }
    seen
}

/// `(p99 ms, period ms)` from the Actor's status line.
fn tick_p99(status: &str) -> Option<(f64, f64)> {
    let number_after = |label: &str| -> Option<f64> {
        let rest = &status[status.find(label)? + label.len()..];
        rest.split_whitespace().next()?.parse().ok()
    };
    Some((number_after("tick p99 ")?, number_after("(period ")?))
}

#[test]
fn ten_thousand_instructions_a_second_keep_the_actor_inside_its_period() {
    let _serial = one_at_a_time();
    let mut stack = Stack::new("flood", "");
    for key in [
        "max_datagrams_per_s",
        "max_instructions_per_station_per_s",
        "max_instructions_per_s",
    ] {
        stack.configure("perception.limits", &format!("{key} = 1e6"));
    }
    stack.configure("world", "episodes = 20");
    stack.start_all(&["perception", "actor", "actuation"]);
    let mut probe = Probe::new(&stack);
    stack.start("world");
    let humans = humans_seen(&stack, Duration::from_secs(60));
    assert!(!humans.is_empty(), "no human in the scenes");
    let stations: Vec<u32> = humans
        .iter()
        .copied()
        .chain((0..INVENTED_STATIONS).map(|n| 7_000 + n))
        .collect();

    let socket = std::net::UdpSocket::bind("127.0.0.1:0").expect("socket");
    let target = format!("127.0.0.1:{}", stack.v2v_port);
    let started = Instant::now();
    let mut sent = 0u64;
    let mut tick = 0u64;
    while started.elapsed() < FLOOD_FOR {
        // What the schedule says is due by now: a late round catches up.
        let due = (started.elapsed().as_secs_f64() * FLOOD_PER_S as f64) as u64;
        while sent < due {
            let station = stations[(sent % stations.len() as u64) as usize];
            let message = InstructionMessage {
                sender_station_id: station,
                sequence: (sent / stations.len() as u64) as u32 + 1,
                spoken_at_its_ms: v2v::its_now_ms(),
                // New words every time: each one would need reading.
                text: format!("after you, number {sent}"),
            }
            .encode()
            .expect("encode");
            socket
                .send_to(&message, &target)
                .expect("send over loopback");
            sent += 1;
        }
        tick += 1;
        let next = started + Duration::from_millis(10 * tick);
        probe.pump(next.saturating_duration_since(Instant::now()));
    }
    let flood_s = started.elapsed().as_secs_f64();
    let commands = probe.commands_after(started);
    // The status of the last full second of the flood.
    std::thread::sleep(Duration::from_millis(1_100));
    let actor = stack.last_status("actor").unwrap_or_default();
    let perception = stack.last_status("perception").unwrap_or_default();
    stack.stop_all();

    eprintln!(
        "sent {sent} instructions in {flood_s:.1} s ({:.0}/s); {commands} commands\nperception: {perception}\nactor: {actor}",
        sent as f64 / flood_s
    );
    assert!(
        sent as f64 >= 0.9 * FLOOD_PER_S as f64 * flood_s,
        "the flood itself fell short"
    );
    let passed: u64 = perception
        .split(", ")
        .find_map(|part| part.strip_suffix(" instructions")?.parse().ok())
        .unwrap_or(0);
    assert!(
        passed as f64 >= 0.5 * sent as f64,
        "only {passed} of {sent} instructions reached the Actor's topic: {perception}"
    );
    let (p99_ms, period_ms) = tick_p99(&actor).expect("tick timing in the Actor's status");
    assert!(
        p99_ms < period_ms,
        "tick p99 {p99_ms} ms over the {period_ms} ms period: {actor}"
    );
    assert!(
        actor.contains("superseded before read") && !actor.contains("(0 superseded"),
        "the flood did not reach the reader: {actor}"
    );
    assert!(
        // Between episodes there are no scenes: a third of the ticks is plenty.
        commands as f64 >= 0.3 * 100.0 * flood_s,
        "{commands} commands in {flood_s:.1} s: the Actor fell behind"
    );
}
