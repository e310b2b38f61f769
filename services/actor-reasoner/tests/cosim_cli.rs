//! `actor-reasoner cosim` as a user meets it: a real SUMO, real files, clear errors.

use std::process::Command;

fn cli() -> Command {
    Command::new(env!("CARGO_BIN_EXE_actor-reasoner"))
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ar-cosim-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

#[test]
fn cosim_runs_a_shipped_scenario_with_intervals_and_ssm_beside_our_pet() {
    let dir = scratch("shipped");
    let out = dir.join("episodes.jsonl");
    let result = cli()
        .args([
            "cosim",
            "--shipped",
            "intersection-rbl",
            "--policy",
            "idm,ppo",
            "--episodes",
            "4",
            "--seed",
            "5",
            "--quiet",
        ])
        .arg("--out")
        .arg(&out)
        .arg("--work-dir")
        .arg(dir.join("work"))
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&result.stdout);
    assert!(
        result.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&result.stderr)
    );
    for needle in [
        "SUMO 1.28.0",
        "intersection-rbl",
        "success [95% CI]",
        "| intersection | 1 | idm | ppo | 4 |",
        "PET against SUMO's SSM device:",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in\n{stdout}");
    }
    let lines = std::fs::read_to_string(&out).expect("episode lines");
    assert_eq!(lines.lines().count(), 8);
    let first: serde_json::Value =
        serde_json::from_str(lines.lines().next().unwrap_or("")).expect("a JSON line");
    assert_eq!(first["humans"][0], "h1");
    assert!(first["record"]["metrics"]["outcome"].is_string(), "{first}");
    // The network was built from the shipped node and edge files into the work directory.
    assert!(
        dir.join("work/intersection-rbl/intersection-rbl.net.xml")
            .exists()
    );
}

#[test]
fn cosim_errors_name_what_is_wrong() {
    let dir = scratch("errors");
    let missing = cli()
        .args(["cosim", "--sumo-config"])
        .arg(dir.join("nowhere.sumocfg"))
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&missing.stderr);
    assert!(!missing.status.success());
    assert!(stderr.contains("nowhere.sumocfg"), "{stderr}");
    // Without SUMO in the cache the error names the command that installs it.
    let no_sumo = cli()
        .env("AR_MODEL_DIR", &dir)
        .args(["cosim", "--shipped", "merge", "--episodes", "1", "--quiet"])
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&no_sumo.stderr);
    assert!(!no_sumo.status.success());
    assert!(
        stderr.contains("eclipse-sumo 1.28.0") && stderr.contains("actor-reasoner models fetch"),
        "{stderr}"
    );
    // An AV that is not in the route files.
    let no_av = cli()
        .args([
            "cosim",
            "--shipped",
            "merge",
            "--av",
            "nobody",
            "--episodes",
            "1",
            "--quiet",
        ])
        .arg("--work-dir")
        .arg(dir.join("work"))
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&no_av.stderr);
    assert!(!no_av.status.success());
    assert!(stderr.contains("\"nobody\" did not enter"), "{stderr}");
}
