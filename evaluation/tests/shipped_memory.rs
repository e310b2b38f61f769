//! The memory the repository ships: it verifies, imports with the real embedder, and survives
//! a compact export and import unchanged.

use memory_index::shipped::{SHIPPED_MEMORY, SHIPPED_SHA256, import_shipped, shipped_sha256};
use memory_index::{MemoryStore, RetrievalConfig, export_compact, import_records};
use std::io::Read;

fn embedder() -> embedder::Embedder {
    let dir = model_fetch::default_cache_dir().join(model_fetch::MINILM_DIR);
    embedder::Embedder::load(&dir)
        .expect("the embedder is installed: run `cargo run --release -- models fetch`")
}

#[test]
fn the_shipped_memory_verifies_imports_and_round_trips() {
    assert_eq!(shipped_sha256(), SHIPPED_SHA256);
    let mut lines = String::new();
    flate2::read::GzDecoder::new(SHIPPED_MEMORY)
        .read_to_string(&mut lines)
        .expect("gzip");
    let shipped_lines = lines.lines().filter(|l| !l.trim().is_empty()).count();
    let dir = std::env::temp_dir().join(format!("ar-shipped-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch");
    let e = embedder();
    let embed = |text: &str| e.embed_cached(text).map_err(|e| e.to_string());
    let path = dir.join("shipped.sqlite");
    let imported = import_shipped(&path, &embed).expect("imports");
    assert_eq!(imported as usize, shipped_lines);
    // Once there, it is not imported over.
    assert!(import_shipped(&path, &embed).is_err());
    let memory = MemoryStore::open_read_only(&path)
        .expect("open")
        .load(RetrievalConfig::default())
        .expect("loads, every row checked");
    assert_eq!(memory.len(), shipped_lines);
    assert!(
        memory
            .records()
            .iter()
            .any(|r| r.provenance.reflection.is_some())
    );
    for scenario in ipc_schema::ScenarioKind::ALL {
        for style in ipc_schema::DrivingStyle::ALL {
            assert!(
                memory.block_len(*scenario, Some(*style)) > 0,
                "{scenario} {style}"
            );
        }
    }
    // A compact export of it, imported again, is the same memory.
    let compact = dir.join("again.jsonl.gz");
    export_compact(&path, &compact).expect("export");
    let again = dir.join("again.sqlite");
    import_records(
        std::io::BufReader::new(std::fs::File::open(&compact).expect("open")),
        &compact,
        &again,
        1000,
        Some(&embed),
        |_| {},
    )
    .expect("import");
    let copy = MemoryStore::open_read_only(&again)
        .expect("open")
        .load(RetrievalConfig::default())
        .expect("load");
    assert_eq!(copy.len(), memory.len());
    for (a, b) in memory.records().iter().zip(copy.records()) {
        assert_eq!(
            (
                a.block_style,
                a.features,
                &a.experience,
                a.action,
                &a.provenance
            ),
            (
                b.block_style,
                b.features,
                &b.experience,
                b.action,
                &b.provenance
            )
        );
        assert_eq!(
            memory.embedding(a.experience_index),
            copy.embedding(b.experience_index)
        );
    }
    // Without an embedder a compact file is refused by line, nothing half-written.
    let refused = dir.join("refused.sqlite");
    let e = memory_index::import_jsonl(&compact, &refused, 1000, |_| {}).expect_err("no embedder");
    assert!(e.to_string().contains("line 1"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
