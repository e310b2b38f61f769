//! PPO on a tiny budget: it trains, what it writes is what the simulator acts with, and the
//! plain-Rust network the simulator runs is the network candle differentiated.

use candle_core::{Device, Tensor};
use ipc_schema::ScenarioKind;
use ppo::{PpoSettings, net::TrainedNet, train};
use sim::learned::{ActorCritic, OBSERVATION_DIM};
use sim::{EpisodeKind, WorldConfig};

fn tiny() -> PpoSettings {
    PpoSettings {
        iterations: 3,
        episodes_per_iteration: 16,
        minibatch: 256,
        ..PpoSettings::default()
    }
}

#[test]
fn a_tiny_training_run_gives_a_policy_that_drives_and_round_trips() {
    let mut seen = Vec::new();
    let trained = train(&tiny(), &mut |r| seen.push(r.iteration)).expect("training runs");
    assert_eq!(seen, vec![0, 1, 2]);
    assert_eq!(trained.curve.len(), 3);
    for r in &trained.curve {
        assert!(
            r.transitions > 16,
            "iteration {} kept {} steps",
            r.iteration,
            r.transitions
        );
        assert!(r.policy_loss.is_finite() && r.value_loss.is_finite());
        // Three actions: entropy of at most ln 3, and some left after three iterations.
        assert!(
            r.entropy > 0.3 && r.entropy <= 3f32.ln() + 1e-4,
            "entropy {}",
            r.entropy
        );
    }
    let dir = std::env::temp_dir().join(format!("ppo-smoke-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("ppo.safetensors");
    trained.policy.save(&path).expect("saved");
    let loaded = ActorCritic::load(&path).expect("loaded");
    assert_eq!(loaded, trained.policy);
    let kind = EpisodeKind {
        scenario: ScenarioKind::Merge,
        hv_count: 2,
        style: None,
    };
    let records = ppo::evaluate(&loaded, kind, &WorldConfig::default(), 9001, 4).expect("runs");
    assert_eq!(records.len(), 4);
    assert!(
        records
            .iter()
            .all(|r| r.policy == "ppo" && r.metrics.steps > 0)
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_simulators_network_computes_what_candle_trained() {
    let net = TrainedNet::new(32).expect("net");
    let plain = net.to_plain().expect("plain");
    let observations: Vec<[f32; OBSERVATION_DIM]> = (0..5)
        .map(|k| std::array::from_fn(|i| ((i * 7 + k * 3) % 11) as f32 / 5.0 - 1.0))
        .collect();
    let flat: Vec<f32> = observations.iter().flatten().copied().collect();
    let batch = Tensor::from_vec(flat, (5, OBSERVATION_DIM), &Device::Cpu).expect("tensor");
    let (logits, values) = net.forward(&batch).expect("forward");
    let logits: Vec<Vec<f32>> = logits.to_vec2().expect("logits");
    let values: Vec<f32> = values.to_vec1().expect("values");
    for (k, obs) in observations.iter().enumerate() {
        for (a, b) in plain.logits(obs).iter().zip(&logits[k]) {
            assert!((a - b).abs() < 1e-5, "logit {a} vs {b}");
        }
        assert!((plain.value(obs) - values[k]).abs() < 1e-5);
    }
}

#[test]
fn training_refuses_an_evaluation_seed_and_a_zero_budget() {
    let err = train(
        &PpoSettings {
            seed: 9001,
            ..tiny()
        },
        &mut |_| {},
    )
    .err()
    .expect("refused");
    assert!(err.to_string().contains("seeds below 100"), "{err}");
    let err = train(
        &PpoSettings {
            episodes_per_iteration: 0,
            ..tiny()
        },
        &mut |_| {},
    )
    .err()
    .expect("refused");
    assert!(err.to_string().contains("at least 1"), "{err}");
}
