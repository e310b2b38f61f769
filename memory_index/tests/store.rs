//! The SQLite file: round trips, concurrent reading, and bad files reported by name.

mod common;

use common::*;
use ipc_schema::ScenarioKind;
use memory_index::*;

fn filled(path: &std::path::Path, n: usize) -> Vec<NewRecord> {
    let mut g = Gen(99);
    let records: Vec<NewRecord> = (0..n)
        .map(|_| {
            let scenario = g.pick(ScenarioKind::ALL);
            record(&mut g, scenario, false)
        })
        .collect();
    let mut store = MemoryStore::create(path, DIM).expect("create");
    for batch in records.chunks(250) {
        store.append(batch).expect("append");
    }
    records
}

#[test]
fn records_round_trip_and_retrieve_the_same() {
    let dir = scratch("roundtrip");
    let path = dir.join("memory.sqlite");
    let records = filled(&path, 1000);
    let store = MemoryStore::open_read_only(&path).expect("open");
    assert_eq!(store.count().expect("count"), 1000);
    let loaded = store.load(RetrievalConfig::default()).expect("load");
    let mut direct = Memory::new(DIM, RetrievalConfig::default());
    for (i, r) in records.iter().enumerate() {
        direct.push(i as u64 + 1, r.clone()).expect("push");
    }
    direct.rebuild();
    assert_eq!(loaded.len(), 1000);
    for (a, b) in loaded.records().iter().zip(direct.records()) {
        assert_eq!(a.id, b.id);
        assert_eq!(a.features, b.features);
        assert_eq!(a.experience, b.experience);
        assert_eq!(a.action, b.action);
        assert_eq!(a.provenance, b.provenance);
        assert_eq!(
            loaded.embedding(a.experience_index),
            direct.embedding(b.experience_index)
        );
    }
    let mut g = Gen(5);
    for _ in 0..200 {
        let scenario = g.pick(ScenarioKind::ALL);
        let probe = record(&mut g, scenario, false);
        let q = Query {
            scenario,
            style: probe.block_style,
            features: probe.features,
            experience_embedding: &probe.embedding,
        };
        assert_eq!(
            loaded
                .retrieve(&q, RetrievalMode::TwoLayer, false)
                .expect("r"),
            direct
                .retrieve(&q, RetrievalMode::TwoLayer, false)
                .expect("r")
        );
    }
    // Creating over an existing file is refused; a reader sees appends made while it is open.
    assert!(matches!(
        MemoryStore::create(&path, DIM),
        Err(StoreError::Exists { .. })
    ));
    let mut writer = MemoryStore::open(&path).expect("open rw");
    writer.append(&records[..10]).expect("append");
    assert_eq!(store.count().expect("count"), 1010);
    // Appending an invalid batch writes nothing.
    let mut bad = records[..3].to_vec();
    bad[2].embedding.pop();
    assert!(matches!(
        writer.append(&bad),
        Err(StoreError::BadRecord { .. })
    ));
    assert_eq!(store.count().expect("count"), 1010);
}

fn error_of(path: &std::path::Path) -> String {
    let result = MemoryStore::open_read_only(path).and_then(|s| s.load(RetrievalConfig::default()));
    match result {
        Ok(m) => panic!("{} opened with {} records", path.display(), m.len()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_files_are_reported_by_name() {
    let dir = scratch("bad");
    // Missing.
    let missing = dir.join("nope.sqlite");
    assert!(
        error_of(&missing).contains("no such memory file")
            && error_of(&missing).contains("nope.sqlite")
    );
    // Another file type.
    let text = dir.join("notes.sqlite");
    std::fs::write(&text, "this is a text file, not a database\n".repeat(200)).expect("write");
    let e = error_of(&text);
    assert!(
        e.contains("notes.sqlite") && e.contains("not an Actor-Reasoner memory"),
        "{e}"
    );
    // A foreign SQLite database.
    let foreign = dir.join("foreign.sqlite");
    {
        let c = rusqlite::Connection::open(&foreign).expect("open");
        c.execute_batch("CREATE TABLE t (x); INSERT INTO t VALUES (1);")
            .expect("sql");
    }
    let e = error_of(&foreign);
    assert!(
        e.contains("foreign.sqlite") && e.contains("application id"),
        "{e}"
    );

    let good = dir.join("good.sqlite");
    let records = filled(&good, 400);
    let bytes = std::fs::read(&good).expect("read");
    // Truncated to half.
    let truncated = dir.join("truncated.sqlite");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).expect("write");
    let e = error_of(&truncated);
    assert!(
        e.contains("truncated.sqlite") && (e.contains("corrupt") || e.contains("malformed")),
        "{e}"
    );
    // One flipped byte inside a stored embedding: found by the row checksum.
    let needle: Vec<u8> = {
        let mut unit = records[0].embedding.clone();
        let n = unit.iter().map(|x| x * x).sum::<f32>().sqrt();
        unit.iter_mut().for_each(|x| *x /= n);
        unit.iter().flat_map(|v| v.to_le_bytes()).collect()
    };
    let at = bytes
        .windows(needle.len())
        .position(|w| w == needle.as_slice())
        .expect("embedding bytes are in the file");
    let mut flipped = bytes.clone();
    flipped[at + 5] ^= 0x10;
    let flipped_path = dir.join("flipped.sqlite");
    std::fs::write(&flipped_path, &flipped).expect("write");
    let e = error_of(&flipped_path);
    assert!(
        e.contains("flipped.sqlite") && e.contains("checksum"),
        "{e}"
    );
    // A flipped byte in the b-tree structure of a page: found by SQLite's check.
    let mut broken = bytes.clone();
    let page = 4096;
    broken[page + 3] ^= 0xFF; // cell count of page 2
    let broken_path = dir.join("broken.sqlite");
    std::fs::write(&broken_path, &broken).expect("write");
    let e = error_of(&broken_path);
    assert!(
        e.contains("broken.sqlite") && (e.contains("corrupt") || e.contains("malformed")),
        "{e}"
    );
}

/// A file as schema 1 wrote it: records without `said_intent` (their checksums never covered
/// it). Made from a current file whose records lack it, with the column dropped.
fn version_one_file(path: &std::path::Path, n: usize) -> Vec<NewRecord> {
    let mut g = Gen(7);
    let records: Vec<NewRecord> = (0..n)
        .map(|_| {
            let scenario = g.pick(ScenarioKind::ALL);
            let mut r = record(&mut g, scenario, false);
            r.experience.said_intent = None;
            r
        })
        .collect();
    MemoryStore::create(path, DIM)
        .expect("create")
        .append(&records)
        .expect("append");
    let c = rusqlite::Connection::open(path).expect("open");
    c.execute_batch(
        "ALTER TABLE records DROP COLUMN said_intent; ALTER TABLE records DROP COLUMN reflection;\n         PRAGMA user_version = 1;",
    )
        .expect("downgrade");
    records
}

#[test]
fn a_version_one_file_is_read_as_it_is_and_upgraded_when_appended_to() {
    let dir = scratch("v1");
    let path = dir.join("memory-v1.sqlite");
    let old = version_one_file(&path, 50);
    // Read-only: read as it is, the file untouched.
    let reader = MemoryStore::open_read_only(&path).expect("open v1");
    assert_eq!(reader.version(), 1);
    let memory = reader.load(RetrievalConfig::default()).expect("load v1");
    assert_eq!(memory.len(), 50);
    for (loaded, kept) in memory.records().iter().zip(&old) {
        assert_eq!(loaded.experience, kept.experience);
        assert_eq!(loaded.experience.said_intent, None);
    }
    drop(reader);
    // Opened to append: upgraded, old rows still verify, new rows keep their understood intent.
    let mut g = Gen(8);
    let mut new = record(&mut g, ScenarioKind::Merge, false);
    new.experience.instruction = "after you".into();
    new.experience.said_intent = Some(ipc_schema::HvIntent::Yield);
    let mut writer = MemoryStore::open(&path).expect("open v1 to append");
    assert_eq!(writer.version(), memory_index::store::SCHEMA_VERSION);
    writer.append(std::slice::from_ref(&new)).expect("append");
    drop(writer);
    let upgraded = MemoryStore::open_read_only(&path).expect("reopen");
    assert_eq!(upgraded.version(), memory_index::store::SCHEMA_VERSION);
    let memory = upgraded
        .load(RetrievalConfig::default())
        .expect("load upgraded");
    assert_eq!(memory.len(), 51);
    let last = &memory.records()[50];
    assert_eq!(last.experience, new.experience);
    assert!(
        memory
            .experience_text(last.experience_index)
            .contains("after you (meaning: the AV goes first)"),
        "{}",
        memory.experience_text(last.experience_index)
    );
    // The understood intent is covered by the row checksum.
    {
        let c = rusqlite::Connection::open(&path).expect("open");
        c.execute("UPDATE records SET said_intent = 2 WHERE id = 51", [])
            .expect("tamper");
    }
    let e = error_of(&path);
    assert!(e.contains("record 51: checksum mismatch"), "{e}");
    // A newer schema than this build knows is refused by name.
    let future = dir.join("future.sqlite");
    filled(&future, 3);
    rusqlite::Connection::open(&future)
        .expect("open")
        .execute_batch("PRAGMA user_version = 4;")
        .expect("bump");
    let e = error_of(&future);
    assert!(
        e.contains("future.sqlite") && e.contains("schema version 4"),
        "{e}"
    );
}

#[test]
fn a_reflection_survives_the_file_is_checksummed_and_records_can_be_removed() {
    use ipc_schema::MetaAction;
    use memory_index::{Reflection, ReplayOutcome};
    let dir = scratch("reflection");
    let path = dir.join("memory.sqlite");
    let mut g = Gen(11);
    let plain = record(&mut g, ScenarioKind::Intersection, false);
    let mut reflected = record(&mut g, ScenarioKind::Intersection, false);
    let outcome = |action, collision, exit_time_s| ReplayOutcome {
        action,
        collision,
        dangerous_interactions: 0,
        stalled: false,
        exit_time_s,
        progress_m: 120.0,
    };
    reflected.provenance.reflection = Some(Reflection {
        original: MetaAction::Faster,
        outcomes: vec![
            outcome(MetaAction::Faster, true, None),
            outcome(MetaAction::Slower, false, Some(9.5)),
            outcome(MetaAction::Idle, false, Some(8.25)),
        ],
    });
    let mut store = MemoryStore::create(&path, DIM).expect("create");
    let ids = store
        .append(&[plain.clone(), reflected.clone(), plain.clone()])
        .expect("append");
    let memory = store.load(RetrievalConfig::default()).expect("load");
    assert_eq!(memory.records()[1].provenance, reflected.provenance);
    assert_eq!(memory.records()[0].provenance.reflection, None);
    // Removing deletes those records only, whatever ids are asked for.
    assert_eq!(store.remove(&[ids[0], 999_999]).expect("remove"), 1);
    let memory = store.load(RetrievalConfig::default()).expect("reload");
    assert_eq!(
        memory.records().iter().map(|r| r.id).collect::<Vec<_>>(),
        vec![ids[1], ids[2]]
    );
    drop(store);
    // The reflection is covered by the row checksum.
    {
        let c = rusqlite::Connection::open(&path).expect("open");
        c.execute(
            "UPDATE records SET reflection = replace(reflection, '9.5', '1.5') WHERE id = ?1",
            [ids[1] as i64],
        )
        .expect("tamper");
    }
    let e = error_of(&path);
    assert!(
        e.contains(&format!("record {}: checksum mismatch", ids[1])),
        "{e}"
    );
}

#[test]
fn records_of_another_features_definition_are_refused_by_name() {
    let dir = scratch("features-v1");
    let path = dir.join("memory.sqlite");
    let records = filled(&path, 10);
    // As written before the file named its features' definition: the reference's.
    let c = rusqlite::Connection::open(&path).expect("open");
    c.execute("DELETE FROM meta WHERE key = 'scenario_features'", [])
        .expect("drop the key");
    drop(c);
    let store = MemoryStore::open_read_only(&path).expect("open");
    assert_eq!(store.features_version(), 1);
    let err = store
        .load(RetrievalConfig::default())
        .expect_err("features of version 1")
        .to_string();
    assert!(
        err.contains("scenario features of version 1") && err.contains("actor-reasoner train"),
        "{err}"
    );
    let err = MemoryStore::open_or_create(&path, DIM)
        .err()
        .expect("appending refused")
        .to_string();
    assert!(err.contains("scenario features of version 1"), "{err}");

    // A JSON line without the field is version 1 too.
    let mut line = serde_json::to_value(RecordJson {
        id: None,
        features_version: features::FEATURES_VERSION,
        record: records[0].clone(),
    })
    .expect("json");
    line.as_object_mut()
        .expect("object")
        .remove("features_version");
    let lines = dir.join("old.jsonl");
    std::fs::write(&lines, format!("{line}\n")).expect("write");
    let err = import_jsonl(&lines, &dir.join("new.sqlite"), 100, |_| {})
        .expect_err("version 1 line")
        .to_string();
    assert!(
        err.contains("line 1") && err.contains("scenario features of version 1"),
        "{err}"
    );
    assert!(!dir.join("new.sqlite").exists(), "nothing written");
}
