//! The deployment files: the example configuration parses, the systemd units pass
//! `systemd-analyze verify` (with ExecStart pointing at the binaries just built), and the
//! units keep the settings shared memory and supervision depend on.

use std::path::{Path, PathBuf};
use std::process::Command;

fn deploy_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy")
}

#[test]
fn the_example_config_is_valid_and_names_every_default() {
    let path = deploy_dir().join("config/stack.toml");
    let config = stack::config::StackConfig::load(&path).expect("example config");
    let defaults = stack::config::StackConfig::default();
    // The example shows the defaults, except where a vehicle needs a real path.
    assert_eq!(config.perception, defaults.perception);
    assert_eq!(config.actuation, defaults.actuation);
    // iceoryx2's files go to the units' runtime directory, not the shared /tmp.
    assert_eq!(
        config.ipc.root_dir.as_deref(),
        Some(Path::new("/run/actor-reasoner/iceoryx2/"))
    );
    assert_eq!(
        stack::config::IpcSection {
            root_dir: None,
            ..config.ipc
        },
        defaults.ipc
    );
    assert_eq!(config.map, defaults.map);
    assert_eq!(config.bridge, defaults.bridge);
}

fn units() -> Vec<PathBuf> {
    let mut units: Vec<PathBuf> = std::fs::read_dir(deploy_dir().join("systemd"))
        .expect("deploy/systemd")
        .map(|e| e.expect("entry").path())
        .filter(|p| {
            p.extension()
                .is_some_and(|e| e == "service" || e == "target")
        })
        .collect();
    units.sort();
    units
}

#[test]
fn systemd_units_verify() {
    let units = units();
    assert_eq!(
        units.len(),
        7,
        "five services, their failure notice and a target: {units:?}"
    );
    let dir = std::env::temp_dir().join(format!("ar-units-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let binaries: Vec<(&str, PathBuf)> = [
        "ar-perception",
        "ar-reasoner",
        "ar-actor",
        "ar-actuation",
        "ar-bridge",
    ]
    .into_iter()
    .map(|name| (name, stack_tests::binary(name)))
    .collect();
    let mut copies = Vec::new();
    for unit in &units {
        let mut text = std::fs::read_to_string(unit).expect("unit");
        for (name, built) in &binaries {
            text = text.replace(
                &format!("/usr/local/bin/{name} "),
                &format!("{} ", built.display()),
            );
        }
        let copy = dir.join(unit.file_name().expect("name"));
        std::fs::write(&copy, text).expect("copy");
        copies.push(copy);
    }
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg("--man=no")
        .args(&copies)
        .output()
        .expect("systemd-analyze must be installed (Debian: systemd)");
    let complaints = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "systemd-analyze verify failed:\n{complaints}"
    );
    // It reports unknown or malformed settings on stderr and still exits 0.
    assert!(
        complaints.trim().is_empty(),
        "systemd-analyze verify:\n{complaints}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `systemd-analyze security`'s exposure (0 safe, 10 exposed) of every service unit: at most
/// 3.0, and those without a network need (the Actor, the Reasoner, actuation) denied it.
#[test]
fn every_unit_is_hardened() {
    for unit in units()
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "service"))
    {
        let out = Command::new("systemd-analyze")
            .args(["security", "--offline=true", "--no-pager"])
            .arg(unit)
            .output()
            .expect("systemd-analyze must be installed (Debian: systemd)");
        let report = String::from_utf8_lossy(&out.stdout);
        let exposure: f64 = report
            .lines()
            .find_map(|l| l.split("Overall exposure level for ").nth(1))
            .and_then(|rest| rest.split_whitespace().nth(1))
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| {
                panic!(
                    "{}: no exposure in\n{report}{}",
                    unit.display(),
                    String::from_utf8_lossy(&out.stderr)
                )
            });
        assert!(
            exposure <= 3.0,
            "{}: exposure {exposure}\n{report}",
            unit.display()
        );
        let name = unit.file_name().expect("name").to_string_lossy();
        let text = std::fs::read_to_string(unit).expect("unit");
        let offline = [
            "ar-actor.service",
            "ar-reasoner.service",
            "ar-actuation.service",
        ];
        if offline.contains(&name.as_ref()) {
            for setting in [
                "PrivateNetwork=yes",
                "IPAddressDeny=any",
                "RestrictAddressFamilies=AF_UNIX",
            ] {
                assert!(text.lines().any(|l| l == setting), "{name}: {setting}");
            }
        }
    }
}

#[test]
fn services_share_one_user_and_keep_shared_memory_visible() {
    let mut users = std::collections::BTreeSet::new();
    for unit in units().iter().filter(|p| {
        p.extension().is_some_and(|e| e == "service")
            && !p.to_string_lossy().ends_with("ar-failed@.service")
    }) {
        let text = std::fs::read_to_string(unit).expect("unit");
        let setting = |key: &str| {
            text.lines()
                .find_map(|l| l.strip_prefix(&format!("{key}=")))
                .map(str::trim)
                .map(str::to_string)
        };
        let name = unit.display();
        assert_eq!(setting("Type").as_deref(), Some("notify"), "{name}");
        assert!(setting("WatchdogSec").is_some(), "{name}: WatchdogSec");
        assert_eq!(setting("Restart").as_deref(), Some("on-failure"), "{name}");
        // One runtime directory for the stack's iceoryx2 files, outliving any one unit.
        for (key, value) in [
            ("RuntimeDirectory", "actor-reasoner"),
            ("RuntimeDirectoryMode", "0700"),
            ("RuntimeDirectoryPreserve", "yes"),
            ("PrivateTmp", "yes"),
            ("OnFailure", "ar-failed@%n.service"),
        ] {
            assert_eq!(setting(key).as_deref(), Some(value), "{name}: {key}");
        }
        for (key, forbidden) in [
            ("RemoveIPC", "yes"),
            ("DynamicUser", "yes"),
            ("PrivateDevices", "yes"),
        ] {
            assert_ne!(setting(key).as_deref(), Some(forbidden), "{name}: {key}");
        }
        users.insert(setting("User").expect("User="));
    }
    assert_eq!(users.len(), 1, "one user for every unit: {users:?}");
}

#[test]
fn the_install_script_stages_every_file() {
    let stage = std::env::temp_dir().join(format!("ar-install-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&stage);
    stack_tests::binary("ar-actor");
    let bin_dir = stack_tests::bin_dir();
    let out = Command::new("bash")
        .arg(deploy_dir().join("install.sh"))
        .arg("--destdir")
        .arg(&stage)
        .arg("--bin-dir")
        .arg(&bin_dir)
        .output()
        .expect("bash");
    assert!(
        out.status.success(),
        "install.sh: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    for file in [
        "usr/local/bin/ar-perception",
        "usr/local/bin/ar-reasoner",
        "usr/local/bin/ar-actor",
        "usr/local/bin/ar-actuation",
        "usr/local/bin/ar-bridge",
        "usr/local/bin/ar-world",
        "etc/systemd/system/actor-reasoner.target",
        "etc/systemd/system/ar-actor.service",
        "etc/actor-reasoner/stack.toml",
        "etc/actor-reasoner/zenoh/bridge-acl.json5",
        "etc/actor-reasoner/zenoh/bridge-to-router.json5",
        "etc/actor-reasoner/zenoh/router.json5",
        "etc/actor-reasoner/zenoh/monitor-local.json5",
        "etc/actor-reasoner/zenoh/monitor-remote.json5",
        "etc/actor-reasoner/zenoh/users.txt",
        "usr/local/share/doc/actor-reasoner/deploy/README.md",
        "usr/local/share/doc/actor-reasoner/deploy/zenoh/router.json5",
    ] {
        assert!(stage.join(file).exists(), "{file} not staged");
    }
    // The logins were generated there, for the owner's eyes only.
    use std::os::unix::fs::PermissionsExt;
    for secret in ["users.txt", "bridge-acl.json5"] {
        let path = stage.join("etc/actor-reasoner/zenoh").join(secret);
        let mode = std::fs::metadata(&path)
            .expect("staged")
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600, "{secret}");
    }
    let users =
        std::fs::read_to_string(stage.join("etc/actor-reasoner/zenoh/users.txt")).expect("users");
    assert!(
        users.lines().count() == 2 && !users.contains("change-me"),
        "{users}"
    );
    // The staged config is the example, and still valid.
    stack::config::StackConfig::load(&stage.join("etc/actor-reasoner/stack.toml"))
        .expect("staged config");
    let _ = std::fs::remove_dir_all(&stage);
}
