//! The shipped PPO policy loads and drives; a policy file that is not one is refused by name.

use ipc_schema::ScenarioKind;
use sim::learned::{ActorCritic, OBSERVATION_DIM, PolicyFileError, observe};
use sim::{BaselineKind, EpisodeKind, EpisodeSpec, World, WorldConfig};

fn temp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("sim-learned-{}-{name}", std::process::id()))
}

#[test]
fn the_shipped_policy_loads_round_trips_and_drives_every_scenario() {
    let net = ActorCritic::shipped().expect("the shipped policy loads");
    let path = temp("round-trip.safetensors");
    net.save(&path).expect("saved");
    assert_eq!(ActorCritic::load(&path).expect("loaded"), net);
    std::fs::remove_file(&path).ok();
    for scenario in [
        ScenarioKind::Intersection,
        ScenarioKind::Roundabout,
        ScenarioKind::Merge,
    ] {
        let kind = EpisodeKind {
            scenario,
            hv_count: 1,
            style: None,
        };
        let run = || {
            sim::run_baseline_episode(
                kind,
                BaselineKind::Ppo,
                9001,
                3,
                &WorldConfig::default(),
                false,
                false,
            )
            .expect("episode")
        };
        let (a, b) = (run(), run());
        assert_eq!(a.record, b.record, "{scenario}: the same episode twice");
        assert_eq!(a.record.policy, "ppo");
        assert!(
            a.record.metrics.av_speed_max_mps > 0.5,
            "{scenario}: the AV moved"
        );
    }
}

#[test]
fn observations_are_finite_and_scaled() {
    let kind = EpisodeKind {
        scenario: ScenarioKind::Roundabout,
        hv_count: 3,
        style: None,
    };
    let spec = EpisodeSpec::draw(kind, 5).expect("spec");
    let mut world = World::new(
        &spec,
        WorldConfig::default(),
        Box::new(sim::speech::ReferenceSpeech::default()),
    )
    .expect("world");
    let mut humans_seen = 0;
    for _ in 0..150 {
        let obs = observe(&world);
        assert_eq!(obs.len(), OBSERVATION_DIM);
        assert!(
            obs.iter().all(|x| x.is_finite() && x.abs() <= 2.0),
            "{obs:?}"
        );
        assert_eq!(obs[2..5].iter().sum::<f32>(), 1.0, "one scenario slot");
        humans_seen += obs[7] as i32;
        world.step(sim::AvCommand::Acceleration(0.5));
    }
    assert!(humans_seen > 0, "the opponent slot was filled at some step");
}

#[test]
fn a_file_that_is_not_a_policy_is_refused_by_name() {
    let garbage = temp("garbage.safetensors");
    std::fs::write(&garbage, b"not a safetensors file at all").expect("write");
    assert!(matches!(
        ActorCritic::load(&garbage),
        Err(PolicyFileError::Format(_))
    ));
    std::fs::remove_file(&garbage).ok();
    let missing = temp("missing.safetensors");
    let err = ActorCritic::load(&missing).expect_err("refused");
    assert!(err.to_string().contains("missing.safetensors"), "{err}");
    // A well-formed safetensors file for other features.
    let mut net = ActorCritic::shipped().expect("shipped");
    net.actor.layers[0].inputs -= 1;
    net.actor.layers[0]
        .weight
        .truncate(net.actor.layers[0].outputs * net.actor.layers[0].inputs);
    let wrong = temp("wrong-shape.safetensors");
    net.save(&wrong).expect("saved");
    let err = ActorCritic::load(&wrong).expect_err("refused");
    assert!(matches!(err, PolicyFileError::Tensor { .. }), "{err}");
    assert!(err.to_string().contains("actor.0.weight"), "{err}");
    std::fs::remove_file(&wrong).ok();
}
