//! The command line as a user meets it: real runs, real files, clear errors.

use std::process::Command;

fn cli() -> Command {
    Command::new(env!("CARGO_BIN_EXE_actor-reasoner"))
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ar-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

#[test]
fn eval_writes_table_json_lines_and_plots() {
    let dir = scratch("eval");
    let out = dir.join("runs/eval.jsonl");
    let plots = dir.join("plots");
    let result = cli()
        .args([
            "eval",
            "--scenario",
            "all",
            "--hvs",
            "1",
            "--policy",
            "idm,naive",
            "--episodes",
            "12",
            "--seed",
            "3",
            "--quiet",
        ])
        .arg("--out")
        .arg(&out)
        .arg("--plots")
        .arg(&plots)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&result.stdout);
    assert!(
        result.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&result.stderr)
    );
    for needle in [
        "| intersection",
        "| roundabout",
        "| merge",
        "success [95% CI]",
        "dangerous [95% CI]",
        "PET p5/p50/p95",
        // idm and naive ran on the same episodes: a paired test between them.
        "McNemar's exact test",
        "| intersection | 1 | idm | naive | 12 |",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in\n{stdout}");
    }
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&out)
        .expect("jsonl written")
        .lines()
        .map(|l| serde_json::from_str(l).expect("each line is JSON"))
        .collect();
    assert_eq!(lines.len(), 3 * 2 * 12);
    assert!(
        lines
            .iter()
            .all(|l| l["metrics"]["outcome"].is_string() && l["spec"]["av"]["route"].is_string())
    );
    let svgs: Vec<_> = std::fs::read_dir(&plots)
        .expect("plots dir")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "svg"))
        .collect();
    // Per scenario: one PET histogram and one episode plot per policy.
    assert_eq!(svgs.len(), 3 * 3, "{svgs:?}");
    for svg in svgs {
        let text = std::fs::read_to_string(&svg).expect("svg");
        assert!(
            text.starts_with("<svg") && text.contains("</svg>"),
            "{}",
            svg.display()
        );
    }
    // Same seed, same results.
    let again = cli()
        .args([
            "eval",
            "--scenario",
            "all",
            "--policy",
            "idm,naive",
            "--episodes",
            "12",
            "--seed",
            "3",
            "--quiet",
        ])
        .output()
        .expect("runs");
    assert_eq!(
        String::from_utf8_lossy(&again.stdout)
            .lines()
            .filter(|l| l.starts_with("| "))
            .collect::<Vec<_>>(),
        stdout
            .lines()
            .filter(|l| l.starts_with("| "))
            .collect::<Vec<_>>()
    );
}

/// Runs `command`, requires success (showing stderr otherwise) and returns stdout.
fn succeeds(command: &mut Command) -> String {
    let result = command.output().expect("runs");
    assert!(
        result.status.success(),
        "{}",
        String::from_utf8_lossy(&result.stderr)
    );
    String::from_utf8_lossy(&result.stdout).into_owned()
}

fn fails_with(args: &[&str], needle: &str) {
    let result = cli().args(args).output().expect("runs");
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(!result.status.success(), "{args:?} should fail");
    assert!(
        stderr.contains(needle),
        "{args:?}: expected {needle:?} in\n{stderr}"
    );
}

#[test]
fn bad_arguments_are_clear_errors() {
    fails_with(
        &[
            "eval",
            "--policy",
            "actor-reasoner",
            "--memory",
            "/nonexistent/memory.sqlite",
        ],
        "/nonexistent/memory.sqlite",
    );
    fails_with(&["eval", "--policy", "dqn"], "invalid value 'dqn'");
    fails_with(&["eval", "--episodes", "0"], "--episodes");
    fails_with(&["eval", "--hvs", "4"], "--hvs");
    fails_with(
        &["eval", "--scenario", "highway"],
        "invalid value 'highway'",
    );
    let dir = scratch("badout");
    let blocker = dir.join("file");
    std::fs::write(&blocker, "x").expect("write");
    let target = blocker.join("sub/out.jsonl");
    fails_with(
        &[
            "eval",
            "--episodes",
            "1",
            "--quiet",
            "--out",
            target.to_str().expect("utf8"),
        ],
        "cannot create",
    );
}

/// An Actor-Reasoner run without `--memory` retrieves from the shipped memory, and its run file
/// says so by checksum and recipe (the report's "how each run was made" reads it).
#[test]
fn a_run_on_the_shipped_memory_names_it_in_its_run_file() {
    let dir = scratch("shipped-run");
    let results = dir.join("results");
    succeeds(cli().args([
        "eval",
        "--scenario",
        "merge",
        "--policy",
        "actor-reasoner",
        "--episodes",
        "1",
        "--reasoner-latency-ms",
        "300",
        "--ehmi",
        "rule",
        "--quiet",
        "--results",
        results.to_str().expect("utf-8 path"),
        "--name",
        "shipped",
    ]));
    let run: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(results.join("shipped.run.json")).expect("run file"),
    )
    .expect("json");
    let memory = &run["memory"];
    assert!(
        memory["path"]
            .as_str()
            .is_some_and(|p| p.contains("shipped-")),
        "{memory}"
    );
    assert!(
        memory["records"].as_u64().is_some_and(|n| n > 1000),
        "{memory}"
    );
    let sha = memory["trained"]["shipped"]["sha256"]
        .as_str()
        .unwrap_or_default();
    assert!(
        sha.len() == 64 && sha.chars().all(|c| c.is_ascii_hexdigit()),
        "{memory}"
    );
    assert!(
        memory["trained"]["shipped"]["recipe"]
            .as_str()
            .is_some_and(|r| r.contains("actor-reasoner train")),
        "{memory}"
    );
}

/// The shipped field case runs through eval like any episode: its scripted human is in the
/// episode written out, stops and speaks; a broken encounter file is refused naming what is
/// wrong.
#[test]
fn eval_runs_a_scripted_encounter_and_refuses_a_broken_one() {
    let dir = scratch("encounter");
    let out = dir.join("field.jsonl");
    let field_case = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/encounters/field-case.toml"
    );
    let stdout = succeeds(
        cli()
            .args([
                "eval",
                "--encounter",
                field_case,
                "--policy",
                "idm,game",
                "--episodes",
                "2",
                "--quiet",
                "--out",
            ])
            .arg(&out),
    );
    assert!(stdout.contains("| intersection | 1   | idm"), "{stdout}");
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&out)
        .expect("episodes written")
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    assert_eq!(lines.len(), 4);
    for line in &lines {
        let human = &line["spec"]["hvs"][0][0];
        assert_eq!(human["route"], "w2-straight");
        assert_eq!(human["script"]["says"][0]["text"], "I will be slower");
        let said = line["instructions"].as_array().map_or(0, Vec::len);
        assert_eq!(said, 1, "{line}");
    }
    // Scripted: both episodes of a policy are the same.
    assert_eq!(lines[0]["metrics"], lines[1]["metrics"]);
    let broken = dir.join("broken.toml");
    std::fs::write(
        &broken,
        std::fs::read_to_string(field_case)
            .expect("field case")
            .replace("w2-straight", "w9-straight"),
    )
    .expect("write");
    let broken = broken.to_string_lossy().into_owned();
    fails_with(
        &[
            "eval",
            "--encounter",
            &broken,
            "--policy",
            "idm",
            "--episodes",
            "1",
        ],
        "human 1: intersection has no route \"w9-straight\"",
    );
}

#[test]
fn bench_sim_reports_throughput() {
    let stdout = succeeds(cli().args(["bench", "sim", "--scenario", "merge", "--episodes", "20"]));
    assert!(
        stdout.contains("episodes/s") && stdout.contains("| merge | 200 steps (forced) | 1 |"),
        "{stdout}"
    );
}

#[test]
fn trajectories_feed_calibration() {
    let dir = scratch("calibrate");
    let traj = dir.join("traj.jsonl");
    let eval = cli()
        .args([
            "eval",
            "--scenario",
            "intersection",
            "--policy",
            "naive",
            "--episodes",
            "60",
            "--seed",
            "2",
            "--quiet",
            "--human-rationality",
            "3",
        ])
        .arg("--trajectories")
        .arg(&traj)
        .output()
        .expect("runs");
    assert!(
        eval.status.success(),
        "{}",
        String::from_utf8_lossy(&eval.stderr)
    );
    let lines = std::fs::read_to_string(&traj).expect("trajectories written");
    assert!(lines.lines().count() > 1000);
    let out = cli()
        .arg("calibrate")
        .arg("--trajectories")
        .arg(&traj)
        .output()
        .expect("runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for style in ["| aggressive |", "| general |", "| conservative |"] {
        assert!(text.contains(style), "{text}");
    }
    // Mixed humans' steps carry what each action would have had them do, and calibrate
    // prints the population's medians beside the fit.
    let mixed = dir.join("mixed.jsonl");
    succeeds(
        cli()
            .args(["eval", "--scenario", "intersection", "--policy", "naive"])
            .args(["--episodes", "30", "--seed", "2", "--quiet"])
            .args(["--humans", "mixed", "--trajectories"])
            .arg(&mixed),
    );
    let lines = std::fs::read_to_string(&mixed).expect("trajectories written");
    assert!(lines.contains("\"options_realised_mps2\""));
    let text = succeeds(
        cli()
            .args(["calibrate", "--humans", "mixed", "--trajectories"])
            .arg(&mixed),
    );
    assert!(
        text.contains("the mixed population's medians") && text.contains("[6.00]"),
        "{text}"
    );
    let bad = dir.join("bad.jsonl");
    std::fs::write(&bad, "not json\n").expect("write");
    let out = cli()
        .arg("calibrate")
        .arg("--trajectories")
        .arg(&bad)
        .output()
        .expect("runs");
    assert!(
        !out.status.success() && String::from_utf8_lossy(&out.stderr).contains("bad.jsonl: line 1")
    );
}

#[test]
fn models_verify_names_what_is_missing() {
    let dir = scratch("models");
    let out = cli()
        .args(["models", "verify", "--dir"])
        .arg(&dir)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success());
    assert!(
        stdout.contains("SmolLM2-135M-Instruct.Q4_1.gguf: MISSING")
            && stdout.contains("models fetch"),
        "{stdout}"
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("12 model file(s) missing or corrupt"));
    // The real cache, filled by the set-up step, verifies.
    let ok = cli().args(["models", "verify"]).output().expect("runs");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stdout)
    );
}

#[test]
fn reason_answers_a_scene_file_and_refuses_a_bad_one() {
    let dir = scratch("reason");
    let cases = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/reasoner/labelled_scenes.json"
    ))
    .expect("labelled scenes");
    let all: Vec<serde_json::Value> = serde_json::from_str(&cases).expect("json");
    let one = dir.join("one.json");
    std::fs::write(&one, serde_json::to_string(&all[0]).expect("json")).expect("write");
    let stdout = succeeds(
        cli()
            .args(["reason", "--json", "--instruction", "after you", "--scene"])
            .arg(&one),
    );
    let verdict: serde_json::Value =
        serde_json::from_str(stdout.lines().next().expect("one line")).expect("verdict JSON");
    assert_eq!(verdict["instruction"], "after you");
    for field in ["intent", "style", "action", "ehmi", "model_tag", "latency"] {
        assert!(!verdict[field].is_null(), "{field} missing in {verdict}");
    }
    let bad = dir.join("bad.json");
    std::fs::write(&bad, "{\"scenario\": \"intersection\"}").expect("write");
    fails_with(
        &["reason", "--scene", bad.to_str().expect("utf-8 path")],
        "neither a scene frame, a list of frames nor scene cases",
    );
    let mut negative = all[0].clone();
    negative["hv"]["speeds_mps"] = serde_json::json!([-3.0]);
    std::fs::write(&bad, serde_json::to_string(&vec![negative]).expect("json")).expect("write");
    fails_with(
        &["reason", "--scene", bad.to_str().expect("utf-8 path")],
        "speeds must be finite, speeds >= 0",
    );
}

#[test]
fn intent_eval_reports_held_out_accuracy_against_the_reference_baseline() {
    let stdout = succeeds(cli().args(["intent", "eval", "--epochs", "300"]));
    assert!(stdout.contains("held-out phrases: 246"), "{stdout}");
    assert!(stdout.contains("nearest reference sentence"), "{stdout}");
}

/// The README's main job, small: the shipped memory, the six services as processes supervised
/// by the launcher, one episode, the summary.
#[test]
fn demo_runs_the_whole_stack_and_summarises() {
    let dir = scratch("demo");
    let out = succeeds(cli().args([
        "demo",
        "--episodes",
        "1",
        "--speed",
        "2",
        "--out",
        dir.to_str().expect("path"),
        "--memory",
        dir.join("memory.sqlite").to_str().expect("path"),
    ]));
    // The shipped memory, whole: the same record count as the file the repository ships.
    assert!(out.contains("memory: the shipped memory ("), "{out}");
    let shipped = memory_index::MemoryStore::open_read_only(&dir.join("memory.sqlite"))
        .expect("the demo's memory")
        .count()
        .expect("count");
    assert!(out.contains(&format!("({shipped} records)")), "{out}");
    assert!(shipped > 1000, "{shipped} records");
    assert!(out.contains("Actor"), "decisions printed: {out}");
    assert!(out.contains("0 collision(s)"), "{out}");
    assert!(out.contains("scene -> command across processes"), "{out}");
    for log in [
        "ar-perception",
        "ar-reasoner",
        "ar-actor",
        "ar-actuation",
        "ar-bridge",
        "ar-world",
    ] {
        assert!(dir.join(format!("{log}.log")).exists(), "{log}.log");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn launch_refuses_a_bad_config_naming_the_key() {
    let dir = scratch("launch-bad");
    let config = dir.join("stack.toml");
    std::fs::write(&config, "[actuation]\nmax_jerk_mps3 = 0.0\n").expect("config");
    fails_with(
        &["launch", "--config", config.to_str().expect("path")],
        "actuation.max_jerk_mps3",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A recording of a simulated intersection (scenes at 10 Hz, a verdict, bridge heartbeats)
/// written with the same MCAP writer `record` uses.
fn simulated_recording(path: &std::path::Path) {
    use ipc_schema::mirror::{
        BridgeHealthJson, JSON_SCHEMA_VERSION, ReasonerVerdictJson, SceneFrameJson,
    };
    use ipc_schema::{DrivingStyle, HvIntent, MetaAction, ReasonerVerdict, ScenarioKind};
    let spec = sim::EpisodeSpec::draw(
        sim::EpisodeKind {
            scenario: ScenarioKind::Intersection,
            hv_count: 2,
            style: None,
        },
        sim::episode_seed(11, 0),
    )
    .expect("spec");
    let mut world = sim::World::new(
        &spec,
        sim::WorldConfig::default(),
        Box::new(sim::speech::ReferenceSpeech::from_book(None)),
    )
    .expect("world");
    let scenario = world_model::scenario::Scenario::get(ScenarioKind::Intersection);
    let mut recording = recorder::Recording::create(path).expect("recording");
    let t0 = 1_000_000_000_000u64;
    for step in 0..30u64 {
        world.step(sim::AvCommand::Meta(MetaAction::Idle));
        let mut scene = world_model::scene_of(&scenario, world.vehicles(), step, step as f64 * 0.1);
        scene.header.stamp_ns = t0 + step * 100_000_000;
        let json =
            serde_json::to_vec(&SceneFrameJson::try_from(&scene).expect("mirror")).expect("JSON");
        let wall = t0 + step * 100_000_000;
        recording
            .write("av/replaycar/scene", &json, wall)
            .expect("write");
        // The Actor's command for it, 30 us later, with the hops the services stamp.
        let mut command =
            ipc_schema::ActorCommand::new(step, MetaAction::Idle, DrivingStyle::General);
        let hops = [
            (ipc_schema::HopStage::ScenePublished, 0),
            (ipc_schema::HopStage::ActorReceived, 10_000),
            (ipc_schema::HopStage::CommandPublished, 30_000),
        ];
        for (stage, after_ns) in hops {
            command
                .header
                .trace
                .push(stage, scene.header.stamp_ns + after_ns);
        }
        let json = serde_json::to_vec(
            &ipc_schema::mirror::ActorCommandJson::try_from(&command).expect("mirror"),
        )
        .expect("JSON");
        recording
            .write("av/replaycar/command", &json, wall)
            .expect("write");
        if step % 10 == 0 {
            let health = BridgeHealthJson {
                schema_version: JSON_SCHEMA_VERSION,
                monotonic_ns: scene.header.stamp_ns,
                uptime_s: step as f64 / 10.0,
                topics: vec![],
                remote_instructions_accepted: 0,
                remote_instructions_refused: 0,
                actuation_lost: false,
            };
            let json = serde_json::to_vec(&health).expect("JSON");
            recording
                .write("av/replaycar/health", &json, wall)
                .expect("write");
        }
        if step == 15 {
            let hv = scene.others().expect("others")[0].vehicle_id;
            let mut verdict = ReasonerVerdict::new(
                step,
                hv,
                HvIntent::Yield,
                DrivingStyle::Conservative,
                MetaAction::Faster,
                "Thank you",
            );
            verdict.header.stamp_ns = scene.header.stamp_ns;
            let json =
                serde_json::to_vec(&ReasonerVerdictJson::try_from(&verdict).expect("mirror"))
                    .expect("JSON");
            recording
                .write("av/replaycar/verdict", &json, wall)
                .expect("write");
        }
    }
    recording.finish().expect("finish");
}

#[test]
fn monitor_shows_a_replayed_recording_and_then_its_silence() {
    let dir = scratch("monitor");
    let file = dir.join("run.mcap");
    simulated_recording(&file);
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .expect("port")
        .local_addr()
        .expect("addr")
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    // The monitor first (it waits for the vehicle), then the replay (3 s of recording).
    let monitor = cli()
        .args(["monitor", "--vehicle", "replaycar", "--connect", &endpoint])
        .args(["--snapshot-after", "6", "--snapshot-size", "140x44"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("monitor starts");
    std::thread::sleep(std::time::Duration::from_millis(500));
    let replay = succeeds(
        cli()
            .arg("replay")
            .arg(&file)
            .args(["--listen", &endpoint, "--speed", "1"]),
    );
    assert!(replay.contains("messages replayed"), "{replay}");
    let output = monitor.wait_with_output().expect("monitor ends");
    let screen = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{screen}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(screen.contains("vehicle replaycar"), "{screen}");
    assert!(screen.contains("intersection · scene #"), "{screen}");
    assert!(screen.contains("style conservative"), "{screen}");
    assert!(screen.contains("\"Thank you\""), "{screen}");
    // The replay ended seconds before the snapshot: the monitor says so.
    assert!(screen.contains("NO DATA for"), "{screen}");
}

#[test]
fn profile_reads_the_hops_of_a_recording() {
    let dir = scratch("profile-recording");
    let file = dir.join("run.mcap");
    simulated_recording(&file);
    let out = succeeds(
        cli()
            .args(["profile", "--recording"])
            .arg(&file)
            .arg("--plot")
            .arg(dir.join("latency.svg")),
    );
    assert!(out.contains("0 messages unreadable"), "{out}");
    assert!(
        out.contains("| Actor: scene in -> command out | 30 | 20.0 us |"),
        "{out}"
    );
    assert!(
        out.contains("| scene -> Actor (iceoryx2) | 30 | 10.0 us |"),
        "{out}"
    );
    assert!(out.contains("10.0 Hz sustained"), "{out}");
    assert!(dir.join("latency.svg").exists());
    fails_with(
        &["profile", "--recording", "/nonexistent/run.mcap"],
        "/nonexistent/run.mcap",
    );
}

#[test]
fn understand_reads_misleading_keywords_and_keeps_its_model_safely() {
    // A model directory of its own (the real embedder linked in), so the kept intent model
    // of this test is its own.
    let dir = scratch("understand");
    let real = std::path::PathBuf::from(std::env::var_os("HOME").expect("HOME"))
        .join(".cache/actor-reasoner/models");
    let real = std::env::var_os("AR_MODEL_DIR").map_or(real, std::path::PathBuf::from);
    std::os::unix::fs::symlink(real.join("all-MiniLM-L6-v2"), dir.join("all-MiniLM-L6-v2"))
        .expect("link the embedder");
    let understand =
        |text: &str| succeeds(cli().env("AR_MODEL_DIR", &dir).args(["understand", text]));
    let kept = || {
        std::fs::read_dir(&dir)
            .expect("dir")
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("intent-model-") && n.ends_with(".json"))
            })
            .collect::<Vec<_>>()
    };
    let out = understand("go ahead, I'm waiting");
    assert!(out.contains(": yield (confidence"), "{out}");
    let files = kept();
    assert_eq!(files.len(), 1, "the trained model is kept: {files:?}");
    // Bare "not stopping": rush (0.95 with the role features; it was unclear, rush 0.63, before
    // them; docs/INSTRUCTIONS.md), and "after me" / "give way to me", where only the pronoun
    // says who goes.
    for text in ["not stopping", "after me", "give way to me"] {
        let out = understand(text);
        assert!(out.contains(": rush (confidence"), "{out}");
    }
    let out = understand("I'm not stopping, sorry");
    assert!(out.contains(": rush (confidence"), "{out}");
    let out = understand("nice weather today, isn't it");
    assert!(out.contains(": unclear (confidence"), "{out}");
    // A kept model that went bad is trained again and replaced, not trusted.
    std::fs::write(&files[0], "{\"embedding_dim\": 384, \"weights\": [[1e999").expect("corrupt");
    let out = understand("after you");
    assert!(out.contains(": yield (confidence"), "{out}");
    let text = std::fs::read_to_string(&files[0]).expect("kept again");
    assert!(
        serde_json::from_str::<serde_json::Value>(&text).is_ok(),
        "the kept model is whole again"
    );
}

/// One line per step of each Actor-Reasoner and Reasoner-only episode, in order; wherever the
/// AV met a human the Actor's lines give the action the memory gave beside the one taken (the
/// Reasoner alone retrieves nothing).
fn assert_trace_has_every_step(path: &std::path::Path, episodes: u64) {
    let text = std::fs::read_to_string(path).expect("trace written");
    let policies = ["actor-reasoner", "reasoner-only"];
    let mut steps_of: Vec<Vec<Vec<u64>>> = vec![vec![Vec::new(); episodes as usize]; 2];
    for line in text.lines() {
        let step: serde_json::Value = serde_json::from_str(line).expect("a JSON line");
        let policy = policies
            .iter()
            .position(|p| step["policy"] == *p)
            .unwrap_or_else(|| panic!("an unexpected policy: {line}"));
        assert_eq!(step["scenario"], "intersection", "{line}");
        let episode = step["episode"].as_u64().expect("episode");
        steps_of[policy][episode as usize].push(step["step"].as_u64().expect("step"));
        if !step["opponent_id"].is_null() {
            assert_eq!(step["retrieved"].is_null(), policy == 1, "{line}");
        }
    }
    for (policy, episodes) in policies.iter().zip(&steps_of) {
        for (episode, steps) in episodes.iter().enumerate() {
            assert!(!steps.is_empty(), "{policy} episode {episode} has no steps");
            let first = steps[0];
            let expected: Vec<u64> = (first..first + steps.len() as u64).collect();
            assert_eq!(
                steps, &expected,
                "{policy} episode {episode}: steps out of order"
            );
        }
    }
}

/// The whole loop on a small scale: train a memory, evaluate the Actor-Reasoner beside the
/// baselines into a results directory, and report from it.
#[test]
fn train_eval_and_report_on_a_small_scale() {
    let dir = scratch("report");
    let memory = dir.join("memory.sqlite");
    let results = dir.join("results");
    let memory_arg = memory.to_str().expect("utf-8 path");
    let results_arg = results.to_str().expect("utf-8 path");
    let trace = dir.join("trace.jsonl");
    let trained = succeeds(cli().args([
        "train",
        "--scenario",
        "intersection",
        "--episodes",
        "1",
        "--reason-every-steps",
        "20",
        "--quiet",
        "--memory",
        memory_arg,
    ]));
    assert!(trained.contains("records kept"), "{trained}");
    let evaluated = succeeds(cli().args([
        "eval",
        "--scenario",
        "intersection",
        "--policy",
        "idm,actor-reasoner,reasoner-only",
        "--episodes",
        "2",
        "--seed",
        "7",
        "--reasoner-latency-ms",
        "500",
        "--memory",
        memory_arg,
        "--phrases",
        "default",
        "--results",
        results_arg,
        "--name",
        "small",
        "--trace",
        trace.to_str().expect("utf-8 path"),
        "--quiet",
    ]));
    assert_trace_has_every_step(&trace, 2);
    // The humans spoke held-out phrasings; how the Reasoner understood them is counted.
    assert!(
        evaluated.contains("words understood (reversed)"),
        "{evaluated}"
    );
    assert!(evaluated.contains("% of "), "{evaluated}");
    succeeds(cli().args([
        "eval",
        "--scenario",
        "intersection",
        "--hvs",
        "3",
        "--policy",
        "idm,game",
        "--episodes",
        "3",
        "--results",
        results_arg,
        "--quiet",
    ]));
    // A generalisation run: the same humans made less cautious.
    succeeds(cli().args([
        "eval",
        "--scenario",
        "intersection",
        "--policy",
        "idm",
        "--episodes",
        "2",
        "--seed",
        "7",
        "--hv-caution-scale",
        "0.8",
        "--results",
        results_arg,
        "--name",
        "bolder",
        "--quiet",
    ]));
    // The Reasoner asked beside the observer (the LLM-alone and fused rows).
    let asked = succeeds(cli().args([
        "eval",
        "--scenario",
        "merge",
        "--policy",
        "idm",
        "--episodes",
        "1",
        "--reasoner-styles",
        "--results",
        results_arg,
        "--name",
        "asked",
        "--quiet",
    ]));
    assert!(asked.contains("| merge | idm | "), "{asked}");
    let notes = dir.join("notes.md");
    std::fs::write(&notes, "The gaps, explained by hand.\n").expect("notes");
    let out = dir.join("docs/RESULTS.md");
    let printed = succeeds(cli().args([
        "report",
        "--results",
        results_arg,
        "--out",
        out.to_str().expect("utf-8 path"),
        "--notes",
        notes.to_str().expect("utf-8 path"),
    ]));
    assert!(printed.contains("4 runs"), "{printed}");
    let report = std::fs::read_to_string(&out).expect("report written");
    for needle in [
        "## Targets and where we stand",
        "| success >= 99 %: intersection",
        "## Success rate per scenario and variant",
        "| actor-reasoner | ",
        "## Intersection with three human drivers",
        "| idm | 3 | ",
        "3 % (P-IDM)",
        "Reasoner verdict (actor-reasoner)",
        "ceiling: perfect observer of motion (idm runs)",
        "The words themselves",
        "LLM alone (its own style answer) (idm runs",
        "## Generalisation",
        "| intersection | 1 | idm (HV caution x0.8) | ",
        "## Retrieval time against reasoning time",
        "No `bench-retrieval.json`",
        "--name small",
        "memory `",
        "Reasoner latency fixed at 500 ms",
        "The gaps, explained by hand.",
        "## Paired comparisons",
        "| exit A - B (s) | dangerous only A / only B |",
    ] {
        assert!(report.contains(needle), "{needle:?} missing from\n{report}");
    }
    for plot in [
        "success_by_variant.svg",
        "pet_intersection_3hv.svg",
        "style_accuracy_over_time.svg",
    ] {
        let path = dir.join("docs/results-plots").join(plot);
        let svg = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{plot}: {e}"));
        assert!(svg.contains("<svg"), "{plot} is not an SVG");
    }
    // The episodes behind the numbers are kept beside the run file.
    let episodes = std::fs::read_to_string(results.join("small.episodes.jsonl")).expect("episodes");
    assert_eq!(
        episodes.lines().count(),
        6,
        "2 idm + 2 actor-reasoner + 2 reasoner-only episodes"
    );
    // The Reasoner driving alone is paired with the full method on the same episodes.
    let paired = report
        .split("## Paired comparisons")
        .nth(1)
        .expect("a paired section");
    assert!(
        paired
            .lines()
            .any(|l| l.contains("| actor-reasoner") && l.contains("| reasoner-only")),
        "{paired}"
    );

    // A damaged run file is named, not skipped.
    std::fs::write(results.join("broken.run.json"), "{\"schema\": 1").expect("write");
    let result = cli()
        .args(["report", "--results", results_arg])
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(!result.status.success());
    assert!(stderr.contains("broken.run.json"), "{stderr}");
    fails_with(
        &[
            "report",
            "--results",
            dir.join("nothing").to_str().expect("utf-8"),
        ],
        "cannot read the results directory",
    );
    fails_with(
        &[
            "eval",
            "--policy",
            "idm",
            "--episodes",
            "1",
            "--results",
            results_arg,
            "--name",
            "../x",
        ],
        "--name \"../x\"",
    );
}

#[test]
fn ppo_trains_a_policy_file_that_ppo_eval_reads_and_eval_runs_the_shipped_one() {
    let dir = scratch("ppo");
    succeeds(
        cli()
            .args([
                "ppo",
                "train",
                "--iterations",
                "2",
                "--episodes-per-iteration",
                "12",
            ])
            .arg("--out")
            .arg(&dir),
    );
    for file in [
        "ppo.safetensors",
        "learning-curve.csv",
        "learning-curve.svg",
        "ppo.json",
    ] {
        assert!(dir.join(file).is_file(), "ppo train wrote {file}");
    }
    let curve = std::fs::read_to_string(dir.join("learning-curve.csv")).expect("curve");
    assert_eq!(
        curve.lines().count(),
        3,
        "a header and two iterations:\n{curve}"
    );
    let table = succeeds(
        cli()
            .args([
                "ppo",
                "eval",
                "--scenario",
                "merge",
                "--hvs",
                "2",
                "--episodes",
                "6",
            ])
            .arg("--policy-file")
            .arg(dir.join("ppo.safetensors")),
    );
    assert!(
        table.contains("| merge") && table.contains("| ppo "),
        "{table}"
    );
    let table = succeeds(cli().args([
        "eval",
        "--scenario",
        "roundabout",
        "--policy",
        "idm,ppo",
        "--episodes",
        "8",
        "--seed",
        "9001",
        "--quiet",
    ]));
    assert!(table.contains("| ppo "), "{table}");
    fails_with(&["ppo", "eval", "--seed", "5"], "training seeds");
    std::fs::write(dir.join("broken.safetensors"), b"\x02\0\0\0\0\0\0\0{}").expect("write");
    let broken = dir.join("broken.safetensors");
    fails_with(
        &[
            "ppo",
            "eval",
            "--policy-file",
            broken.to_str().expect("utf-8 path"),
        ],
        "observation",
    );
}
