//! Perception against ground truth: every vehicle of simulated episodes broadcast as an
//! encoded CAM, decoded, tracked on the map; the scene perception builds must match the one
//! the simulator itself computes (routes, arc lengths, conflicts), to CAM resolution.

use ar_perception::tracks::{Perception, PerceptionSettings};
use ar_world::cam_of;
use ipc_schema::ScenarioKind;
use sim::{AvCommand, EpisodeKind, EpisodeSpec, World, WorldConfig, episode_seed};
use stack::config::MapOrigin;
use stack::config::{GateLimits, HeaderMode};
use v2v::geo::LocalFrame;
use v2v::{Packet, PacketGate};

const BASE: u32 = 100;

fn check_episode(scenario: ScenarioKind, hvs: usize, seed: u64) -> usize {
    let spec = EpisodeSpec::draw(
        EpisodeKind {
            scenario,
            hv_count: hvs,
            style: None,
        },
        episode_seed(seed, 0),
    )
    .expect("spec");
    let config = WorldConfig::default();
    let mut world = World::new(
        &spec,
        config.clone(),
        Box::new(sim::speech::ReferenceSpeech::from_book(None)),
    )
    .expect("world");
    let frame = LocalFrame::new(MapOrigin::default()).expect("frame");
    let mut perception = Perception::new(
        PerceptionSettings {
            scenario,
            ego_station_id: BASE,
            ego_speed_limit_mps: config.av_speed_limit_mps,
            road_speed_limit_mps: 10.0,
            track_timeout_ns: 1_000_000_000,
        },
        frame,
    );
    let mut gate = PacketGate::new(
        GateLimits {
            // Simulated time runs faster than the clock here: no age check.
            max_cam_age_ms: u64::MAX / 4,
            ..GateLimits::default()
        },
        HeaderMode::Auto,
    );
    let mut compared = 0;
    for step in 0..60u64 {
        let now_ns = step * 100_000_000;
        let its_ms = 700_000_000_000 + step * 100;
        for index in 0..world.vehicles().len() {
            if !world.vehicles()[index].active {
                continue;
            }
            let id = BASE + world.vehicles()[index].id;
            let report = cam_of(&world, index, id, &frame, its_ms, step % 5 == 0);
            let bytes = v2v::cam::encode(&report).expect("encode");
            match gate.admit(&bytes, its_ms) {
                Ok(Packet::Cam {
                    report: decoded, ..
                }) => perception.ingest(&decoded, now_ns, 0).expect("on the map"),
                other => panic!("step {step}: {other:?}"),
            }
        }
        let truth = world.scene_frame(step);
        let seen = perception.scene(now_ns, step).expect("ego tracked");
        assert_eq!(
            seen.ego.route, truth.ego.route,
            "{scenario} step {step}: ego route"
        );
        assert!((seen.ego.arc_length_m - truth.ego.arc_length_m).abs() < 0.05);
        let truth_others = truth.others().expect("others");
        let seen_others = seen.others().expect("others");
        assert_eq!(
            seen_others.len(),
            truth_others.len(),
            "{scenario} step {step}"
        );
        for (t, tc) in truth_others
            .iter()
            .zip(truth.conflicts().expect("conflicts"))
        {
            let (i, s) = seen_others
                .iter()
                .enumerate()
                .find(|(_, s)| s.vehicle_id == BASE + t.vehicle_id)
                .expect("the same human");
            assert_eq!(
                s.route.as_str().ok(),
                t.route.as_str().ok(),
                "{scenario} step {step}: route of human {}",
                t.vehicle_id
            );
            assert!((s.arc_length_m - t.arc_length_m).abs() < 0.05);
            assert!((s.speed_mps - t.speed_mps).abs() < 0.01);
            let sc = &seen.conflicts().expect("conflicts")[i];
            assert_eq!(
                sc.kind().ok(),
                tc.kind().ok(),
                "{scenario} step {step}: conflict"
            );
            assert!(
                (sc.ego_distance_to_conflict_m - tc.ego_distance_to_conflict_m).abs() < 0.1,
                "{scenario} step {step}"
            );
            compared += 1;
        }
        world.step(AvCommand::Meta(ipc_schema::MetaAction::Idle));
    }
    compared
}

#[test]
fn perceived_scenes_match_the_simulators_own() {
    let mut compared = 0;
    for (scenario, hvs) in [
        (ScenarioKind::Intersection, 3),
        (ScenarioKind::Roundabout, 1),
        (ScenarioKind::Merge, 1),
    ] {
        for seed in 1..=4 {
            compared += check_episode(scenario, hvs, seed);
        }
    }
    assert!(compared > 500, "{compared} human states compared");
}

#[test]
fn a_dead_reckoned_track_is_as_old_as_its_last_cam() {
    let spec = EpisodeSpec::draw(
        EpisodeKind {
            scenario: ScenarioKind::Intersection,
            hv_count: 1,
            style: None,
        },
        episode_seed(7, 0),
    )
    .expect("spec");
    let world = World::new(
        &spec,
        WorldConfig::default(),
        Box::new(sim::speech::ReferenceSpeech::from_book(None)),
    )
    .expect("world");
    let frame = LocalFrame::new(MapOrigin::default()).expect("frame");
    let mut perception = intersection_perception(frame);
    let ms = 1_000_000;
    // The ego's CAM arrives 20 ms after it was generated, the human's 300 ms after.
    for (index, age_ns) in [(0, 20 * ms), (1, 300 * ms)] {
        let id = BASE + world.vehicles()[index].id;
        let report = cam_of(&world, index, id, &frame, 700_000_000_000, true);
        perception
            .ingest(&report, 1_000 * ms, age_ns)
            .expect("on the map");
    }
    // Half a second of dead reckoning later the scene is fresh, its data is not.
    let scene = perception.scene(1_500 * ms, 1).expect("ego tracked");
    assert_eq!(scene.header.stamp_ns, 1_500 * ms);
    assert_eq!(scene.ego.data_age_ns(1_500 * ms), Some(520 * ms));
    let human = scene.others().expect("others")[0];
    assert_eq!(human.data_age_ns(1_500 * ms), Some(800 * ms));
}

/// A CAM of `station` at arc length `s_m` of `route`, driving at `speed_mps`.
fn cam_on_route(
    frame: &LocalFrame,
    station: u32,
    route: &world_model::scenario::Route,
    s_m: f64,
    speed_mps: f64,
) -> v2v::cam::CamReport {
    let pose = route.path.pose_at(s_m);
    let (latitude_deg, longitude_deg) = frame.to_wgs84(pose.position.x, pose.position.y);
    v2v::cam::CamReport {
        station_id: station,
        station_type: v2v::cam::STATION_TYPE_PASSENGER_CAR,
        generation_delta_time_ms: 0,
        latitude_deg,
        longitude_deg,
        heading_deg: Some(v2v::geo::etsi_heading_deg(pose.heading_rad)),
        speed_mps: Some(speed_mps),
        longitudinal_accel_mps2: Some(0.0),
        length_m: 4.0,
        width_m: 2.0,
        turn_signal: Some(match route.turn {
            world_model::scenario::Turn::Straight => v2v::cam::TurnSignal::None,
            world_model::scenario::Turn::Left => v2v::cam::TurnSignal::Left,
            world_model::scenario::Turn::Right => v2v::cam::TurnSignal::Right,
        }),
    }
}

fn intersection_perception(frame: LocalFrame) -> Perception {
    Perception::new(
        PerceptionSettings {
            scenario: ScenarioKind::Intersection,
            ego_station_id: BASE,
            ego_speed_limit_mps: 8.0,
            road_speed_limit_mps: 10.0,
            track_timeout_ns: 1_000_000_000,
        },
        frame,
    )
}

#[test]
fn forged_cams_of_a_tracked_station_are_implausible() {
    use ar_perception::tracks::TrackError;
    let scenario = world_model::scenario::Scenario::get(ScenarioKind::Intersection);
    let frame = LocalFrame::new(MapOrigin::default()).expect("frame");
    let mut perception = intersection_perception(frame);
    let route = &scenario.routes[0];
    let ms = 1_000_000;
    // The real vehicle: 8 m/s, a CAM every 100 ms.
    for step in 0..5u64 {
        let s_m = 10.0 + 0.8 * step as f64;
        let cam = cam_on_route(&frame, 101, route, s_m, 8.0);
        perception
            .ingest(&cam, 1_000 * ms + step * 100 * ms, 0)
            .expect("a real vehicle's CAMs are plausible");
    }
    let at = 1_500 * ms;
    let implausible = |result: Result<(), TrackError>| {
        matches!(result, Err(TrackError::Implausible { station: 101, .. }))
    };
    // A hijack: the station's CAM 25 m further on.
    let forged = cam_on_route(&frame, 101, route, 39.0, 8.0);
    assert!(implausible(perception.ingest(&forged, at, 0)));
    // A recording replayed one generationDeltaTime wrap (65.5 s) later: where it was then.
    let replayed = cam_on_route(&frame, 101, route, 1.0, 8.0);
    assert!(implausible(perception.ingest(&replayed, at, 0)));
    // Speeds no car drives, or changes no car makes in 100 ms.
    let rocket = cam_on_route(&frame, 101, route, 14.0, 120.0);
    assert!(implausible(perception.ingest(&rocket, at, 0)));
    let stopped_dead = cam_on_route(&frame, 101, route, 14.0, 0.0);
    assert!(implausible(perception.ingest(&stopped_dead, at, 0)));
    // The real vehicle's next CAM still counts.
    let real = cam_on_route(&frame, 101, route, 14.0, 8.0);
    perception.ingest(&real, at, 0).expect("the real vehicle");
}

#[test]
fn sixteen_phantoms_with_lower_station_ids_do_not_hide_the_real_opponent() {
    let scenario = world_model::scenario::Scenario::get(ScenarioKind::Intersection);
    let frame = LocalFrame::new(MapOrigin::default()).expect("frame");
    let mut perception = intersection_perception(frame);
    let now = 1_000_000_000;
    let world = World::new(
        &EpisodeSpec::draw(
            EpisodeKind {
                scenario: ScenarioKind::Intersection,
                hv_count: 1,
                style: None,
            },
            episode_seed(3, 0),
        )
        .expect("spec"),
        WorldConfig::default(),
        Box::new(sim::speech::ReferenceSpeech::from_book(None)),
    )
    .expect("world");
    // The ego and the real human, as the simulator places them.
    for index in 0..2 {
        let id = BASE + world.vehicles()[index].id;
        let cam = cam_of(&world, index, id, &frame, 700_000_000_000, true);
        perception.ingest(&cam, now, 0).expect("on the map");
    }
    let real = BASE + world.vehicles()[1].id;
    let truth = world.scene_frame(0);
    let (_, opponent) = world_model::opponent_of(&truth).expect("the real encounter");
    assert_eq!(BASE + opponent, real);
    // Sixteen invented vehicles, station ids below every real one, all past the junction.
    for phantom in 0..16u32 {
        let route = &scenario.routes[phantom as usize % scenario.routes.len()];
        let s_m = route.path.length_m() - 2.0 - f64::from(phantom);
        let cam = cam_on_route(&frame, phantom + 1, route, s_m, 5.0);
        perception.ingest(&cam, now, 0).expect("on the map");
    }
    let scene = perception.scene(now, 1).expect("ego tracked");
    let others = scene.others().expect("others");
    assert_eq!(others.len(), ipc_schema::MAX_OTHER_VEHICLES, "a full frame");
    assert!(
        others.iter().any(|o| o.vehicle_id == real),
        "the real human was dropped for phantoms"
    );
    let (_, seen_opponent) = world_model::opponent_of(&scene).expect("an opponent");
    assert_eq!(seen_opponent, real);
}
