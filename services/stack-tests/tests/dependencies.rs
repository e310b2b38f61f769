//! A process links only what it runs: the package graph of each service, read from
//! `cargo tree -e normal` (normal dependencies: what its binary is built from).

use std::collections::BTreeSet;
use std::process::Command;

/// The packages a workspace member's binary is built from.
fn packages_of(package: &str) -> BTreeSet<String> {
    let cargo = option_env!("CARGO").unwrap_or("cargo");
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/../../Cargo.toml");
    let out = Command::new(cargo)
        .args([
            "tree",
            "--offline",
            "--locked",
            "-e",
            "normal",
            "--prefix",
            "none",
        ])
        .args([
            "--format",
            "{p}",
            "--manifest-path",
            manifest,
            "-p",
            package,
        ])
        .output()
        .unwrap_or_else(|e| panic!("running {cargo} tree: {e}"));
    assert!(
        out.status.success(),
        "cargo tree -p {package} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|line| line.split_whitespace().next())
        .map(str::to_string)
        .collect()
}

fn assert_links_none(package: &str, forbidden: &[&str]) -> BTreeSet<String> {
    let packages = packages_of(package);
    assert!(packages.contains(package), "{package}: {packages:?}");
    let found: Vec<&&str> = forbidden
        .iter()
        .filter(|f| packages.contains(**f))
        .collect();
    assert!(found.is_empty(), "{package} links {found:?}");
    packages
}

#[test]
fn actuation_and_perception_link_no_model_database_index_or_simulator() {
    let heavy = [
        "candle-core",
        "tokenizers",
        "rusqlite",
        "hnsw_rs",
        "sim",
        "zenoh",
    ];
    for package in ["ar-actuation", "ar-perception"] {
        assert_links_none(package, &heavy);
    }
    // Actuation has no radio either.
    assert_links_none("ar-actuation", &["c-its-parser", "world_model"]);
}

#[test]
fn the_actor_links_the_embedder_but_no_language_model() {
    let packages = assert_links_none("ar-actor", &["llm", "reasoner", "sim", "hnsw_rs", "zenoh"]);
    assert!(packages.contains("embedder") && packages.contains("candle-core"));
}

#[test]
fn only_the_simulator_service_links_the_simulator() {
    for package in ["ar-reasoner", "ar-bridge"] {
        assert_links_none(package, &["sim", "hnsw_rs", "rusqlite"]);
    }
    assert!(packages_of("ar-world").contains("sim"));
}
