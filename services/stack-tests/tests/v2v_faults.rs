//! Bad V2V traffic against the real `ar-perception` process: malformed, truncated, oversized,
//! stale and replayed datagrams are counted and dropped; the service keeps publishing scenes.

mod common;

use common::{Stack, one_at_a_time};
use stack::config::MapOrigin;
use std::net::UdpSocket;
use std::time::{Duration, Instant};
use v2v::cam::{self, CamReport, STATION_TYPE_PASSENGER_CAR, TurnSignal};
use v2v::geo::LocalFrame;
use v2v::instruction::InstructionMessage;
use v2v::{generation_delta_time, its_now_ms};

/// A CAM of a vehicle on the intersection's north approach, generated at `its_ms`.
fn cam_at(station: u32, its_ms: u64) -> Vec<u8> {
    cam::encode(&report_at(station, its_ms)).expect("encode")
}

fn report_at(station: u32, its_ms: u64) -> CamReport {
    let frame = LocalFrame::new(MapOrigin::default()).expect("origin");
    let (lat, lon) = frame.to_wgs84(-1.75, 40.0);
    CamReport {
        station_id: station,
        station_type: STATION_TYPE_PASSENGER_CAR,
        generation_delta_time_ms: generation_delta_time(its_ms),
        latitude_deg: lat,
        longitude_deg: lon,
        heading_deg: Some(180.0),
        speed_mps: Some(6.0),
        longitudinal_accel_mps2: Some(0.0),
        length_m: 4.0,
        width_m: 2.0,
        turn_signal: Some(TurnSignal::None),
    }
}

/// The numbers of perception's last status line, by name.
fn counters(status: &str) -> std::collections::HashMap<String, u64> {
    let mut out = std::collections::HashMap::new();
    let words: Vec<&str> = status.split([',', '(', ')', ';']).collect();
    for part in words {
        let tokens: Vec<&str> = part.split_whitespace().collect();
        for pair in tokens.windows(2) {
            if let Ok(n) = pair[0].parse::<u64>() {
                out.insert(pair[1].to_string(), n);
            }
            if let Ok(n) = pair[1].parse::<u64>() {
                out.insert(pair[0].to_string(), n);
            }
        }
    }
    out
}

#[test]
fn bad_packets_are_counted_and_dropped_and_perception_goes_on() {
    let _serial = one_at_a_time();
    let mut stack = Stack::without_actor("v2v-faults");
    stack.start_all(&["perception"]);
    let ipc = stack::ipc::Ipc::open("test-scenes", &stack.ipc()).expect("node");
    let scenes = ipc.subscriber::<ipc_schema::SceneFrame>().expect("scenes");
    let socket = UdpSocket::bind("127.0.0.1:0").expect("socket");
    let target = ("127.0.0.1", stack.v2v_port);
    let ego_source = ("127.0.0.1", stack.ego_port);
    let ego = 100;
    // The ego's CAM on the radio: the ego's state has a source of its own, so a forgery.
    let valid = cam_at(ego, its_now_ms());
    socket.send_to(&valid, target).expect("send");

    // Random bytes, and valid CAMs cut short or with bits flipped.
    let mut rng = sim::rng::Rng::seed_from_u64(5);
    let mut garbage = 0;
    for i in 0..300 {
        let bytes: Vec<u8> = if i % 3 == 0 {
            (0..(rng.next_u64() % 200) as usize)
                .map(|_| rng.next_u64() as u8)
                .collect()
        } else if i % 3 == 1 {
            let cut = (rng.next_u64() as usize) % valid.len().max(1);
            valid[..cut.min(valid.len().saturating_sub(2))].to_vec()
        } else {
            let mut b = valid.clone();
            let at = (rng.next_u64() as usize) % b.len();
            b[at] ^= 0x5a;
            // The first bytes are the PDU header: corrupt them so the packet cannot pass.
            b[0] ^= 0xff;
            b
        };
        socket.send_to(&bytes, target).expect("send");
        garbage += 1;
        // UDP is lossy: a burst beyond the socket buffer would be lost, not counted.
        std::thread::sleep(Duration::from_micros(300));
    }
    let oversized = vec![0x02u8; 4_000];
    socket.send_to(&oversized, target).expect("send");
    // Replayed: the very same CAM again; stale: a CAM from 10 s ago.
    socket.send_to(&valid, target).expect("send");
    socket
        .send_to(&cam_at(ego + 1, its_now_ms() - 10_000), target)
        .expect("send");
    // A corrupted instruction and a replayed one.
    let said = InstructionMessage {
        sender_station_id: ego + 1,
        sequence: 1,
        spoken_at_its_ms: its_now_ms(),
        text: "go ahead".into(),
    }
    .encode()
    .expect("encode");
    socket.send_to(&said, target).expect("send");
    socket.send_to(&said, target).expect("send");
    let mut flipped = said.clone();
    flipped[30] ^= 1;
    socket.send_to(&flipped, target).expect("send");

    // Perception still publishes scenes from the ego's own fresh CAMs.
    let started = Instant::now();
    let mut fresh_scenes = 0;
    let mut last_cam: Option<Instant> = None;
    let mut fresh_cams = 0u64;
    while started.elapsed() < Duration::from_secs(3) {
        // At 10 Hz, the highest CAM rate (ETSI EN 302 637-2).
        if last_cam.is_none_or(|t| t.elapsed() >= Duration::from_millis(100)) {
            socket
                .send_to(&cam_at(ego, its_now_ms()), ego_source)
                .expect("send");
            last_cam = Some(Instant::now());
            fresh_cams += 1;
        }
        let _ = scenes.wait(Duration::from_millis(50));
        fresh_scenes += scenes.drain(|_| {}).expect("drain");
    }
    assert!(
        fresh_scenes > 10,
        "{fresh_scenes} scenes after the bad traffic"
    );

    std::thread::sleep(Duration::from_millis(700));
    let status = stack.last_status("perception").expect("status line");
    let c = counters(&status);
    assert_eq!(c.get("oversized"), Some(&1), "{status}");
    assert!(c.get("replayed").copied().unwrap_or(0) >= 2, "{status}");
    assert!(c.get("stale").copied().unwrap_or(0) >= 1, "{status}");
    // Every datagram that arrived is counted, passed or dropped. A CAM cut inside a field can
    // still decode (UPER needs no trailer) to other values: a few read as fresh CAMs of the
    // ego's station (perception's plausibility is the next door), most as replays or stale.
    let bad = ["malformed", "replayed", "stale", "oversized", "fast"]
        .iter()
        .map(|k| c.get(*k).copied().unwrap_or(0))
        .sum::<u64>();
    let counted =
        bad + c.get("CAMs").copied().unwrap_or(0) + c.get("instructions").copied().unwrap_or(0);
    // On the radio: valid, the garbage, oversized, replayed, stale, three instruction messages.
    let sent = 1 + garbage + 1 + 1 + 1 + 3;
    // Loopback UDP may still lose a datagram of the burst.
    assert!(
        counted * 100 >= sent * 98 && counted <= sent,
        "{sent} datagrams sent, {counted} counted: {status}"
    );
    let garbage_passed = c
        .get("CAMs")
        .copied()
        .unwrap_or(0)
        .saturating_sub(1 + fresh_cams);
    assert!(
        garbage_passed * 20 <= garbage,
        "{garbage_passed} of the {garbage} garbage datagrams passed as CAMs: {status}"
    );
    assert!(c.get("malformed").copied().unwrap_or(0) >= 150, "{status}");
    // The ego's CAM from the radio (and any garbage read as one) never became the ego.
    assert!(c.get("ego").copied().unwrap_or(0) >= 1, "{status}");
    assert!(fresh_cams >= 20, "{fresh_cams} ego CAMs sent");
    assert_eq!(c.get("instructions"), Some(&1), "{status}");
    for (name, exit) in stack.stop_all() {
        assert!(exit.success(), "{name}: {exit}");
    }
}

/// Secured mode with real processes: the simulated fleet signs (`credentials v2v`), perception
/// trusts only its authority; another authority's CAM and an unsigned one are dropped while the
/// fleet's humans are tracked.
#[test]
fn secured_mode_tracks_the_signed_fleet_and_drops_the_rest() {
    use v2v::security::{Authority, PSID_INSTRUCTION};
    let _serial = one_at_a_time();
    let mut stack = Stack::new("secured", "");
    let keys = stack.path("keys");
    let made = std::process::Command::new(stack_tests::bin_dir().join("actor-reasoner"))
        .args(["credentials", "v2v", "--out"])
        .arg(&keys)
        .output()
        .expect("actor-reasoner credentials v2v");
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let store = keys.join("v2v-authorities.hex");
    stack.configure("perception", "security = \"secured\"");
    stack.configure(
        "perception",
        &format!("trust_store = \"{}\"", store.display()),
    );
    stack.configure(
        "world",
        &format!(
            "sign_with = \"{}\"",
            keys.join("v2v-authority.secret").display()
        ),
    );
    stack.configure("world", "episodes = 5");
    stack.start_all(&["perception", "actor", "actuation"]);
    stack.start("world");

    let tracked = |stack: &Stack| {
        let status = stack.last_status("perception").unwrap_or_default();
        counters(&status).get("tracks").copied().unwrap_or(0) >= 2
    };
    let started = Instant::now();
    while !tracked(&stack) && started.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(
        tracked(&stack),
        "no signed human tracked: {:?}\n{}",
        stack.last_status("perception"),
        stack.log("perception")
    );

    // A ticket of an authority perception does not trust, and no signature at all.
    let stranger = Authority::simulated_fleet(&[9u8; 32]).expect("authority");
    let forger = stranger.ticket_for_station(120).expect("ticket");
    let socket = UdpSocket::bind("127.0.0.1:0").expect("socket");
    let target = ("127.0.0.1", stack.v2v_port);
    let now = its_now_ms();
    let report = report_at(120, now);
    let unsecured = v2v::gn::wrap_cam(&cam_at(120, now), &report, now);
    let foreign = forger
        .secure_gn(&unsecured, now * 1_000, true)
        .expect("secure");
    let said = InstructionMessage {
        sender_station_id: 120,
        sequence: 1,
        spoken_at_its_ms: now,
        text: "go ahead".into(),
    }
    .encode()
    .expect("encode");
    let foreign_words = forger.sign(&said, PSID_INSTRUCTION, now * 1_000, true);
    for packet in [&foreign, &unsecured, &foreign_words, &said] {
        socket.send_to(packet, target).expect("send");
    }
    std::thread::sleep(Duration::from_millis(1_500));
    let status = stack.last_status("perception").unwrap_or_default();
    stack.stop_all();
    eprintln!("perception: {status}");
    let c = counters(&status);
    assert!(c.get("unverified").copied().unwrap_or(0) >= 2, "{status}");
    assert!(c.get("unsigned").copied().unwrap_or(0) >= 2, "{status}");
    assert!(c.get("CAMs").copied().unwrap_or(0) >= 10, "{status}");
}
