//! Memory files through the command line: import, stats, inspect, export, and an import that
//! is killed mid-way.

use ipc_schema::{DrivingStyle, HvIntent, MetaAction, ScenarioKind};
use memory_index::{
    Experience, MemoryStore, NewRecord, Provenance, RecordJson, RetrievalConfig, ScenarioFeatures,
};
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};

fn cli() -> Command {
    Command::new(env!("CARGO_BIN_EXE_actor-reasoner"))
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ar-memcli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

fn write_jsonl(path: &std::path::Path, n: usize) {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path).expect("create"));
    for i in 0..n {
        let style = DrivingStyle::ALL[i % 3];
        let mut embedding: Vec<f32> = (0..16).map(|k| ((i % 7 + k) as f32).sin()).collect();
        let norm = embedding.iter().map(|x| x * x).sum::<f32>().sqrt();
        embedding.iter_mut().for_each(|x| *x /= norm);
        let record = RecordJson {
            id: None,
            features_version: memory_index::features::FEATURES_VERSION,
            record: NewRecord {
                block_style: style,
                features: ScenarioFeatures([
                    if i % 2 == 0 { -1.0 } else { 1.0 },
                    (i % 90) as f32,
                    (i % 40) as f32 - 20.0,
                    3.0,
                    0.5,
                ]),
                experience: Experience {
                    intent: if i % 2 == 0 {
                        HvIntent::Yield
                    } else {
                        HvIntent::Rush
                    },
                    style,
                    instruction: format!("phrase {}", i % 7),
                    said_intent: Some(HvIntent::Unknown),
                    ehmi: "I will go first".into(),
                },
                embedding,
                action: [MetaAction::Idle, MetaAction::Faster, MetaAction::Slower][i % 3],
                provenance: Provenance {
                    scenario: ScenarioKind::ALL[i % 3],
                    episode_seed: i as u64,
                    step: (i % 200) as u32,
                    model_tag: "cli-test".into(),
                    reflection: None,
                },
            },
        };
        serde_json::to_writer(&mut w, &record).expect("json");
        w.write_all(b"\n").expect("write");
    }
}

#[test]
fn import_stats_inspect_export_round_trip() {
    let dir = scratch("roundtrip");
    let jsonl = dir.join("in.jsonl");
    write_jsonl(&jsonl, 900);
    let file = dir.join("memory.sqlite");
    let out = cli()
        .args(["memory", "import"])
        .arg(&file)
        .arg("--from")
        .arg(&jsonl)
        .args(["--batch", "400"])
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("committed 400 records") && stdout.contains("committed 900 records"),
        "{stdout}"
    );

    let stats = cli()
        .args(["memory", "stats"])
        .arg(&file)
        .output()
        .expect("runs");
    let text = String::from_utf8_lossy(&stats.stdout);
    assert!(
        stats.status.success(),
        "{}",
        String::from_utf8_lossy(&stats.stderr)
    );
    assert!(
        text.contains("900 records")
            && text.contains("| intersection | aggressive | 300 | 300 | 0 | 0 |"),
        "{text}"
    );

    let inspect = cli()
        .args(["memory", "inspect"])
        .arg(&file)
        .args(["--limit", "3"])
        .output()
        .expect("runs");
    let text = String::from_utf8_lossy(&inspect.stdout);
    assert_eq!(text.lines().count(), 3, "{text}");
    assert!(text.contains("The other driver said: phrase"), "{text}");

    let exported = dir.join("out/export.jsonl");
    let export = cli()
        .args(["memory", "export"])
        .arg(&file)
        .arg("--out")
        .arg(&exported)
        .output()
        .expect("runs");
    assert!(
        export.status.success(),
        "{}",
        String::from_utf8_lossy(&export.stderr)
    );
    let again = dir.join("again.sqlite");
    let import = cli()
        .args(["memory", "import"])
        .arg(&again)
        .arg("--from")
        .arg(&exported)
        .output()
        .expect("runs");
    assert!(import.status.success());
    let a = MemoryStore::open_read_only(&file)
        .expect("open")
        .load(RetrievalConfig::default())
        .expect("load");
    let b = MemoryStore::open_read_only(&again)
        .expect("open")
        .load(RetrievalConfig::default())
        .expect("load");
    assert_eq!(a.len(), b.len());
    for (x, y) in a.records().iter().zip(b.records()) {
        assert_eq!(
            (x.features, &x.experience, x.action, &x.provenance),
            (y.features, &y.experience, y.action, &y.provenance)
        );
    }
}

#[test]
fn bad_input_files_are_named() {
    let dir = scratch("bad");
    let garbage = dir.join("garbage.jsonl");
    std::fs::write(&garbage, "{\"not\": \"a record\"}\n").expect("write");
    let out = cli()
        .args(["memory", "import"])
        .arg(dir.join("m.sqlite"))
        .arg("--from")
        .arg(&garbage)
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("garbage.jsonl line 1: not a memory record"),
        "{err}"
    );
    let not_db = dir.join("picture.png");
    std::fs::write(&not_db, [0x89u8, b'P', b'N', b'G'].repeat(1000)).expect("write");
    let out = cli()
        .args(["memory", "stats"])
        .arg(&not_db)
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && err.contains("picture.png")
            && err.contains("not an Actor-Reasoner memory"),
        "{err}"
    );
}

#[test]
fn a_killed_import_keeps_every_committed_batch() {
    let dir = scratch("kill");
    let jsonl = dir.join("big.jsonl");
    write_jsonl(&jsonl, 150_000);
    let file = dir.join("memory.sqlite");
    let mut child = cli()
        .args(["memory", "import"])
        .arg(&file)
        .arg("--from")
        .arg(&jsonl)
        .args(["--batch", "1000"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn");
    let stdout = child.stdout.take().expect("stdout");
    let mut reported = 0u64;
    for line in BufReader::new(stdout).lines() {
        let line = line.expect("line");
        if let Some(n) = line
            .strip_prefix("committed ")
            .and_then(|l| l.strip_suffix(" records"))
        {
            reported = n.parse().expect("count");
        }
        if reported >= 5000 {
            break;
        }
    }
    // SIGKILL while the next batch is being written.
    child.kill().expect("kill");
    let status = child.wait().expect("wait");
    assert!(
        !status.success(),
        "the importer should have been killed, not finished"
    );
    assert!(reported >= 5000);
    let store =
        MemoryStore::open_read_only(&file).expect("a killed writer leaves a database that opens");
    let count = store.count().expect("count");
    assert!(
        count >= reported,
        "{count} records, {reported} reported committed"
    );
    assert_eq!(count % 1000, 0, "only whole batches survive");
    assert!(
        count < 150_000,
        "the import finished before the kill: the test proved nothing"
    );
    let memory = store
        .load(RetrievalConfig::default())
        .expect("every committed record loads and checks");
    assert_eq!(memory.len() as u64, count);
    // And the file can be appended to again.
    drop(store);
    let mut writer = MemoryStore::open(&file).expect("reopen for writing");
    let before = writer.count().expect("count");
    let extra: Vec<NewRecord> = memory.records()[..10]
        .iter()
        .map(|r| memory.to_new_record(r))
        .collect();
    writer.append(&extra).expect("append after crash");
    assert_eq!(writer.count().expect("count"), before + 10);
}
