//! The layout's rules, checked by the scripts that state them: docs/ARCHITECTURE.md's crate
//! graph is the one the manifests describe (scripts/crate-graph.py, from `cargo metadata`), and
//! no source file or function is over the size limits without a reason
//! (scripts/long-functions.py).

fn check(script: &str) {
    let path = format!("{}/../../scripts/{script}", env!("CARGO_MANIFEST_DIR"));
    let out = std::process::Command::new("python3")
        .arg(&path)
        .arg("--check")
        .output()
        .unwrap_or_else(|e| panic!("running python3 {path}: {e}"));
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_documented_crate_graph_is_current() {
    check("crate-graph.py");
}

#[test]
fn no_file_or_function_is_over_the_size_limits_without_a_reason() {
    check("long-functions.py");
}
