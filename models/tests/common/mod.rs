//! What the model tests share: the installed default model, or a failure that says how to get it.

use models::fetch::{FileState, SMOLLM2_GGUF, check, default_cache_dir};

/// The fetched SmolLM2 GGUF; fails loudly (never skips) when it is missing.
pub fn model_path() -> std::path::PathBuf {
    let dir = default_cache_dir();
    let state = check(&dir, &SMOLLM2_GGUF).expect("cache readable");
    assert_eq!(
        state,
        FileState::Present,
        "{} in {} is {state:?}: run `cargo run --release -- models fetch` first",
        SMOLLM2_GGUF.name,
        dir.display()
    );
    dir.join(SMOLLM2_GGUF.name)
}
