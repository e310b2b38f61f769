//! The deployed stack among SUMO's humans: `ar-world` plays a shipped SUMO scenario (SUMO
//! installed by `actor-reasoner models fetch`), perception tracks SUMO's vehicles on the
//! network's routes (`[map] routes_file`), and the Reasoner, the Actor and actuation drive the
//! AV in SUMO as separate processes.

mod common;

use common::{Probe, Stack, one_at_a_time};
use std::path::PathBuf;
use std::time::{Duration, Instant};

const SERVICES: [&str; 4] = ["perception", "reasoner", "actor", "actuation"];

fn shipped(config: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/sumo")
        .join(config)
}

#[test]
fn the_stack_drives_an_episode_among_sumos_humans() {
    let _serial = one_at_a_time();
    let install = cosim::SumoInstall::locate().unwrap_or_else(|e| panic!("{e}"));
    let config = shipped("intersection/intersection-rbl.sumocfg");
    // The network's routes for perception, from a co-simulated episode of the same seed.
    let dir = std::env::temp_dir().join(format!("ar-stack-sumo-map-{}", std::process::id()));
    let plan = cosim::CosimPlan {
        sumo_config: config.clone(),
        av_id: "AV".into(),
        kind: None,
        seed: 1,
        depart_offset_s: 6.0,
        world: sim::WorldConfig::default(),
        work_dir: dir.clone(),
        av_wait_s: 60.0,
        every_pet: false,
    };
    let mut idm = sim::BaselineKind::Idm.build().expect("idm");
    let mapped = cosim::run_episode(&install, &plan, 0, idm.as_mut()).expect("an episode");
    let map = dir.join("map.json");
    world_model::map_file::MapFile::of(&mapped.scenario)
        .save(&map)
        .expect("map written");

    let mut stack = Stack::new(
        "sumo",
        &format!(
            "[map]\nscenario = \"intersection\"\nroutes_file = \"{}\"\n",
            map.display()
        ),
    );
    stack.configure("world", &format!("sumo_config = \"{}\"", config.display()));
    stack.start_all(&SERVICES);
    let mut probe = Probe::new(&stack);
    stack.start("world");
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(120) && stack.summaries().is_empty() {
        probe.pump(Duration::from_millis(20));
    }
    let status = stack.wait_exit("world", Duration::from_secs(10));
    assert!(status.success(), "world: {status}\n{}", stack.log("world"));
    let summaries = stack.summaries();
    assert_eq!(summaries.len(), 1, "one episode summary");
    let record = &summaries[0]["record"];
    assert_eq!(record["hv_count"].as_u64(), Some(1), "{record}");
    assert_eq!(
        record["spec"]["hvs"][0][0]["route"], "s_in n_out",
        "{record}"
    );
    let outcome = record["metrics"]["outcome"].as_str().unwrap_or("?");
    println!("{outcome}: {}", record["metrics"]["interactions"]);
    assert!(
        record["metrics"]["collision"].is_null() && outcome != "deadlock",
        "{outcome}: {record}"
    );
    assert!(
        !record["metrics"]["interactions"]
            .as_array()
            .is_none_or(Vec::is_empty),
        "the AV met SUMO's human: {record}"
    );
    // Perception tracked SUMO's human on the map: the Reasoner judged it, the Actor drove.
    assert!(!probe.seen_verdicts.is_empty(), "the Reasoner answered");
    assert!(
        probe.seen_commands.len() > 50,
        "{} commands",
        probe.seen_commands.len()
    );
    let log = stack.log("perception");
    assert!(
        !log.contains("on no lane"),
        "perception lost a track:\n{log}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
