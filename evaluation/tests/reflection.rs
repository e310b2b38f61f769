//! Training on parallel workers and reflection by replay, with the real Reasoner (the fetched
//! default models, deployment mode, the rule's eHMI sentences).

use evaluation::reflection::ReflectionSettings;
use evaluation::training_episode::{Driving, EpisodePlan, TrainingCells};
use evaluation::{TrainOptions, TrainWorker, train};
use ipc_schema::{EhmiSource, HumanPopulation, MetaAction, ScenarioKind, WeightChoice};
use memory_index::{MemoryStore, RetrievalConfig};
use reasoner::Reasoner;
use reasoner::loader::{ReasonerSpec, load_reasoner};
use sim::WorldConfig;

fn reasoner() -> Reasoner {
    load_reasoner(&ReasonerSpec {
        weights: WeightChoice::F32,
        ehmi: EhmiSource::Rule,
        ..ReasonerSpec::deployment()
    })
    .expect("the default models are installed: run `cargo run --release -- models fetch`")
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ar-reflection-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

#[test]
fn parallel_training_writes_the_same_memory_as_serial() {
    let options = TrainOptions {
        worlds: vec![
            (HumanPopulation::Reference, WorldConfig::default()),
            (
                HumanPopulation::Mixed,
                WorldConfig {
                    humans: HumanPopulation::Mixed,
                    ..WorldConfig::default()
                },
            ),
        ],
        ..TrainOptions::new(
            vec![ScenarioKind::Intersection, ScenarioKind::Roundabout],
            8,
            3,
        )
    };
    let dir = scratch("parallel");
    let mut memories = Vec::new();
    // Rounds after the first are driven by the Actor from the memory so far (three rounds).
    let mut workers: Vec<TrainWorker> = (0..2)
        .map(|_| TrainWorker::with_actor(reasoner(), reasoner()))
        .collect();
    for count in [1, 2] {
        let path = dir.join(format!("memory-{count}.sqlite"));
        let mut store = MemoryStore::open_or_create(&path, 384).expect("store");
        let mut order = Vec::new();
        let totals = train(&mut store, &mut workers[..count], &options, |p| {
            order.push((p.scenario, p.episode))
        })
        .expect("trains");
        assert_eq!(totals.outcomes.iter().sum::<u64>(), 16);
        // Progress comes in episode order whatever the workers.
        let mut sorted = order.clone();
        sorted.sort_by_key(|(s, e)| (*e, s.code()));
        assert_eq!(order, sorted);
        let memory = store.load(RetrievalConfig::default()).expect("load");
        memories.push((totals, memory));
    }
    let (serial_totals, serial) = &memories[0];
    let (parallel_totals, parallel) = &memories[1];
    assert_eq!(serial_totals, parallel_totals);
    assert!(serial.len() > 50, "{} records", serial.len());
    assert_eq!(serial.len(), parallel.len());
    for (a, b) in serial.records().iter().zip(parallel.records()) {
        assert_eq!(
            (
                a.id,
                a.block_style,
                a.features,
                &a.experience,
                a.action,
                &a.provenance
            ),
            (
                b.id,
                b.block_style,
                b.features,
                &b.experience,
                b.action,
                &b.provenance
            )
        );
    }
    // Every style and both populations were met in equal shares.
    let blocks: Vec<usize> = ipc_schema::DrivingStyle::ALL
        .iter()
        .map(|s| serial.block_len(ScenarioKind::Intersection, Some(*s)))
        .collect();
    assert!(blocks.iter().all(|n| *n > 0), "{blocks:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn reflection_corrects_an_imposed_decision_that_caused_a_collision() {
    let mut reasoner = reasoner();
    let cells = TrainingCells::new(
        ScenarioKind::Intersection,
        Some(&[1]),
        &[HumanPopulation::Reference],
    );
    let world = WorldConfig::default();
    let plan = |episode: u64, imposed: Vec<(usize, MetaAction)>, enabled: bool| EpisodePlan {
        scenario: ScenarioKind::Intersection,
        episode,
        run_seed: 11,
        cells: &cells,
        world: &world,
        // A decision a second: one imposed FASTER is a full second of acceleration.
        reason_every_steps: 10,
        reflection: ReflectionSettings {
            enabled,
            ..ReflectionSettings::default()
        },
        imposed,
        envelope: None,
    };
    // Find a decision of the Reasoner's that, taken as FASTER, ends in a collision.
    let mut found = None;
    'search: for episode in 0..60 {
        let own = plan(episode, Vec::new(), false)
            .train(&mut reasoner, Driving::Reasoner)
            .expect("episode");
        for (index, d) in own.decisions.iter().enumerate() {
            if d.candidate.is_none() || d.action == MetaAction::Faster {
                continue;
            }
            let imposed = plan(episode, vec![(index, MetaAction::Faster)], false)
                .train(&mut reasoner, Driving::Reasoner)
                .expect("imposed");
            if imposed.metrics.collision.is_some() {
                found = Some((episode, index));
                break 'search;
            }
        }
    }
    let (episode, index) = found.expect("some imposed FASTER collides in 60 episodes");
    let reflected = plan(episode, vec![(index, MetaAction::Faster)], true)
        .train(&mut reasoner, Driving::Reasoner)
        .expect("reflected");
    assert!(reflected.metrics.collision.is_some());
    assert!(reflected.reflected > 0 && reflected.replays >= 2 * reflected.reflected);
    let candidate = reflected.decisions[index]
        .candidate
        .map(|c| &reflected.candidates[c])
        .expect("the imposed decision made a candidate");
    let reflection = candidate
        .record
        .provenance
        .reflection
        .as_ref()
        .expect("the decision before the collision was reflected on");
    assert_eq!(reflection.original, MetaAction::Faster);
    assert_eq!(reflection.outcomes.len(), 3);
    assert!(reflection.outcomes[0].collision, "{reflection:?}");
    assert_ne!(
        candidate.record.action,
        MetaAction::Faster,
        "{reflection:?}"
    );
    let chosen = reflection
        .outcomes
        .iter()
        .find(|o| o.action == candidate.record.action)
        .expect("the chosen action's outcome");
    assert!(!chosen.collision, "{reflection:?}");
    // The replay of the chosen action is the episode the Reasoner drives with it there.
    let again = plan(episode, vec![(index, candidate.record.action)], false)
        .train(&mut reasoner, Driving::Reasoner)
        .expect("again");
    assert_eq!(again.metrics.collision.is_some(), chosen.collision);
    assert_eq!(again.metrics.time_to_exit_s, chosen.exit_time_s);
}
