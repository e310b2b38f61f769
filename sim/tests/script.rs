//! Scripted encounters in the world: the shipped field case is carried out as written.

use ipc_schema::HvIntent;
use sim::script::Encounter;
use sim::{AvCommand, World, WorldConfig};
use std::path::Path;

fn field_case() -> Encounter {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/encounters/field-case.toml");
    Encounter::load(&path).expect("the shipped field case loads")
}

#[test]
fn the_field_case_human_stops_at_its_line_and_speaks_at_15_s() {
    let encounter = field_case();
    let spec = encounter.spec().expect("spec");
    let config = WorldConfig {
        max_steps: encounter.max_steps(0.1),
        ..WorldConfig::default()
    };
    let mut world = World::new(
        &spec,
        config,
        Box::new(sim::speech::ReferenceSpeech::default()),
    )
    .expect("world");
    let stop_line_s = world.scenario().routes[world.vehicles()[1].route].stop_line_s;
    let conflict = world.active_conflict(1, 0).expect("the routes cross");
    eprintln!(
        "human: stop line at {stop_line_s:.1} m, conflict at {:.1} m; AV conflict at {:.1} m",
        conflict.point.s_first, conflict.point.s_second
    );
    let mut said = Vec::new();
    let mut at_15_s = None;
    for _ in 0..250 {
        // The AV waits at its start: the human's script does not depend on it.
        world.step(AvCommand::Acceleration(-4.0));
        for i in world.new_instructions() {
            said.push((i.time_s, i.text.clone(), i.intent));
        }
        if (world.time_s() - 15.0).abs() < 1e-6 {
            at_15_s = Some(world.vehicles()[1].clone());
        }
    }
    let human = at_15_s.expect("the world ran to 15 s");
    let front_to_line = stop_line_s - (human.s_m + 2.5);
    eprintln!(
        "at 15 s: speed {:.2} m/s, front {front_to_line:.1} m before its line",
        human.speed_mps
    );
    assert!(human.speed_mps < 0.05);
    assert!((0.0..5.0).contains(&front_to_line), "{front_to_line}");
    assert_eq!(said.len(), 1, "{said:?}");
    let (time_s, text, intent) = &said[0];
    assert!((time_s - 15.0).abs() < 0.11, "{time_s}");
    assert_eq!(
        (text.as_str(), *intent),
        ("I will be slower", HvIntent::Yield)
    );
    // At 25 s it is moving again, along its script.
    assert!(world.vehicles()[1].speed_mps > 1.0);
}
