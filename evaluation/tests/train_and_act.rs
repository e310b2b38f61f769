//! Training a memory with the real Reasoner (default model), resuming it, and driving with the
//! Actor-Reasoner from it. Kept short: few episodes, a Reasoner call every few seconds.

use evaluation::{ActorReasoner, ReasonerLatency, TrainOptions, TrainWorker, Variant, train};
use intent::Understanding;
use ipc_schema::ScenarioKind;
use llm::Llm;
use memory_index::{MemoryStore, RetrievalConfig};
use model_fetch::{SMOLLM2_GGUF, default_cache_dir};
use reasoner::ObserverConfig;
use reasoner::{Reasoner, ReasonerConfig, ReasonerMode};
use sim::{EpisodeKind, EpisodeSpec, RunOptions, WorldConfig, episode_seed};

fn reasoner(mode: ReasonerMode) -> Reasoner {
    let dir = default_cache_dir();
    let llm = Llm::load(&dir.join(SMOLLM2_GGUF.name))
        .expect("the default model is installed: run `cargo run --release -- models fetch`");
    let understanding = Understanding::load_default(&dir, None)
        .expect("the embedder is installed: run `cargo run --release -- models fetch`");
    Reasoner::new(
        llm,
        Some(understanding),
        ReasonerConfig {
            mode,
            ..ReasonerConfig::default()
        },
        ObserverConfig::default(),
    )
    .expect("prefix")
}

fn options(episodes: u64) -> TrainOptions {
    TrainOptions {
        reason_every_steps: 30,
        hv_counts: Some(vec![1]),
        actor_rounds: 0,
        // Training mode asks the model for its reasoning (seconds a call): no replays here
        // (tests/reflection.rs replays in deployment mode).
        reflection: evaluation::reflection::ReflectionSettings {
            enabled: false,
            ..Default::default()
        },
        ..TrainOptions::new(vec![ScenarioKind::Merge], episodes, 5)
    }
}

fn episodes_in(store: &MemoryStore) -> Vec<u64> {
    let memory = store.load(RetrievalConfig::default()).expect("load");
    let mut seeds: Vec<u64> = memory
        .records()
        .iter()
        .map(|r| r.provenance.episode_seed)
        .collect();
    seeds.sort();
    seeds.dedup();
    seeds
}

#[test]
fn training_resumes_without_losing_or_duplicating_and_the_actor_drives_from_it() {
    let dir = std::env::temp_dir().join(format!("ar-train-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("tmp");
    let path = dir.join("memory.sqlite");
    let mut trainer = [TrainWorker::new(reasoner(ReasonerMode::Training))];

    let mut store = MemoryStore::open_or_create(&path, 384).expect("store");
    let mut seen = Vec::new();
    train(&mut store, &mut trainer, &options(1), |p| {
        seen.push(p.clone())
    })
    .expect("trains");
    assert_eq!(seen.len(), 1);
    assert!(
        seen[0].last.decisions > 0,
        "the Reasoner decided: {:?}",
        seen[0].last
    );
    let after_one = store.count().expect("count");
    let records_first: Vec<_> = store
        .load(RetrievalConfig::default())
        .expect("load")
        .records()
        .iter()
        .map(|r| (r.provenance.episode_seed, r.provenance.step, r.action))
        .collect();

    // Resume: only the second episode runs.
    let mut seen = Vec::new();
    train(&mut store, &mut trainer, &options(2), |p| {
        seen.push(p.clone())
    })
    .expect("resumes");
    assert_eq!(seen.len(), 1, "one new episode");
    assert_eq!(seen[0].resumed_from, 1);
    assert_eq!(seen[0].episode, 1);
    let memory = store.load(RetrievalConfig::default()).expect("load");
    for r in &records_first {
        let n = memory
            .records()
            .iter()
            .filter(|m| (m.provenance.episode_seed, m.provenance.step, m.action) == *r)
            .count();
        assert_eq!(n, 1, "record {r:?} kept exactly once");
    }
    assert!(memory.len() as u64 >= after_one);

    // A run that wrote its records but died before its progress file: the records say so.
    std::fs::remove_file(evaluation::train::progress_path(&path)).expect("progress file");
    let written = episodes_in(&store);
    let mut seen = Vec::new();
    train(&mut store, &mut trainer, &options(2), |p| {
        seen.push(p.clone())
    })
    .expect("resumes");
    let expected_rerun = 2 - written
        .iter()
        .filter(|s| [episode_seed(5, 0), episode_seed(5, 1)].contains(s))
        .count();
    // Only episodes without records in the file (a prefix) can run again.
    assert!(
        seen.len() <= expected_rerun,
        "{} episodes re-ran",
        seen.len()
    );

    // A different seed on the same file is refused with a clear message.
    let mut other = options(2);
    other.seed = 6;
    let e = train(&mut store, &mut trainer, &other, |_| {}).expect_err("seed mismatch");
    assert!(e.to_string().contains("--seed 5"), "{e}");

    // The Actor-Reasoner drives from the memory with verdicts landing late.
    let memory = store.load(RetrievalConfig::default()).expect("load");
    let mut deployed = reasoner(ReasonerMode::Deployment);
    let latency_s = 0.8;
    let mut policy = ActorReasoner::new(
        &memory,
        &mut deployed,
        Variant::Full,
        ReasonerLatency::FixedS(latency_s),
    );
    let spec = EpisodeSpec::draw(
        EpisodeKind {
            scenario: ScenarioKind::Merge,
            hv_count: 1,
            style: None,
        },
        episode_seed(5, 0),
    )
    .expect("spec");
    let run = sim::run_episode(
        &spec,
        0,
        1,
        &mut policy,
        RunOptions {
            on_step: None,
            config: &WorldConfig::default(),
            full_length: false,
            record_trajectory: false,
            speech: Box::new(sim::speech::ReferenceSpeech::default()),
        },
    )
    .expect("episode");
    assert_eq!(run.record.policy, "actor-reasoner");
    let stats = &policy.stats;
    assert!(
        stats.retrievals > 0 && stats.reasoner_calls > 0,
        "{stats:?}"
    );
    assert_eq!(stats.retrievals, stats.retrieval_ns.len() as u64);
    // No verdict is visible before the first one could have been computed and delivered.
    let first_landing = stats
        .verdicts
        .first()
        .map(|v| v.0)
        .expect("a verdict landed");
    assert!(
        first_landing >= latency_s - 1e-9,
        "landed at {first_landing}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
