//! A simulated run recorded through the real bridge into MCAP, checked with the `mcap` crate's
//! reader (every topic, the bridge's own counts, monotonic time), then replayed to a
//! subscriber that must receive the same messages.

mod common;

use common::{Stack, one_at_a_time, zenoh_client};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// "final: sent scene N command N ..." from the bridge's last status line.
fn bridge_counts(status: &str) -> BTreeMap<String, u64> {
    let words: Vec<&str> = status.split_whitespace().collect();
    words
        .windows(2)
        .filter_map(|w| Some((format!("av/testcar/{}", w[0]), w[1].parse().ok()?)))
        .collect()
}

#[test]
fn a_recorded_run_has_every_topic_and_replays_the_same_messages() {
    let _serial = one_at_a_time();
    let mut stack = Stack::new("recording", "");
    stack.start_all(&["perception", "reasoner", "actor", "actuation", "bridge"]);
    let file = stack.path("run.mcap");
    let stop = Arc::new(AtomicBool::new(false));
    let recorder = {
        let stop = Arc::clone(&stop);
        let file = file.clone();
        let port = stack.zenoh_port;
        std::thread::spawn(move || {
            let session = zenoh_client(port);
            recorder::record(&session, "testcar", &file, |_| stop.load(Ordering::SeqCst))
                .expect("recording")
        })
    };
    // Give the recorder's subscription time to reach the bridge before the run starts.
    std::thread::sleep(Duration::from_millis(500));
    stack.start("world");
    // Not every simulated human speaks: one says something over the real V2V path.
    std::thread::sleep(Duration::from_secs(3));
    let said = v2v::instruction::InstructionMessage {
        sender_station_id: 101,
        sequence: 1_000,
        spoken_at_its_ms: v2v::its_now_ms(),
        text: "go ahead, I'll wait".into(),
    }
    .encode()
    .expect("instruction");
    std::net::UdpSocket::bind("127.0.0.1:0")
        .expect("socket")
        .send_to(&said, ("127.0.0.1", stack.v2v_port))
        .expect("send");
    let started = Instant::now();
    while stack.summaries().is_empty() && started.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(stack.summaries().len(), 1, "the episode ended");
    // The bridge stops first, so it publishes nothing the recorder could miss.
    stack.signal("bridge", libc::SIGTERM);
    stack.wait_exit("bridge", Duration::from_secs(5));
    std::thread::sleep(Duration::from_millis(300));
    stop.store(true, Ordering::SeqCst);
    let recorded = recorder.join().expect("recorder thread");
    let sent = bridge_counts(&stack.last_status("bridge").expect("bridge status"));

    // The file, read back with the mcap crate.
    let bytes = std::fs::read(&file).expect("mcap file");
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut last_time = 0;
    let mut payloads = Vec::new();
    for message in mcap::MessageStream::new(&bytes).expect("MCAP") {
        let message = message.expect("message");
        assert!(message.log_time >= last_time, "log times are monotonic");
        last_time = message.log_time;
        assert_eq!(message.channel.message_encoding, "json");
        let schema = message
            .channel
            .schema
            .as_ref()
            .expect("a schema per channel");
        assert_eq!(schema.encoding, "jsonschema");
        let json: serde_json::Value = serde_json::from_slice(&message.data).expect("JSON");
        assert_eq!(json["schema_version"], 1);
        *counts.entry(message.channel.topic.clone()).or_default() += 1;
        payloads.push((message.channel.topic.clone(), message.data.to_vec()));
    }
    for topic in [
        "scene",
        "command",
        "actuation",
        "actuation_heartbeat",
        "verdict",
        "instruction",
    ] {
        let key = format!("av/testcar/{topic}");
        assert!(
            counts.get(&key).copied().unwrap_or(0) > 0,
            "{key} recorded: {counts:?}"
        );
        assert_eq!(
            counts.get(&key),
            sent.get(&key),
            "{key}: recorded vs sent by the bridge"
        );
    }
    assert_eq!(counts, recorded, "the recorder's own counts");

    // Replayed at 20x to a fresh subscriber: the same messages in the same order.
    let mut peer = zenoh::Config::default();
    peer.insert_json5("mode", "\"peer\"").expect("mode");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .expect("port")
        .local_addr()
        .expect("addr")
        .port();
    peer.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .expect("listen");
    peer.insert_json5("scouting/multicast/enabled", "false")
        .expect("scouting");
    let replayer = zenoh::open(peer).wait().expect("replay session");
    let watcher = zenoh_client(port);
    let subscriber = watcher
        .declare_subscriber("av/testcar/*")
        .wait()
        .expect("subscriber");
    std::thread::sleep(Duration::from_millis(500));
    let sent_back = recorder::replay(&replayer, &file, 20.0, || false).expect("replay");
    assert_eq!(sent_back as usize, payloads.len());
    let mut received = Vec::new();
    while received.len() < payloads.len() {
        match subscriber.recv_timeout(Duration::from_secs(2)) {
            Ok(Some(sample)) => received.push((
                sample.key_expr().as_str().to_string(),
                sample.payload().to_bytes().to_vec(),
            )),
            _ => break,
        }
    }
    assert_eq!(
        received.len(),
        payloads.len(),
        "every replayed message arrived"
    );
    assert!(received == payloads, "the same messages in the same order");
    stack.stop_all();
}

#[test]
fn a_run_recorded_straight_from_shared_memory_loses_no_message() {
    let _serial = one_at_a_time();
    let mut stack = Stack::new("recording_local", "");
    stack.start_all(&["perception", "reasoner", "actor", "actuation"]);
    let file = stack.path("local.mcap");
    let stop = Arc::new(AtomicBool::new(false));
    let recorder = {
        let stop = Arc::clone(&stop);
        let file = file.clone();
        let settings = stack.ipc();
        std::thread::spawn(move || {
            let ipc = stack::ipc::Ipc::open("test-recorder", &settings).expect("ipc");
            recorder::record_local(&ipc, "testcar", &file, |_| stop.load(Ordering::SeqCst))
                .expect("recording")
        })
    };
    std::thread::sleep(Duration::from_millis(300));
    stack.start("world");
    let started = Instant::now();
    while stack.summaries().is_empty() && started.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(stack.summaries().len(), 1, "the episode ended");
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::SeqCst);
    let (recorded, corrupt) = recorder.join().expect("recorder thread");
    assert_eq!(corrupt, 0);

    let bytes = std::fs::read(&file).expect("mcap file");
    let mut sequences: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    let mut last_time = 0;
    for message in mcap::MessageStream::new(&bytes).expect("MCAP") {
        let message = message.expect("message");
        assert!(message.log_time >= last_time, "log times are monotonic");
        last_time = message.log_time;
        let json: serde_json::Value = serde_json::from_slice(&message.data).expect("JSON");
        assert_eq!(json["schema_version"], 1);
        let sequence = json["header"]["sequence"].as_u64().expect("sequence");
        sequences
            .entry(message.channel.topic.clone())
            .or_default()
            .push(sequence);
    }
    for topic in [
        "scene",
        "command",
        "actuation",
        "actuation_heartbeat",
        "verdict",
    ] {
        let key = format!("av/testcar/{topic}");
        let seen = sequences.get(&key).cloned().unwrap_or_default();
        // The Reasoner's verdicts come as fast as the CPU lets the model run (a busy machine
        // gives a handful per episode); the 10 Hz topics give one per step.
        let enough = if topic == "verdict" { 2 } else { 10 };
        assert!(seen.len() > enough, "{key}: {} messages", seen.len());
        assert_eq!(recorded.get(&key).copied(), Some(seen.len() as u64));
        // Every message its publisher numbered, from the first one recorded on: none lost.
        for pair in seen.windows(2) {
            assert_eq!(pair[1], pair[0] + 1, "{key}: a gap after {}", pair[0]);
        }
    }
    stack.stop_all();
}
