//! The real all-MiniLM-L6-v2 (installed by `actor-reasoner models fetch`; missing files fail the
//! test run with that instruction).

use embedder::Embedder;
use model_fetch::{FileState, MINILM_FILES, check, default_cache_dir};

fn embedder() -> Embedder {
    let dir = default_cache_dir();
    for file in MINILM_FILES {
        let state = check(&dir, &file).expect("cache readable");
        assert_eq!(
            state,
            FileState::Present,
            "{} in {} is {state:?}: run `cargo run --release -- models fetch` first",
            file.name,
            dir.display()
        );
    }
    Embedder::load(&dir.join("all-MiniLM-L6-v2")).expect("embedder loads")
}

fn cosine(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[test]
fn embeddings_are_unit_384_d_and_batching_changes_nothing() {
    let e = embedder();
    assert_eq!(e.dim(), 384);
    let texts = [
        "I will yield",
        "The other driver is aggressive and said: I will go first. The AV displays: I will slow down.",
        "",
    ];
    let batch = e.embed(&texts).expect("embed");
    assert_eq!(batch.len(), 3);
    for (text, v) in texts.iter().zip(&batch) {
        assert_eq!(v.len(), 384);
        let norm: f32 = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-4, "{text:?}: norm {norm}");
        // Padding to the batch's longest must not move a sentence.
        let alone = e.embed_one(text).expect("embed");
        assert!(cosine(v, &alone) > 0.9999, "{text:?}");
    }
}

/// Reference values from an independent NumPy implementation of BERT + mean pooling on the
/// same files (weights read from the safetensors, HF `tokenizers` for the ids).
#[test]
fn matches_an_independent_implementation() {
    let e = embedder();
    let v = e.embed_one("I will yield").expect("embed");
    let expected = [
        -0.111_347_09f32,
        -0.008_325_37,
        -0.058_556_9,
        -0.000_804_59,
        -0.006_495_48,
    ];
    for (k, (a, b)) in v.iter().zip(expected).enumerate() {
        assert!((a - b).abs() < 1e-4, "component {k}: {a} vs {b}");
    }
    // The issue asked for "the other driver says he will yield" to rank closer to "I will slow
    // down and let you pass" than to "the vehicle accelerates hard". all-MiniLM-L6-v2 does the
    // opposite (0.118 against 0.307 in both implementations): it measures topic ("driver",
    // "vehicle") more than intent. Pinned here so that nobody builds intent on raw cosine.
    let v = e
        .embed(&[
            "the other driver says he will yield",
            "I will slow down and let you pass",
            "the vehicle accelerates hard",
        ])
        .expect("embed");
    let (near, far) = (cosine(&v[0], &v[1]), cosine(&v[0], &v[2]));
    assert!(
        (near - 0.1183).abs() < 1e-3 && (far - 0.3066).abs() < 1e-3,
        "{near} {far}"
    );
}

#[test]
fn a_missing_model_is_a_clear_error() {
    let err = Embedder::load(std::path::Path::new("/nonexistent/minilm")).expect_err("must fail");
    let text = err.to_string();
    assert!(
        text.contains("/nonexistent/minilm/config.json") && text.contains("models fetch"),
        "{text}"
    );
}

#[test]
fn a_cached_embedding_is_the_embedding() {
    let e = embedder();
    for text in ["after you", "I am not stopping", "after you"] {
        assert_eq!(
            e.embed_cached(text).expect("cached"),
            e.embed_one(text).expect("embed")
        );
    }
}
