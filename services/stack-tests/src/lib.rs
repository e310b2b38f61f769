//! System tests of the deployed stack: the `ar-*` binaries as separate processes, iceoryx2
//! between them, UDP and zenoh on loopback, the systemd units and the install script.
//!
//! Each binary comes from its own package, so these tests find them where cargo puts them:
//! beside the test executable's `deps/` folder. `cargo test --workspace` builds them first
//! (each process package has an integration test of its binary).

use std::path::PathBuf;

/// The services' binaries, by the name their package and unit give them.
pub const SERVICES: [&str; 6] = [
    "ar-perception",
    "ar-reasoner",
    "ar-actor",
    "ar-actuation",
    "ar-world",
    "ar-bridge",
];

/// Where cargo put the binaries of this build: the folder above the test executable's `deps/`.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_else(|e| panic!("locating the test binary: {e}"));
    exe.parent()
        .and_then(|deps| deps.parent())
        .map(PathBuf::from)
        .unwrap_or_else(|| panic!("{} has no build folder above it", exe.display()))
}

/// The path of service binary `name` (e.g. `ar-actor`) of this build; fails loudly, naming
/// the command that builds it, when it is not there.
pub fn binary(name: &str) -> PathBuf {
    assert!(SERVICES.contains(&name), "no service binary {name}");
    let path = bin_dir().join(name);
    assert!(
        path.is_file(),
        "{} is missing: build the services first (`cargo test --release --workspace` does, \
         or `cargo build --release --workspace --bins`)",
        path.display()
    );
    path
}

/// Runs `binary` on a configuration whose `[section]` holds a key that does not exist and
/// checks that it refuses to start, naming the key (what every service does with a bad file).
pub fn assert_refuses_unknown_setting(binary: &str, section: &str) {
    let dir = std::env::temp_dir().join(format!("ar-config-{section}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    let path = dir.join("stack.toml");
    std::fs::write(&path, format!("[{section}]\nno_such_setting = 1\n"))
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let out = std::process::Command::new(binary)
        .arg("--config")
        .arg(&path)
        .output()
        .unwrap_or_else(|e| panic!("running {binary}: {e}"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "{binary} started on a bad file: {stderr}"
    );
    assert!(
        stderr.contains("no_such_setting"),
        "{binary} did not name the bad key: {stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
