//! The world as a whole: determinism, collisions, scene frames, bad input.

use ipc_schema::{ConflictKind, DrivingStyle, MetaAction, ScenarioKind};
use sim::speech::{ReferenceSpeech, Silent};
use sim::world::{SimError, VehicleSpec};
use sim::{AvCommand, BaselineKind, EpisodeKind, EpisodeSpec, World, WorldConfig};

fn run(kind: EpisodeKind, policy: BaselineKind, run_seed: u64, episode: u64) -> (String, String) {
    let out = sim::run_baseline_episode(
        kind,
        policy,
        run_seed,
        episode,
        &WorldConfig::default(),
        false,
        true,
    )
    .expect("run");
    (
        serde_json::to_string(&out.record).expect("json"),
        serde_json::to_string(&out.trajectory).expect("json"),
    )
}

#[test]
fn episodes_are_bit_for_bit_deterministic_for_a_seed() {
    for scenario in ScenarioKind::ALL {
        for policy in BaselineKind::ALL {
            let kind = EpisodeKind {
                scenario: *scenario,
                hv_count: 1,
                style: None,
            };
            for episode in 0..5 {
                assert_eq!(run(kind, policy, 9, episode), run(kind, policy, 9, episode));
            }
            // A different seed gives a different episode.
            assert_ne!(run(kind, policy, 9, 0).1, run(kind, policy, 10, 0).1);
        }
    }
    let three = EpisodeKind {
        scenario: ScenarioKind::Intersection,
        hv_count: 3,
        style: None,
    };
    assert_eq!(
        run(three, BaselineKind::Idm, 4, 2),
        run(three, BaselineKind::Idm, 4, 2)
    );
}

#[test]
fn drawn_episodes_follow_the_reference_distribution() {
    for episode in 0..200 {
        let spec = EpisodeSpec::draw(
            EpisodeKind {
                scenario: ScenarioKind::Intersection,
                hv_count: 3,
                style: None,
            },
            episode,
        )
        .expect("spec");
        assert_eq!(spec.hvs.len(), 3);
        let mut entries: Vec<char> = std::iter::once(&spec.av)
            .chain(spec.hvs.iter().map(|(v, _)| v))
            .map(|v| {
                assert!((6.0..9.0).contains(&v.start_speed_mps));
                // 60..90 m from the centre on 100 m arms.
                assert!((10.0..=40.0).contains(&v.start_s_m), "{}", v.start_s_m);
                v.route.chars().next().expect("route name")
            })
            .collect();
        entries.sort_unstable();
        entries.dedup();
        assert_eq!(entries.len(), 4, "every vehicle on its own arm");
    }
    let err = EpisodeSpec::draw(
        EpisodeKind {
            scenario: ScenarioKind::Merge,
            hv_count: 4,
            style: None,
        },
        1,
    );
    assert!(err.is_err());
}

#[test]
fn several_humans_enter_the_roundabout_at_random_times_and_the_merge_as_a_platoon() {
    for episode in 0..100 {
        let draw = |scenario, hv_count| {
            EpisodeSpec::draw(
                EpisodeKind {
                    scenario,
                    hv_count,
                    style: None,
                },
                episode,
            )
            .expect("spec")
        };
        let ring = draw(ScenarioKind::Roundabout, 3);
        let entry = |v: &VehicleSpec| v.route.split('-').next().expect("entry").to_string();
        assert!(
            ring.hvs.iter().all(|(v, _)| entry(v) != entry(&ring.av)),
            "the humans come from the other entry"
        );
        assert_eq!(ring.av.enter_after_s, 0.0);
        let entries: Vec<f64> = ring.hvs.iter().map(|(v, _)| v.enter_after_s).collect();
        assert!(entries[0] < 3.0, "{entries:?}");
        assert!(
            entries
                .windows(2)
                .all(|w| w[1] - w[0] >= 1.5 && w[1] - w[0] < 4.0),
            "one after another: {entries:?}"
        );
        // One human: no entry delay, the same episodes as before.
        assert!(draw(ScenarioKind::Roundabout, 1).hvs[0].0.enter_after_s == 0.0);

        let merge = draw(ScenarioKind::Merge, 3);
        assert_eq!(merge.av.route, "ramp");
        let starts: Vec<f64> = merge.hvs.iter().map(|(v, _)| v.start_s_m).collect();
        assert!(merge.hvs.iter().all(|(v, _)| v.route == "main"));
        assert!(
            starts
                .windows(2)
                .all(|w| w[0] - w[1] >= 4.0 + 6.0 * 1.0 - 1e-9),
            "a platoon front first, at least a vehicle length and 1 s apart: {starts:?}"
        );
        assert!(starts.iter().all(|s| *s >= 0.0));
    }
}

#[test]
fn a_vehicle_is_nowhere_until_it_enters() {
    let mut spec = spec("n2-straight", 10.0, "w2-straight", 20.0);
    spec.hvs[0].0.enter_after_s = 1.0;
    let mut world = World::new(&spec, WorldConfig::default(), Box::new(Silent)).expect("world");
    assert!(!world.vehicles()[1].active);
    assert!(world.scene_frame(0).others().expect("others").is_empty());
    for _ in 0..9 {
        world.step(AvCommand::Meta(MetaAction::Idle));
        assert!(!world.vehicles()[1].active);
    }
    world.step(AvCommand::Meta(MetaAction::Idle));
    assert!(world.vehicles()[1].active, "entered at 1.0 s");
    assert_eq!(world.vehicles()[1].s_m, 20.0);
}

fn spec(av_route: &str, av_s: f64, hv_route: &str, hv_s: f64) -> EpisodeSpec {
    EpisodeSpec {
        scenario: ScenarioKind::Intersection,
        seed: 1,
        av: VehicleSpec {
            route: av_route.into(),
            start_s_m: av_s,
            start_speed_mps: 0.0,
            enter_after_s: 0.0,
            script: None,
        },
        hvs: vec![(
            VehicleSpec {
                route: hv_route.into(),
                start_s_m: hv_s,
                start_speed_mps: 0.0,
                enter_after_s: 0.0,
                script: None,
            },
            DrivingStyle::General,
        )],
    }
}

#[test]
fn collisions_are_detected_on_overlap_and_not_on_near_miss() {
    // n2-straight crosses w2-straight at (-2.5, -2.5), 102.5 m and 97.5 m along the routes.
    let config = WorldConfig::default();
    // Both centred on the conflict point: overlap.
    let mut world = World::new(
        &spec("n2-straight", 102.5, "w2-straight", 97.5),
        config.clone(),
        Box::new(Silent),
    )
    .expect("world");
    world.step(AvCommand::Meta(MetaAction::Idle));
    assert_eq!(world.new_collisions().len(), 1);
    // The human's nose 0.5 m short of the AV's side (AV half-width 1 m, HV half-length 2 m):
    // a near miss.
    let mut world = World::new(
        &spec("n2-straight", 102.5, "w2-straight", 97.5 - 3.5),
        config.clone(),
        Box::new(Silent),
    )
    .expect("world");
    world.step(AvCommand::Meta(MetaAction::Idle));
    assert!(world.new_collisions().is_empty());
    // ...and 0.5 m into it: a collision.
    let mut world = World::new(
        &spec("n2-straight", 102.5, "w2-straight", 97.5 - 2.5),
        config,
        Box::new(Silent),
    )
    .expect("world");
    world.step(AvCommand::Meta(MetaAction::Idle));
    assert_eq!(world.new_collisions().len(), 1);
}

#[test]
fn scene_frames_carry_conflict_data() {
    let world = World::new(
        &spec("n2-straight", 80.0, "w2-straight", 85.0),
        WorldConfig::default(),
        Box::new(Silent),
    )
    .expect("world");
    let scene = world.scene_frame(7);
    assert_eq!(scene.header.sequence, 7);
    assert_eq!(
        scene.scenario().expect("scenario"),
        ScenarioKind::Intersection
    );
    let others = scene.others().expect("others");
    assert_eq!(others.len(), 1);
    let conflict = scene.conflicts().expect("conflicts")[0];
    assert_eq!(conflict.kind().expect("kind"), ConflictKind::Crossing);
    assert!((conflict.ego_distance_to_conflict_m - 22.5).abs() < 1e-9);
    assert!((conflict.other_distance_to_conflict_m - 12.5).abs() < 1e-9);
    // Both stand still: neither ever arrives.
    assert_eq!(conflict.ego_ttcp_s, ipc_schema::TTCP_NEVER_S);
    assert!(
        (scene.ego.position_x_m + 2.5).abs() < 1e-9 && (scene.ego.position_y_m - 20.0).abs() < 1e-9
    );
    assert_eq!(scene.ego.route.as_str().expect("route"), "n2-straight");
}

#[test]
fn bad_specs_are_clear_errors() {
    let mut bad = spec("n2-straight", 10.0, "w2-straight", 10.0);
    bad.av.route = "nowhere".into();
    match World::new(&bad, WorldConfig::default(), Box::new(Silent)) {
        Err(SimError::UnknownRoute { route, .. }) => assert_eq!(route, "nowhere"),
        other => panic!("expected UnknownRoute, got {:?}", other.err()),
    }
    let mut bad = spec("n2-straight", 10.0, "w2-straight", 10.0);
    bad.hvs[0].0.start_speed_mps = f64::NAN;
    assert!(matches!(
        World::new(&bad, WorldConfig::default(), Box::new(Silent)),
        Err(SimError::BadInitialState { vehicle: 1, .. })
    ));
}

#[test]
fn humans_speak_by_the_reference_rule() {
    // A general human standing 17.5 m before its conflict point with the AV 19 m away (inside
    // its 28 m braking distance): it keeps standing and says it yields.
    let mut world = World::new(
        &spec("n2-straight", 95.0, "w2-straight", 80.0),
        WorldConfig::default(),
        Box::new(ReferenceSpeech::default()),
    )
    .expect("world");
    world.step(AvCommand::Meta(MetaAction::Idle));
    let said: Vec<_> = world.new_instructions().to_vec();
    assert_eq!(said.len(), 1);
    assert_eq!(said[0].intent, ipc_schema::HvIntent::Yield);
    assert!(sim::speech::REFERENCE_YIELD_PHRASES.contains(&said[0].text.as_str()));
}

/// The `guard` baseline (the kinematic guard around a constant cruise) and the guard's
/// counts: it drives the reference's one-human episodes without a collision, and it is the
/// guard doing it (a constant cruise alone collides).
#[test]
fn the_guard_around_a_cruise_drives_safely_and_counts_what_it_changed() {
    use sim::policy::GuardedCruise;
    for scenario in ScenarioKind::ALL {
        let kind = EpisodeKind {
            scenario: *scenario,
            hv_count: 1,
            style: None,
        };
        let (mut successes, mut naive_collisions) = (0, 0);
        for episode in 0..100 {
            let guarded = sim::run_baseline_episode(
                kind,
                BaselineKind::Guard,
                21,
                episode,
                &WorldConfig::default(),
                false,
                false,
            )
            .expect("guard episode");
            assert!(
                guarded.record.metrics.collision.is_none(),
                "{scenario} {episode}"
            );
            successes += usize::from(guarded.record.metrics.success);
            let naive = sim::run_baseline_episode(
                kind,
                BaselineKind::Naive,
                21,
                episode,
                &WorldConfig::default(),
                false,
                false,
            )
            .expect("naive episode");
            naive_collisions += usize::from(naive.record.metrics.collision.is_some());
        }
        assert!(successes >= 95, "{scenario}: {successes} of 100");
        assert!(
            naive_collisions > 0,
            "{scenario}: the cruise alone never collided"
        );
    }
    // Its overrides are counted by kind, and it only ever changes the cruise's action.
    let spec = EpisodeSpec::draw(
        EpisodeKind {
            scenario: ScenarioKind::Intersection,
            hv_count: 1,
            style: Some(DrivingStyle::Aggressive),
        },
        3,
    )
    .expect("spec");
    let mut policy = GuardedCruise::default();
    sim::run_episode(
        &spec,
        0,
        1,
        &mut policy,
        sim::RunOptions::plain(&WorldConfig::default()),
    )
    .expect("episode");
    assert!(policy.steps > 0);
    assert!(
        policy.overrides.iter().sum::<u64>() > 0,
        "{:?}",
        policy.overrides
    );
    assert!(policy.overrides.iter().sum::<u64>() <= policy.steps);
}
