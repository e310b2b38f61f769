//! Co-simulation against a real `sumo` (installed by `actor-reasoner models fetch`; a
//! missing SUMO fails these tests with that command named).

use cosim::{CosimError, CosimPlan, SumoInstall, run_episode};
use sim::{AvCommand, BaselineKind, Policy, World, WorldConfig};
use std::path::PathBuf;
use std::time::Duration;
use traci::{Domain, Value, var};

fn install() -> SumoInstall {
    match SumoInstall::locate() {
        Ok(install) => install,
        Err(e) => panic!("{e}"),
    }
}

fn shipped(config: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/sumo")
        .join(config)
}

fn plan(config: &str, name: &str) -> CosimPlan {
    CosimPlan {
        sumo_config: shipped(config),
        av_id: "AV".into(),
        kind: None,
        seed: 4242,
        depart_offset_s: 6.0,
        world: WorldConfig {
            max_steps: 400,
            ..WorldConfig::default()
        },
        work_dir: std::env::temp_dir().join(format!("ar-cosim-{name}-{}", std::process::id())),
        av_wait_s: 30.0,
        every_pet: true,
    }
}

#[test]
fn a_traci_round_trip_against_a_real_sumo() {
    let install = install();
    let plan = plan("intersection/intersection-priority.sumocfg", "traci");
    let (net, _) = cosim::sumo::network_for(&install, &plan.sumo_config, &plan.work_dir)
        .expect("network built");
    std::fs::create_dir_all(&plan.work_dir).ok();
    let args: Vec<String> = [
        "--net-file",
        &net.display().to_string(),
        "--step-length",
        "0.1",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let (process, mut client) = cosim::SumoProcess::start(
        &install,
        &plan.sumo_config,
        &args,
        &plan.work_dir.join("traci.log"),
    )
    .expect("sumo started");
    let (api, version) = client.version().expect("version");
    assert!(api >= traci::MIN_API_VERSION, "{api}");
    assert!(version.contains("1.28"), "{version}");
    client
        .subscribe(Domain::Simulation, "", &[var::DEPARTED_VEHICLES_IDS])
        .expect("subscribed");
    let shape = client
        .get(Domain::Lane, var::SHAPE, "w_in_0")
        .expect("lane shape");
    assert!(
        matches!(shape, Value::Polygon(ref p) if p.len() >= 2),
        "{shape:?}"
    );
    let mut departed = Vec::new();
    for _ in 0..30 {
        let subs = client.step(0.0).expect("step");
        for s in subs {
            if let Some(list) = s
                .value(var::DEPARTED_VEHICLES_IDS)
                .and_then(Value::as_str_list)
            {
                departed.extend(list.iter().cloned());
            }
        }
    }
    assert!(departed.contains(&"AV".to_string()), "{departed:?}");
    let speed = client
        .get(Domain::Vehicle, var::SPEED, "AV")
        .expect("speed");
    assert!(speed.as_f64().is_some_and(|v| v > 0.0), "{speed:?}");
    let refused = client.get(Domain::Vehicle, var::SPEED, "no-such-vehicle");
    assert!(
        matches!(refused, Err(traci::TraciError::Refused { ref description, .. }) if description.contains("no-such-vehicle")),
        "{refused:?}"
    );
    // A vehicle added and removed through TraCI.
    client
        .add_vehicle("extra", "human_route", "general", "now", "max")
        .expect("added");
    let mut added = false;
    for _ in 0..5 {
        for s in client.step(0.0).expect("step") {
            added |= s
                .value(var::DEPARTED_VEHICLES_IDS)
                .and_then(Value::as_str_list)
                .is_some_and(|l| l.iter().any(|v| v == "extra"));
        }
    }
    assert!(added, "the added vehicle departed");
    client.remove_vehicle("extra").expect("removed");
    client.step(0.0).expect("step");
    assert!(client.get(Domain::Vehicle, var::SPEED, "extra").is_err());
    let unknown = client.add_vehicle("again", "no-such-route", "general", "now", "max");
    assert!(
        matches!(unknown, Err(traci::TraciError::Refused { ref description, .. }) if description.contains("no-such-route")),
        "{unknown:?}"
    );
    client.close().expect("closed");
    process.wait(Duration::from_secs(10)).expect("sumo exited");
}

#[test]
fn a_co_simulated_episode_where_the_human_and_the_av_both_pass() {
    let install = install();
    let plan = plan("intersection/intersection-priority.sumocfg", "episode");
    let mut idm = BaselineKind::Idm.build().expect("idm");
    let episode = run_episode(&install, &plan, 0, idm.as_mut()).expect("episode ran");
    let m = &episode.record.metrics;
    assert!(m.success, "{:?}", m.outcome);
    assert_eq!(episode.humans, vec!["h1".to_string()]);
    assert_eq!(
        episode.record.scenario,
        ipc_schema::ScenarioKind::Intersection
    );
    // Both went through the conflict zone: the second entered it after the first left.
    assert!(
        m.interactions.iter().any(|i| i.pet_s.is_some()),
        "{:?}",
        m.interactions
    );
}

/// A policy that kills the SUMO it drives in (the one whose command line names `marker`),
/// on its 20th step.
struct Saboteur {
    steps: u32,
    marker: String,
}

fn sumo_children(marker: &str) -> Vec<i32> {
    let me = std::process::id().to_string();
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let stat = std::fs::read_to_string(entry.path().join("stat")).unwrap_or_default();
        // pid (comm) state ppid ...
        let Some((head, tail)) = stat.rsplit_once(") ") else {
            continue;
        };
        let ppid = tail.split_whitespace().nth(1).unwrap_or("");
        let cmdline = std::fs::read(entry.path().join("cmdline")).unwrap_or_default();
        let ours = String::from_utf8_lossy(&cmdline).contains(marker);
        if head.ends_with("(sumo") && ppid == me && ours {
            out.extend(
                head.split_whitespace()
                    .next()
                    .and_then(|p| p.parse::<i32>().ok()),
            );
        }
    }
    out
}

impl Policy for Saboteur {
    fn name(&self) -> &'static str {
        "saboteur"
    }
    fn act(&mut self, _world: &World) -> AvCommand {
        self.steps += 1;
        if self.steps == 20 {
            for pid in sumo_children(&self.marker) {
                // SAFETY: kill(2) on a child process of this test.
                unsafe {
                    libc::kill(pid, libc::SIGKILL);
                }
            }
        }
        AvCommand::Meta(ipc_schema::MetaAction::Idle)
    }
}

#[test]
fn a_sumo_killed_mid_run_is_a_clear_error() {
    let install = install();
    let plan = plan("merge/merge.sumocfg", "killed");
    let marker = plan.work_dir.display().to_string();
    let result = run_episode(&install, &plan, 0, &mut Saboteur { steps: 0, marker });
    match result {
        Err(CosimError::SumoExited { status, .. }) => {
            assert!(
                status.contains("signal: 9") || status.contains("SIGKILL"),
                "{status}"
            );
        }
        other => panic!(
            "expected SUMO's exit, got {:?}",
            other.map(|e| e.record.metrics.outcome)
        ),
    }
}

#[test]
fn a_missing_configuration_is_named() {
    let install = install();
    let mut plan = plan("intersection/no-such.sumocfg", "missing");
    plan.sumo_config = shipped("intersection/no-such.sumocfg");
    let mut idm = BaselineKind::Idm.build().expect("idm");
    let error = run_episode(&install, &plan, 0, idm.as_mut())
        .err()
        .map(|e| e.to_string());
    assert!(
        error
            .as_deref()
            .is_some_and(|e| e.contains("no-such.sumocfg")),
        "{error:?}"
    );
}

/// SSM gives a PET for crossings (here, those the human crossed first) and none for the
/// merges and the roundabout's entry: the PETs compared come from the two intersections.
#[test]
fn our_pet_agrees_with_sumos_ssm_device() {
    let install = install();
    let mut within = 0;
    let mut total = 0;
    let mut worst = Vec::new();
    for config in [
        "intersection/intersection-priority.sumocfg",
        "intersection/intersection-rbl.sumocfg",
    ] {
        let plan = plan(config, "pet");
        for episode in 0..40 {
            let mut idm = BaselineKind::Idm.build().expect("idm");
            let run = run_episode(&install, &plan, episode, idm.as_mut()).expect("episode ran");
            for pair in run.pets {
                total += 1;
                let gap = (pair.ours_s - pair.sumo_s).abs();
                if gap <= 0.2 {
                    within += 1;
                } else {
                    worst.push((config, episode, pair.ours_s, pair.sumo_s));
                }
            }
        }
    }
    println!("PET within 0.2 s: {within} of {total}; off: {worst:?}");
    assert!(total >= 30, "only {total} encounters had a PET in both");
    assert!(
        within * 100 >= total * 95,
        "{within} of {total} within 0.2 s: {worst:?}"
    );
}

/// A network, routes and vehicle types written here, never seen by the code: a T-junction
/// with SUMO's default vehicle type, the humans from a flow routed at insertion, the AV
/// named `ego`.
#[test]
fn a_configuration_it_has_never_seen_runs_unchanged() {
    let install = install();
    let dir = std::env::temp_dir().join(format!("ar-cosim-unseen-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let write = |name: &str, text: &str| std::fs::write(dir.join(name), text).expect("written");
    write(
        "t.nod.xml",
        r#"<nodes><node id="A" x="-80" y="0"/><node id="B" x="0" y="0" type="priority"/>
<node id="C" x="80" y="0"/><node id="D" x="0" y="-80"/></nodes>"#,
    );
    write(
        "t.edg.xml",
        r#"<edges><edge id="AB" from="A" to="B" priority="2" numLanes="1" speed="13.9"/>
<edge id="BC" from="B" to="C" priority="2" numLanes="1" speed="13.9"/>
<edge id="CB" from="C" to="B" priority="2" numLanes="1" speed="13.9"/>
<edge id="BA" from="B" to="A" priority="2" numLanes="1" speed="13.9"/>
<edge id="DB" from="D" to="B" priority="1" numLanes="1" speed="13.9"/>
<edge id="BD" from="B" to="D" priority="1" numLanes="1" speed="13.9"/></edges>"#,
    );
    let status = std::process::Command::new(install.netconvert())
        .env("SUMO_HOME", install.home())
        .current_dir(&dir)
        .args(["-n", "t.nod.xml", "-e", "t.edg.xml", "-o", "t.net.xml"])
        .output()
        .expect("netconvert ran");
    assert!(status.status.success(), "{status:?}");
    write(
        "t.rou.xml",
        r#"<routes><flow id="left" from="DB" to="BA" begin="0" end="8" number="2" departSpeed="max"/>
<vehicle id="ego" depart="1" departSpeed="8"><route edges="AB BC"/></vehicle></routes>"#,
    );
    write(
        "t.sumocfg",
        r#"<configuration><input><net-file value="t.net.xml"/><route-files value="t.rou.xml"/></input></configuration>"#,
    );
    let mut plan = plan("unused", "unseen");
    plan.sumo_config = dir.join("t.sumocfg");
    plan.av_id = "ego".into();
    let mut outcomes = Vec::new();
    for episode in 0..4 {
        let mut idm = BaselineKind::Idm.build().expect("idm");
        let run = run_episode(&install, &plan, episode, idm.as_mut()).expect("episode ran");
        assert_eq!(run.record.scenario, ipc_schema::ScenarioKind::Intersection);
        assert_eq!(run.humans.len(), 2, "{:?}", run.humans);
        outcomes.push(run.record.metrics.outcome);
    }
    assert!(
        outcomes.contains(&sim::metrics::Outcome::Success),
        "{outcomes:?}"
    );
}
