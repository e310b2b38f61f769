//! zenoh access control at the bridge, with the shipped deploy/zenoh/bridge-acl.json5: a
//! monitor identity cannot inject an HV instruction, an operator identity can, a wrong
//! password cannot even connect. Real zenoh sessions on loopback, real iceoryx2 on the vehicle
//! side.

mod common;

use common::{Stack, one_at_a_time};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// A remote instruction as an operator sends it: numbered in order, stamped with the sender's
/// wall clock.
fn instruction_json(vehicle_id: u32, text: &str) -> Vec<u8> {
    static SEQUENCE: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
    let spoken_at_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock after 1970")
        .as_nanos() as u64;
    serde_json::to_vec(&serde_json::json!({
        "schema_version": ipc_schema::mirror::JSON_SCHEMA_VERSION,
        "header": {
            "sequence": SEQUENCE.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            "stamp_ns": 0
        },
        "vehicle_id": vehicle_id,
        "spoken_at_ns": spoken_at_ns,
        "text": { "text": text },
    }))
    .expect("json")
}

fn client(port: u16, user: &str, password: &str) -> zenoh::Result<zenoh::Session> {
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"client\"")?;
    config.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))?;
    config.insert_json5("scouting/multicast/enabled", "false")?;
    config.insert_json5(
        "transport/auth/usrpwd",
        &format!("{{ user: \"{user}\", password: \"{password}\" }}"),
    )?;
    // Fail fast instead of retrying a refused connection.
    config.insert_json5("connect/timeout_ms", "2000")?;
    config.insert_json5("connect/exit_on_failure", "true")?;
    zenoh::open(config).wait()
}

#[test]
fn only_an_allowed_identity_may_publish_an_instruction() {
    let _serial = one_at_a_time();
    let acl_dir = std::env::temp_dir().join(format!("ar-acl-{}", std::process::id()));
    std::fs::create_dir_all(&acl_dir).expect("dir");
    // As install.sh writes them: generated passwords, owner-only files.
    let templates = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/zenoh");
    monitor::fleet::generate_local(&templates, &acl_dir).expect("credentials");
    let users = monitor::fleet::read_users(&acl_dir.join("users.txt")).expect("users");
    let acl = acl_dir.join("bridge-acl.json5");
    let extra = format!(
        "zenoh_config = \"{}\"\naccept_remote_instructions = true\n",
        acl.display()
    );
    // `extra` lands in the [bridge] section, the last of the file.
    let mut stack = Stack::without_actor_with("remote-access", &extra);
    stack.start_all(&["bridge"]);
    let ipc = stack::ipc::Ipc::open("test-instructions", &stack.ipc()).expect("node");
    let instructions = ipc
        .subscriber::<ipc_schema::HvInstruction>()
        .expect("instructions");

    assert!(
        client(stack.zenoh_port, "operator", "wrong-password").is_err(),
        "a wrong password must not connect"
    );
    let monitor = client(stack.zenoh_port, "monitor", &users["monitor"]).expect("monitor session");
    let operator =
        client(stack.zenoh_port, "operator", &users["operator"]).expect("operator session");
    let key = ar_bridge::remote_instruction_key("testcar");
    let mut received = Vec::new();
    let started = Instant::now();
    // Repeated: the first puts may precede the sessions' routing set-up.
    while started.elapsed() < Duration::from_secs(5) {
        monitor
            .put(&key, instruction_json(101, "monitor says go"))
            .wait()
            .expect("put returns (the bridge drops it)");
        operator
            .put(&key, instruction_json(102, "operator says go"))
            .wait()
            .expect("put");
        let _ = instructions.wait(Duration::from_millis(100));
        instructions
            .drain(|i| received.push((i.vehicle_id, i.text.as_str().unwrap_or("").to_string())))
            .expect("drain");
        if received.iter().any(|(id, _)| *id == 102) && started.elapsed() > Duration::from_secs(2) {
            break;
        }
    }
    assert!(
        received
            .iter()
            .any(|(id, t)| *id == 102 && t == "operator says go"),
        "the operator's instruction was not delivered ({} received)\n{}",
        received.len(),
        stack.log("bridge")
    );
    let from_monitor = received.iter().filter(|(id, _)| *id == 101).count();
    assert_eq!(
        from_monitor,
        0,
        "{from_monitor} of the monitor's instructions got through ({} received in all)",
        received.len()
    );
    // A monitor can still watch: it receives what the bridge forwards.
    let watch = monitor
        .declare_subscriber("av/testcar/instruction")
        .wait()
        .expect("monitor subscriber");
    std::thread::sleep(Duration::from_millis(300));
    operator
        .put(&key, instruction_json(102, "operator again"))
        .wait()
        .expect("put");
    let started = Instant::now();
    let mut watched = false;
    while started.elapsed() < Duration::from_secs(5) && !watched {
        watched = matches!(watch.recv_timeout(Duration::from_millis(200)), Ok(Some(_)));
    }
    assert!(watched, "the monitor received the forwarded instruction");
    stack.stop_all();
    let _ = std::fs::remove_dir_all(&acl_dir);
}
