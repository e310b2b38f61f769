use super::*;

fn parse(text: &str) -> Result<StackConfig, ConfigError> {
    StackConfig::parse(text, Path::new("test.toml"))
}

#[test]
fn an_empty_file_is_the_defaults() {
    assert_eq!(parse("").expect("defaults"), StackConfig::default());
}

#[test]
fn unknown_keys_are_named() {
    let e = parse("[actor]\nmemmory = \"x\"\n").expect_err("typo");
    assert!(e.to_string().contains("memmory"), "{e}");
    let e = parse("[actuator]\n").expect_err("unknown section");
    assert!(e.to_string().contains("actuator"), "{e}");
}

#[test]
fn bad_values_are_named() {
    let e = parse("[actuation]\nrate_hz = -1.0\n").expect_err("negative");
    assert!(e.to_string().contains("actuation.rate_hz"), "{e}");
    let e = parse("[ipc]\nprefix = \"../etc\"\n").expect_err("path in prefix");
    assert!(e.to_string().contains("ipc.prefix"), "{e}");
    let e = parse("[map]\nscenario = \"highway\"\n").expect_err("scenario");
    assert!(e.to_string().contains("highway"), "{e}");
    let e = parse("[perception]\nlisten = \"nowhere\"\n").expect_err("address");
    assert!(e.to_string().contains("listen"), "{e}");
}

#[test]
fn extreme_values_are_errors_naming_their_key_and_limits_are_accepted() {
    for (text, key) in [
        // A period no Duration holds.
        ("[actuation]\nrate_hz = 1e-300\n", "actuation.rate_hz"),
        (
            "[perception]\nscene_rate_hz = 1e-300\n",
            "perception.scene_rate_hz",
        ),
        ("[bridge]\nmax_rate_hz = 0.0\n", "bridge.max_rate_hz"),
        // ms * 1_000_000 would overflow a u64.
        (
            "[actor]\nmax_scene_age_ms = 18446744073709551615\n",
            "actor.max_scene_age_ms",
        ),
        (
            "[actor]\nverdict_timeout_ms = 18446744073709551615\n",
            "actor.verdict_timeout_ms",
        ),
        (
            "[perception]\ntrack_timeout_ms = 18446744073709551615\n",
            "perception.track_timeout_ms",
        ),
        // libc::CPU_SET panics from 1024 on.
        ("[actor]\ncpu_core = 1024\n", "actor.cpu_core"),
        // Safety limits are capped.
        (
            "[actuation]\nmax_accel_mps2 = 50.0\n",
            "actuation.max_accel_mps2",
        ),
        (
            "[actuation]\nmax_decel_mps2 = nan\n",
            "actuation.max_decel_mps2",
        ),
        (
            "[actuation]\nheartbeat_timeout_ms = 5\n",
            "actuation.heartbeat_timeout_ms",
        ),
        ("[world]\nhvs = 17\n", "world.hvs"),
        (
            "[bridge]\naccept_remote_instructions = true\n",
            "bridge.accept_remote_instructions",
        ),
    ] {
        let e = parse(text).expect_err(text);
        assert!(e.to_string().contains(key), "{text}: {e}");
    }
    for text in [
        "[actuation]\nrate_hz = 1000.0\nheartbeat_timeout_ms = 2\n",
        "[actuation]\nrate_hz = 10.0\nheartbeat_timeout_ms = 200\n",
        "[actor]\ncpu_core = 1023\nmax_scene_age_ms = 10000\n",
        "[actuation]\nmax_decel_mps2 = 10.0\nsafe_stop_decel_mps2 = 10.0\n",
        "[world]\nhvs = 16\nspeed = 100.0\n",
    ] {
        let config = parse(text).unwrap_or_else(|e| panic!("{text}: {e}"));
        // The arithmetic the services do with them does not panic at the limits.
        let _ = config.actuation.period();
        let _ = config.actor.max_scene_age_ms * 1_000_000;
    }
}
