//! `ar-world`: the simulator as a process, driving the stack exactly as a vehicle would.
//!
//! - input: `actuation` (the AV's applied acceleration)
//! - output: UDP to `world.v2v_target`: every human's state as an ETSI CAM each step, every
//!   human utterance as an instruction message; the AV's own state to `world.ego_target`
//!   (as its sensors would report it); one JSON line per episode to `world.summary`
//!
//! Each step of 0.1 s simulated time takes 0.1 s / `world.speed` of wall-clock time, during
//! which the stack perceives, decides and actuates; the AV then moves as actuation said.
//! Before each episode the world waits until actuation follows fresh commands. When
//! actuation falls silent for `actuation.heartbeat_timeout_ms` (hung or dead), the vehicle
//! brakes on its own at `world.ecu_stop_decel_mps2` or harder, as a vehicle's ECU does when
//! commands stop, and holds the brake until actuation speaks again.

pub mod signing;
mod sumo;

use ipc_schema::{ActuationState, ActuationStatus};
use serde::{Deserialize, Serialize};
use sim::{AvCommand, EpisodeKind, EpisodeRecord, World, WorldConfig};
use stack::config::StackConfig;
use stack::ipc::Ipc;
use stack::service::{ServiceError, Supervision};
use std::collections::BTreeMap;
use std::io::Write;
use std::net::UdpSocket;
use std::time::{Duration, Instant};
use v2v::cam::{self, CamReport, STATION_TYPE_PASSENGER_CAR, TurnSignal};
use v2v::geo::{LocalFrame, etsi_heading_deg};
use v2v::instruction::InstructionMessage;
use v2v::{generation_delta_time, its_now_ms};
use world_model::scenario::Turn;

/// The CAM low-frequency container (exterior lights) goes out at most every 500 ms
/// (EN 302 637-2).
const LOW_FREQUENCY_PERIOD: Duration = Duration::from_millis(500);
/// Pause between episodes, longer than perception's track timeout so every track ends.
const BETWEEN_EPISODES: Duration = Duration::from_millis(1_500);

/// One episode as the world saw it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpisodeSummary {
    pub record: EpisodeRecord,
    /// Distinct eHMI messages actuation showed, in the order they first appeared.
    pub ehmi_messages: Vec<String>,
    /// Actuation outputs received, by status.
    pub actuation_status_counts: BTreeMap<String, u64>,
    /// Steps at which no actuation output had arrived since the previous step.
    pub steps_without_actuation: u32,
    /// Steps the vehicle braked on its own because actuation had fallen silent.
    #[serde(default)]
    pub ecu_braking_steps: u32,
    /// Wall-clock seconds the episode took.
    pub wall_s: f64,
}

/// A vehicle's state as the CAM it broadcasts.
pub fn cam_of(
    world: &World,
    index: usize,
    station_id: u32,
    frame: &LocalFrame,
    its_ms: u64,
    with_lights: bool,
) -> CamReport {
    let v = &world.vehicles()[index];
    let (latitude_deg, longitude_deg) = frame.to_wgs84(v.pose.position.x, v.pose.position.y);
    let turn_signal = with_lights.then(|| match world.scenario().routes[v.route].turn {
        Turn::Straight => TurnSignal::None,
        Turn::Left => TurnSignal::Left,
        Turn::Right => TurnSignal::Right,
    });
    CamReport {
        station_id,
        station_type: STATION_TYPE_PASSENGER_CAR,
        generation_delta_time_ms: generation_delta_time(its_ms),
        latitude_deg,
        longitude_deg,
        heading_deg: Some(etsi_heading_deg(v.pose.heading_rad)),
        speed_mps: Some(v.speed_mps),
        longitudinal_accel_mps2: Some(v.accel_mps2),
        length_m: world_model::kinematics::VEHICLE_LENGTH_M,
        width_m: world_model::kinematics::VEHICLE_WIDTH_M,
        turn_signal,
    }
}

struct Radio {
    socket: UdpSocket,
    target: std::net::SocketAddr,
    /// Where the AV's own CAMs go: not the radio, the vehicle's own state.
    ego_target: std::net::SocketAddr,
    frame: LocalFrame,
    station_id_base: u32,
    last_lights: Option<Instant>,
    instruction_sequence: u32,
    gn_btp_headers: bool,
    /// Signs the humans' CAMs and words (`world.sign_with`).
    signing: Option<signing::Signing>,
}

impl Radio {
    /// The simulated radio of `[world]`, on the map's frame.
    fn open(config: &StackConfig) -> Result<Radio, ServiceError> {
        let w = &config.world;
        let socket = UdpSocket::bind(("127.0.0.1", 0))
            .map_err(ServiceError::io("binding the simulated radio"))?;
        let frame = LocalFrame::new(config.map.origin)
            .map_err(|e| ServiceError::Setup(format!("map origin: {e}")))?;
        Ok(Radio {
            socket,
            target: w.v2v_target,
            ego_target: w.ego_target,
            frame,
            station_id_base: w.station_id_base,
            last_lights: None,
            instruction_sequence: 0,
            gn_btp_headers: w.gn_btp_headers,
            signing: match &w.sign_with {
                Some(path) => Some(
                    signing::Signing::open(path)
                        .map_err(|e| ServiceError::Setup(format!("world.sign_with: {e}")))?,
                ),
                None => None,
            },
        })
    }

    fn broadcast(&mut self, world: &World) -> Result<(), ServiceError> {
        let its_ms = its_now_ms();
        let with_lights = self
            .last_lights
            .is_none_or(|t| t.elapsed() >= LOW_FREQUENCY_PERIOD);
        if with_lights {
            self.last_lights = Some(Instant::now());
        }
        for (index, v) in world.vehicles().iter().enumerate() {
            if !v.active {
                continue;
            }
            let report = cam_of(
                world,
                index,
                self.station_id_base + v.id,
                &self.frame,
                its_ms,
                with_lights,
            );
            let bytes = cam::encode(&report)
                .map_err(|e| ServiceError::Setup(format!("encoding a CAM: {e}")))?;
            // Secured CAMs are GeoNetworking packets by definition.
            let bytes = if self.gn_btp_headers || self.signing.is_some() {
                v2v::gn::wrap_cam(&bytes, &report, its_ms)
            } else {
                bytes
            };
            // Index 0 is the AV: its state is the vehicle's own, not the radio's.
            if index == 0 {
                self.send_to(&bytes, self.ego_target)?;
            } else if let Some(signing) = self.signing.as_mut() {
                match signing.cam(report.station_id, &bytes, its_ms) {
                    Some(secured) => self.send(&secured)?,
                    None => tracing::warn!("station {}: not signed", report.station_id),
                }
            } else {
                self.send(&bytes)?;
            }
        }
        for said in world.new_instructions() {
            self.instruction_sequence += 1;
            let message = InstructionMessage {
                sender_station_id: self.station_id_base + said.vehicle_id,
                sequence: self.instruction_sequence,
                spoken_at_its_ms: its_ms,
                text: said.text.clone(),
            };
            match message.encode() {
                Ok(bytes) => match self.signing.as_mut() {
                    Some(signing) => {
                        match signing.instruction(message.sender_station_id, &bytes, its_ms) {
                            Some(signed) => self.send(&signed)?,
                            None => tracing::warn!("instruction not signed"),
                        }
                    }
                    None => self.send(&bytes)?,
                },
                Err(e) => tracing::warn!("not sent: {e}"),
            }
        }
        Ok(())
    }

    fn send(&self, bytes: &[u8]) -> Result<(), ServiceError> {
        self.send_to(bytes, self.target)
    }

    fn send_to(&self, bytes: &[u8], target: std::net::SocketAddr) -> Result<(), ServiceError> {
        self.socket
            .send_to(bytes, target)
            .map_err(ServiceError::io(format!("sending V2V to {target}")))?;
        Ok(())
    }
}

/// The opened inputs and outputs of a run, and its pace.
struct Stage<'a> {
    config: &'a StackConfig,
    ipc: &'a Ipc,
    actuation: stack::ipc::Reader<ActuationState>,
    radio: Radio,
    supervision: Supervision,
    world_config: WorldConfig,
    /// Wall-clock time of one simulated step.
    step: Duration,
    /// Humans per episode (`world.hvs`, or the encounter's).
    hv_count: usize,
    /// Actuation silent for this long: the vehicle brakes on its own.
    actuation_timeout: Duration,
    /// SUMO, when `[world] sumo_config` plays SUMO's humans.
    sumo: Option<cosim::SumoInstall>,
}

/// What the vehicle applies when actuation has fallen silent: no throttle, and never less
/// braking than actuation last applied or than the ECU's own stop.
pub fn ecu_stop(last_applied_mps2: f64, ecu_stop_decel_mps2: f64) -> f64 {
    last_applied_mps2.min(0.0).min(-ecu_stop_decel_mps2)
}

/// The simulator's settings from `[world]`, a scripted encounter loaded and checked against
/// `[map] scenario`; and the number of humans per episode.
pub fn world_of(config: &StackConfig) -> Result<(WorldConfig, usize), ServiceError> {
    let w = &config.world;
    let phrase_book = phrase_corpus::spoken_by(w.humans, w.phrases.as_deref())
        .map(|source| sim::speech::PhraseBook::from_corpus(source, w.phrases_split))
        .transpose()
        .map_err(|e| ServiceError::Setup(format!("[world] phrases: {e}")))?;
    let mut world = WorldConfig {
        humans: w.humans,
        phrase_book,
        ..WorldConfig::default()
    };
    let Some(path) = &w.encounter else {
        return Ok((world, w.hvs));
    };
    let bad = |e: String| ServiceError::Setup(format!("[world] encounter {}: {e}", path.display()));
    let encounter = sim::script::Encounter::load(path).map_err(|e| bad(e.to_string()))?;
    if encounter.scenario != config.map.scenario {
        return Err(bad(format!(
            "the encounter is at the {}, the map ([map] scenario) is the {}",
            encounter.scenario, config.map.scenario
        )));
    }
    encounter
        .apply_to(&mut world)
        .map_err(|e| bad(e.to_string()))?;
    Ok((world, encounter.humans.len()))
}

pub fn run(config: &StackConfig) -> Result<(), ServiceError> {
    let w = &config.world;
    let ipc = Ipc::open("ar-world", &config.ipc_settings())?;
    let mut summary_file = match &w.summary {
        Some(path) => Some(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .map_err(ServiceError::io(format!("opening {}", path.display())))?,
        ),
        None => None,
    };
    let (world_config, hv_count) = world_of(config)?;
    let mut stage = Stage {
        config,
        ipc: &ipc,
        actuation: ipc.reader::<ActuationState>()?,
        radio: Radio::open(config)?,
        supervision: Supervision::new("world"),
        step: Duration::from_secs_f64(world_config.dt_s / w.speed),
        world_config,
        hv_count,
        actuation_timeout: Duration::from_millis(config.actuation.heartbeat_timeout_ms),
        sumo: match &w.sumo_config {
            Some(_) => Some(
                cosim::SumoInstall::locate()
                    .map_err(|e| ServiceError::Setup(format!("world.sumo_config: {e}")))?,
            ),
            None => None,
        },
    };
    let what = match (&w.sumo_config, &w.encounter) {
        (Some(path), _) => format!("SUMO's {} (the AV {:?})", path.display(), w.sumo_av),
        (None, Some(path)) => format!("the encounter {}", path.display()),
        (None, None) => format!(
            "{} with {hv_count} human(s), seed {}",
            config.map.scenario, w.seed
        ),
    };
    stage
        .supervision
        .ready(&format!("{} episodes of {what}", w.episodes));
    for episode in 0..w.episodes {
        let Some(summary) = stage.play(episode)? else {
            break;
        };
        stage.report(episode, &summary);
        if let Some(file) = summary_file.as_mut() {
            let line = serde_json::to_string(&summary)
                .map_err(|e| ServiceError::Setup(format!("summary: {e}")))?;
            writeln!(file, "{line}").map_err(ServiceError::io("writing the summary"))?;
            file.flush()
                .map_err(ServiceError::io("writing the summary"))?;
        }
        if episode + 1 < w.episodes && !ipc.sleep(BETWEEN_EPISODES) {
            break;
        }
    }
    stage.supervision.stopping();
    Ok(())
}

/// What one episode's steps saw of actuation.
#[derive(Default)]
struct Seen {
    instructions: Vec<sim::world::InstructionEvent>,
    ehmi_messages: Vec<String>,
    status_counts: BTreeMap<String, u64>,
    steps_without_actuation: u32,
    ecu_braking_steps: u32,
    /// Braking on its own now (actuation silent).
    ecu_braking: bool,
    applied_mps2: f64,
    last_actuation_at: Option<Instant>,
}

impl Seen {
    /// The vehicle's own brake, as an ECU's when commands stop: actuation silent for longer
    /// than `timeout` (hung or dead).
    fn brake_if_actuation_is_silent(&mut self, timeout: Duration, ecu_stop_decel_mps2: f64) {
        if self
            .last_actuation_at
            .is_some_and(|t| t.elapsed() <= timeout)
        {
            return;
        }
        if !self.ecu_braking {
            self.ecu_braking = true;
            tracing::error!(
                "actuation silent for over {} ms: the vehicle brakes on its own",
                timeout.as_millis()
            );
        }
        self.applied_mps2 = ecu_stop(self.applied_mps2, ecu_stop_decel_mps2);
        self.ecu_braking_steps += 1;
    }
}

impl Stage<'_> {
    /// One episode through the stack; `None` when the process is asked to stop.
    fn play(&mut self, episode: u64) -> Result<Option<EpisodeSummary>, ServiceError> {
        let w = &self.config.world;
        if let (Some(install), Some(path)) = (self.sumo.clone(), &w.sumo_config) {
            return self.play_sumo(episode, &install, path);
        }
        let kind = EpisodeKind {
            scenario: self.config.map.scenario,
            hv_count: self.hv_count,
            style: None,
        };
        let spec = sim::episode_spec(kind, w.seed, episode, &self.world_config)
            .map_err(|e| ServiceError::Setup(format!("episode {episode}: {e}")))?;
        let speech = Box::new(sim::speech::ReferenceSpeech::from_book(
            self.world_config.phrase_book.as_ref(),
        ));
        let mut world = World::new(&spec, self.world_config.clone(), speech)
            .map_err(|e| ServiceError::Setup(format!("episode {episode}: {e}")))?;
        if !self.wait_for_stack(episode, &world)? {
            return Ok(None);
        }
        let started = Instant::now();
        let mut monitor = sim::metrics::EpisodeMonitor::new(&world);
        let mut seen = Seen {
            // It has just followed a fresh command (`wait_for_stack`).
            last_actuation_at: Some(Instant::now()),
            ..Seen::default()
        };
        let mut next_step = Instant::now() + self.step;
        while world.step_count() < self.world_config.max_steps {
            if !self.pace(&world, &mut next_step, &mut seen)? {
                return Ok(None);
            }
            world.step(AvCommand::Acceleration(seen.applied_mps2));
            monitor.observe(&world);
            seen.instructions
                .extend_from_slice(world.new_instructions());
            if monitor.terminal() || (monitor.exited() && !monitor.pending_interactions(&world)) {
                break;
            }
            if self.supervision.tick() {
                let av = world.av();
                self.supervision.status(&format!(
                    "episode {episode}: t {:.1} s, AV {:.1} m/s at s {:.1} m, {:+.2} m/s2",
                    world.time_s(),
                    av.speed_mps,
                    av.s_m,
                    seen.applied_mps2
                ));
            }
        }
        let metrics = monitor.finish(&world);
        Ok(Some(EpisodeSummary {
            record: EpisodeRecord {
                scenario: spec.scenario,
                hv_count: w.hvs,
                policy: "stack".into(),
                episode,
                seed: spec.seed,
                spec: spec.clone(),
                metrics,
                instructions: seen.instructions,
            },
            ehmi_messages: seen.ehmi_messages,
            actuation_status_counts: seen.status_counts,
            steps_without_actuation: seen.steps_without_actuation,
            ecu_braking_steps: seen.ecu_braking_steps,
            wall_s: started.elapsed().as_secs_f64(),
        }))
    }

    /// Frozen at t = 0, the world broadcasts until the stack follows fresh commands; false
    /// when the process is asked to stop first.
    fn wait_for_stack(&mut self, episode: u64, world: &World) -> Result<bool, ServiceError> {
        let w = &self.config.world;
        let waiting = Instant::now();
        loop {
            if self.ipc.termination_requested() {
                return Ok(false);
            }
            self.radio.broadcast(world)?;
            let mut following = false;
            self.actuation.drain(|a| {
                following |= a.status() == Ok(ActuationStatus::Nominal) && a.command_sequence > 0;
            })?;
            if following {
                return Ok(true);
            }
            if waiting.elapsed().as_secs_f64() > w.start_timeout_s {
                return Err(ServiceError::Setup(format!(
                    "the stack did not follow within {} s (is every service running under ipc.prefix {:?}?)",
                    w.start_timeout_s, self.config.ipc.prefix
                )));
            }
            if self.supervision.tick() {
                self.supervision.status(&format!(
                    "episode {episode}: waiting for the stack ({:.0} s)",
                    waiting.elapsed().as_secs_f64()
                ));
            }
            self.ipc.sleep(self.step);
        }
    }

    /// What actuation applied and showed since the last step.
    /// One step's wall-clock part: the radio sends `world`, the step's time passes, and
    /// actuation's latest output (or the ECU's own brake) is what the AV will apply; false
    /// when the process is asked to stop.
    fn pace(
        &mut self,
        world: &World,
        next_step: &mut Instant,
        seen: &mut Seen,
    ) -> Result<bool, ServiceError> {
        self.radio.broadcast(world)?;
        let now = Instant::now();
        if *next_step > now && !self.ipc.sleep(*next_step - now) {
            return Ok(false);
        }
        *next_step += self.step;
        self.take_actuation(seen)?;
        seen.brake_if_actuation_is_silent(
            self.actuation_timeout,
            self.config.world.ecu_stop_decel_mps2,
        );
        Ok(true)
    }

    fn take_actuation(&mut self, seen: &mut Seen) -> Result<(), ServiceError> {
        let mut heard = false;
        self.actuation.drain(|a| {
            heard = true;
            seen.ecu_braking = false;
            seen.last_actuation_at = Some(Instant::now());
            seen.applied_mps2 = a.applied_acceleration_mps2;
            if let Ok(status) = a.status() {
                *seen.status_counts.entry(status.to_string()).or_default() += 1;
            }
            if let Ok(text) = a.ehmi.as_str()
                && !text.is_empty()
                && !seen.ehmi_messages.iter().any(|m| m == text)
            {
                seen.ehmi_messages.push(text.to_string());
            }
        })?;
        seen.steps_without_actuation += u32::from(!heard);
        Ok(())
    }

    fn report(&mut self, episode: u64, summary: &EpisodeSummary) {
        let m = &summary.record.metrics;
        self.supervision.status(&format!(
            "episode {episode}: {:?} after {:.1} s{}",
            m.outcome,
            m.steps as f64 * self.world_config.dt_s,
            if m.collision.is_some() {
                " COLLISION"
            } else {
                ""
            }
        ));
    }
}

#[cfg(test)]
mod tests {
    use super::{ecu_stop, world_of};

    #[test]
    fn the_ecu_stop_cuts_the_throttle_and_never_brakes_less() {
        assert_eq!(ecu_stop(1.5, 3.0), -3.0, "throttle cut, the ECU's own stop");
        assert_eq!(ecu_stop(-1.0, 3.0), -3.0);
        assert_eq!(ecu_stop(-4.0, 3.0), -4.0, "harder braking kept");
    }
    use ipc_schema::CorpusSplit;
    use stack::config::StackConfig;

    fn config(text: &str) -> StackConfig {
        let config: StackConfig = toml::from_str(text).expect("a stack config");
        config.validate().expect("valid");
        config
    }

    fn field_case() -> String {
        format!(
            "{}/../../data/encounters/field-case.toml",
            env!("CARGO_MANIFEST_DIR")
        )
    }

    #[test]
    fn an_encounter_replaces_the_drawn_episodes_and_must_be_on_the_map() {
        let (world, hvs) = world_of(&config("[world]\nhvs = 3\n")).expect("drawn");
        assert!(world.encounter.is_none());
        assert_eq!((hvs, world.max_steps), (3, 200));
        let text = format!("[world]\nhvs = 3\nencounter = {:?}\n", field_case());
        let (world, hvs) = world_of(&config(&text)).expect("the field case");
        assert!(world.encounter.is_some());
        assert_eq!((hvs, world.max_steps), (1, 300), "one human, 30 s");
        let text = format!(
            "[map]\nscenario = \"roundabout\"\n[world]\nencounter = {:?}\n",
            field_case()
        );
        let err = world_of(&config(&text)).expect_err("wrong map").to_string();
        assert!(
            err.contains("field-case.toml") && err.contains("roundabout"),
            "{err}"
        );
        let err = world_of(&config("[world]\nencounter = \"/nonexistent/x.toml\"\n"))
            .expect_err("missing file")
            .to_string();
        assert!(err.contains("/nonexistent/x.toml"), "{err}");
    }

    #[test]
    fn mixed_humans_speak_the_corpus_held_out_split_unless_told_otherwise() {
        let (world, _) = world_of(&config("[world]\n")).expect("reference");
        assert!(world.phrase_book.is_none(), "the reference's sentences");
        let (world, _) = world_of(&config("[world]\nhumans = \"mixed\"\n")).expect("mixed");
        let book = world.phrase_book.expect("mixed humans speak a corpus");
        let (rush, yield_) =
            phrase_corpus::phrasings(phrase_corpus::SHIPPED_CORPUS, CorpusSplit::HeldOut)
                .expect("shipped corpus");
        assert_eq!(
            (book.rush(), book.yield_phrases()),
            (&rush[..], &yield_[..])
        );
        let text = "[world]\nphrases = \"default\"\nphrases_split = \"train\"\n";
        let (world, _) = world_of(&config(text)).expect("reference humans, corpus words");
        let book = world.phrase_book.expect("a corpus asked for");
        assert!(book.rush().iter().all(|p| !rush.contains(p)), "train split");
        let err = world_of(&config("[world]\nphrases = \"/nonexistent/p.tsv\"\n"))
            .expect_err("missing corpus")
            .to_string();
        assert!(
            err.contains("[world] phrases") && err.contains("/nonexistent/p.tsv"),
            "{err}"
        );
    }
}
