//! The monitor's picture of a vehicle, fed with the JSON the bridge really sends (built from
//! simulated scenes), and the screen drawn from it.

use ipc_schema::mirror::{
    ActorCommandJson, BridgeHealthJson, JSON_SCHEMA_VERSION, ReasonerVerdictJson, SceneFrameJson,
};
use ipc_schema::{
    ActorCommand, DrivingStyle, HopStage, HvIntent, MetaAction, ReasonerVerdict, ScenarioKind,
    SceneFrame,
};
use monitor::state::{IngestError, Latency, Staleness, VehicleView};
use monitor::view::snapshot_text;
use sim::{AvCommand, EpisodeKind, EpisodeSpec, World, WorldConfig, episode_seed};
use std::time::{Duration, Instant};

/// A scene of a simulated intersection with three humans, a few seconds in.
fn simulated_scene() -> SceneFrame {
    let spec = EpisodeSpec::draw(
        EpisodeKind {
            scenario: ScenarioKind::Intersection,
            hv_count: 3,
            style: None,
        },
        episode_seed(7, 0),
    )
    .expect("spec");
    let mut world = World::new(
        &spec,
        WorldConfig::default(),
        Box::new(sim::speech::ReferenceSpeech::from_book(None)),
    )
    .expect("world");
    for _ in 0..20 {
        world.step(AvCommand::Meta(MetaAction::Idle));
    }
    let scenario = world_model::scenario::Scenario::get(ScenarioKind::Intersection);
    world_model::scene_of(&scenario, world.vehicles(), 20, 2.0)
}

fn json(value: &impl serde::Serialize) -> Vec<u8> {
    serde_json::to_vec(value).expect("JSON")
}

fn verdict_about(hv: u32, style: DrivingStyle) -> Vec<u8> {
    let mut verdict = ReasonerVerdict::new(
        20,
        hv,
        HvIntent::Rush,
        style,
        MetaAction::Slower,
        "After you",
    );
    verdict.header.stamp_ns = 5_000_000_000;
    json(&ReasonerVerdictJson::try_from(&verdict).expect("mirror"))
}

#[test]
fn a_simulated_scene_is_drawn_with_the_opponent_marked_and_its_inferred_style() {
    let scene = simulated_scene();
    let mut view = VehicleView::new("av1");
    let now = Instant::now();
    view.ingest(
        "av/av1/scene",
        &json(&SceneFrameJson::try_from(&scene).expect("mirror")),
        now,
    )
    .expect("scene taken");
    let opponent = view
        .opponent_id()
        .expect("an opponent in a 3-human intersection");
    assert_eq!(
        Some(opponent),
        world_model::select_opponent(&scene)
            .expect("scene")
            .map(|i| scene.others().expect("others")[i].vehicle_id),
        "the Actor's own rule"
    );
    view.ingest(
        "av/av1/verdict",
        &verdict_about(opponent, DrivingStyle::Aggressive),
        now,
    )
    .expect("verdict taken");
    let screen = snapshot_text(&view, &Staleness::default(), "test", now, 140, 44).expect("draw");
    assert!(screen.contains(" live "), "{screen}");
    assert!(screen.contains(&format!("◆ HV {opponent}")), "{screen}");
    assert!(screen.contains("◆ opponent"), "{screen}");
    assert!(screen.contains("style aggressive"), "{screen}");
    assert!(screen.contains("\"After you\""), "{screen}");
    assert!(screen.contains("intersection · scene #20"), "{screen}");
    assert_eq!(view.style_of(opponent), Some(DrivingStyle::Aggressive));
}

#[test]
fn silence_is_announced_and_the_last_state_kept() {
    let scene = simulated_scene();
    let mut view = VehicleView::new("av1");
    let then = Instant::now();
    view.ingest(
        "av/av1/scene",
        &json(&SceneFrameJson::try_from(&scene).expect("mirror")),
        then,
    )
    .expect("scene taken");
    let later = then + Duration::from_millis(3_200);
    let screen = snapshot_text(&view, &Staleness::default(), "test", later, 140, 44).expect("draw");
    assert!(screen.contains("NO DATA for 3.2 s"), "{screen}");
    assert!(screen.contains("STALE 3.2 s"), "{screen}");
    assert!(
        screen.contains("scene #20"),
        "the last scene is still drawn"
    );
    let fresh = snapshot_text(
        &view,
        &Staleness::default(),
        "test",
        then + Duration::from_millis(200),
        140,
        44,
    )
    .expect("draw");
    assert!(
        !fresh.contains("NO DATA") && !fresh.contains("STALE"),
        "{fresh}"
    );
}

#[test]
fn bad_messages_are_counted_and_change_nothing() {
    let scene = simulated_scene();
    let good = json(&SceneFrameJson::try_from(&scene).expect("mirror"));
    let mut view = VehicleView::new("av1");
    let now = Instant::now();
    view.ingest("av/av1/scene", &good, now).expect("scene");

    let mut too_many = SceneFrameJson::try_from(&scene).expect("mirror");
    while too_many.others.len() <= ipc_schema::MAX_OTHER_VEHICLES {
        too_many.others.push(too_many.others[0].clone());
    }
    too_many.header.sequence = 99;
    let mut future = SceneFrameJson::try_from(&scene).expect("mirror");
    future.schema_version = JSON_SCHEMA_VERSION + 1;
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("av/av1/scene", b"{not json".to_vec()),
        ("av/av1/scene", json(&too_many)),
        ("av/av1/scene", json(&future)),
        ("av/av1/verdict", good.clone()),
        ("av/av2/scene", good.clone()),
        ("av/av1/telemetry", good.clone()),
    ];
    for (key, payload) in &cases {
        assert!(view.ingest(key, payload, now).is_err(), "{key} refused");
    }
    assert!(matches!(
        view.ingest("av/av1/scene", &json(&future), now),
        Err(IngestError::SchemaVersion { found, .. }) if found == JSON_SCHEMA_VERSION + 1
    ));
    assert_eq!(view.refused, cases.len() as u64 + 1);
    assert_eq!(
        view.scene.as_ref().map(|s| s.message.header.sequence),
        Some(20),
        "the good scene is still the one shown"
    );
    assert!(view.verdicts.is_empty());
    let screen = snapshot_text(&view, &Staleness::default(), "test", now, 140, 44).expect("draw");
    assert!(
        screen.contains("no heartbeat from the bridge yet"),
        "{screen}"
    );
}

#[test]
fn latencies_come_from_the_hop_traces_and_ages_from_the_vehicle_clock() {
    let mut view = VehicleView::new("av1");
    let now = Instant::now();
    for (i, actor_us) in [40u64, 20, 30].iter().enumerate() {
        let mut command = ActorCommand::new(i as u64, MetaAction::Faster, DrivingStyle::General);
        let published = 1_000_000 + i as u64 * 10_000_000;
        command
            .header
            .trace
            .push(HopStage::ScenePublished, published);
        command
            .header
            .trace
            .push(HopStage::CommandPublished, published + actor_us * 1_000);
        let mirror = ActorCommandJson::try_from(&command).expect("mirror");
        view.ingest("av/av1/command", &json(&mirror), now)
            .expect("command");
    }
    let actor = &view.latencies[&Latency::Actor];
    assert_eq!(actor.samples_us(), vec![40, 20, 30]);
    assert_eq!(actor.p50_us(), Some(30));
    assert!(!view.latencies.contains_key(&Latency::Perception));

    // A verdict stamped 5 s on the vehicle clock, a heartbeat saying the clock is at 7 s.
    view.ingest(
        "av/av1/verdict",
        &verdict_about(101, DrivingStyle::General),
        now,
    )
    .expect("verdict");
    assert_eq!(
        view.vehicle_age(5_000_000_000, now),
        None,
        "no heartbeat yet"
    );
    let health = BridgeHealthJson {
        schema_version: JSON_SCHEMA_VERSION,
        monotonic_ns: 7_000_000_000,
        uptime_s: 7.0,
        topics: vec![],
        remote_instructions_accepted: 0,
        remote_instructions_refused: 0,
        actuation_lost: false,
    };
    view.ingest("av/av1/health", &json(&health), now)
        .expect("health");
    assert_eq!(
        view.vehicle_age(5_000_000_000, now + Duration::from_millis(500)),
        Some(Duration::from_millis(2_500))
    );
    let screen = snapshot_text(&view, &Staleness::default(), "test", now, 140, 44).expect("draw");
    assert!(screen.contains("HV 101  2.0 s ago"), "{screen}");
}
