//! `ar-bridge`: every local topic to zenoh, for remote monitors.
//!
//! - input: `scene`, `instruction`, `verdict`, `command`, `actuation` (iceoryx2); with
//!   `bridge.accept_remote_instructions`, zenoh `av/<vehicle>/instruction/remote`
//! - output: zenoh `av/<vehicle>/<topic>` (JSON mirrors carrying `schema_version`); remote
//!   instructions that pass validation, to the local `instruction` topic; once a second its own
//!   heartbeat `av/<vehicle>/health` (what it sees of each local topic)
//!
//! Defaults keep the vehicle closed: peer mode, loopback only, no multicast scouting, no
//! gossip, remote instructions refused. Who may publish remote instructions is zenoh's
//! access control's business (see deploy/README.md); the bridge still validates each one.

use crate::config::{BridgeSection, StackConfig};
use crate::ipc::{Ipc, Reader, Topic};
use crate::service::{ServiceError, Supervision};
use ipc_schema::mirror::{
    ActorCommandJson, ActuationStateJson, BridgeHealthJson, HvInstructionJson, JSON_SCHEMA_VERSION,
    ReasonerVerdictJson, SceneFrameJson, TopicHealthJson,
};
use ipc_schema::{
    ActorCommand, ActuationState, HopStage, HvInstruction, ReasonerVerdict, SceneFrame,
    SchemaError, monotonic_ns,
};
use serde::Serialize;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How often the bridge says how it is (whether or not anything else flows).
const HEALTH_PERIOD: Duration = Duration::from_secs(1);

/// The zenoh key of a topic.
pub fn key_of(vehicle: &str, topic: &str) -> String {
    format!("av/{vehicle}/{topic}")
}

/// The key remote instructions arrive on.
pub fn remote_instruction_key(vehicle: &str) -> String {
    format!("av/{vehicle}/instruction/remote")
}

/// The zenoh configuration of a bridge (or of a monitor connecting to one): the section's
/// file if it names one, else a closed peer; `listen` and `connect` from the section.
pub fn zenoh_config(section: &BridgeSection) -> Result<zenoh::Config, ServiceError> {
    let setup =
        |what: &str, e: zenoh::Error| ServiceError::Setup(format!("zenoh config {what}: {e}"));
    let mut config = match &section.zenoh_config {
        Some(path) => {
            zenoh::Config::from_file(path).map_err(|e| setup(&path.display().to_string(), e))?
        }
        None => {
            let mut c = zenoh::Config::default();
            c.insert_json5("mode", "\"peer\"")
                .map_err(|e| setup("mode", e))?;
            c.insert_json5("scouting/multicast/enabled", "false")
                .map_err(|e| setup("scouting/multicast/enabled", e))?;
            c.insert_json5("scouting/gossip/enabled", "false")
                .map_err(|e| setup("scouting/gossip/enabled", e))?;
            c
        }
    };
    let endpoints = |list: &[String]| {
        serde_json::to_string(list).map_err(|e| ServiceError::Setup(format!("endpoints: {e}")))
    };
    config
        .insert_json5("listen/endpoints", &endpoints(&section.listen)?)
        .map_err(|e| setup("bridge.listen", e))?;
    config
        .insert_json5("connect/endpoints", &endpoints(&section.connect)?)
        .map_err(|e| setup("bridge.connect", e))?;
    Ok(config)
}

/// One topic forwarded to zenoh, at most `min_interval` apart.
struct Forward<T: Topic> {
    inbox: Reader<T>,
    publisher: zenoh::pubsub::Publisher<'static>,
    min_interval: Duration,
    last_sent: Option<Instant>,
    last_received: Option<Instant>,
    received: u64,
    sent: u64,
    skipped: u64,
    /// Rare topics keep their newest unsent message for a monitor that joins later (a verdict
    /// may not change for a minute).
    hold_for_late_joiners: bool,
    held: Option<T>,
}

impl<T: Topic> Forward<T> {
    fn new(
        ipc: &Ipc,
        session: &zenoh::Session,
        vehicle: &str,
        min_interval: Duration,
    ) -> Result<Self, ServiceError> {
        let key = key_of(vehicle, T::NAME);
        let publisher = session
            .declare_publisher(key.clone())
            .wait()
            .map_err(|e| ServiceError::Setup(format!("zenoh publisher {key}: {e}")))?;
        Ok(Self {
            inbox: ipc.reader::<T>()?,
            publisher,
            min_interval,
            last_sent: None,
            last_received: None,
            received: 0,
            sent: 0,
            skipped: 0,
            // Unlimited topics are the rare ones (verdicts, instructions).
            hold_for_late_joiners: min_interval.is_zero(),
            held: None,
        })
    }

    /// Forwards the newest message if the rate allows (older ones in between are skipped).
    fn pump<J: Serialize>(
        &mut self,
        to_json: impl Fn(&T) -> Result<J, SchemaError>,
    ) -> Result<(), ServiceError> {
        let mut newest = None;
        let count = self.inbox.drain(|m| newest = Some(m))?;
        let message = match newest {
            Some(message) => {
                self.received += count as u64;
                self.last_received = Some(Instant::now());
                let due = self
                    .last_sent
                    .is_none_or(|t| t.elapsed() >= self.min_interval);
                if !due {
                    self.skipped += count as u64;
                    return Ok(());
                }
                self.skipped += count as u64 - 1;
                message
            }
            // Nothing new: a held message goes to whoever has started listening since.
            None => match self.held.take() {
                Some(message) => message,
                None => return Ok(()),
            },
        };
        // Nobody listening remotely: nothing to send (and nothing counted as sent).
        if !self
            .publisher
            .matching_status()
            .wait()
            .is_ok_and(|m| m.matching())
        {
            if self.hold_for_late_joiners {
                self.held = Some(message);
            }
            return Ok(());
        }
        match to_json(&message) {
            Ok(json) => {
                let bytes = serde_json::to_vec(&json)
                    .map_err(|e| ServiceError::Setup(format!("JSON of {}: {e}", T::NAME)))?;
                if let Err(e) = self.publisher.put(bytes).wait() {
                    tracing::warn!("zenoh put on {}: {e}", T::NAME);
                } else {
                    self.sent += 1;
                    self.last_sent = Some(Instant::now());
                }
            }
            // Corrupt shared memory is reported, not forwarded.
            Err(e) => tracing::warn!("not forwarding a {}: {e}", T::NAME),
        }
        Ok(())
    }

    fn health(&self) -> TopicHealthJson {
        TopicHealthJson {
            topic: T::NAME.to_string(),
            received: self.received,
            sent: self.sent,
            last_received_ago_ms: self.last_received.map(|t| t.elapsed().as_millis() as u64),
        }
    }
}

/// The key of the bridge's heartbeat.
pub fn health_key(vehicle: &str) -> String {
    key_of(vehicle, "health")
}

pub fn run(config: &StackConfig) -> Result<(), ServiceError> {
    let b = &config.bridge;
    let vehicle = config.ipc.vehicle.as_str();
    let ipc = Ipc::open("ar-bridge", &config.ipc_settings())?;
    let session = zenoh::open(zenoh_config(b)?)
        .wait()
        .map_err(|e| ServiceError::Setup(format!("opening the zenoh session: {e}")))?;
    let limited = Duration::from_secs_f64(1.0 / b.max_rate_hz);
    let mut scenes = Forward::<SceneFrame>::new(&ipc, &session, vehicle, limited)?;
    let mut commands = Forward::<ActorCommand>::new(&ipc, &session, vehicle, limited)?;
    let mut actuation = Forward::<ActuationState>::new(&ipc, &session, vehicle, limited)?;
    // Verdicts and instructions are rare and each one matters: never rate-limited.
    let mut verdicts = Forward::<ReasonerVerdict>::new(&ipc, &session, vehicle, Duration::ZERO)?;
    let mut instructions = Forward::<HvInstruction>::new(&ipc, &session, vehicle, Duration::ZERO)?;
    let mut remote = if b.accept_remote_instructions {
        let key = remote_instruction_key(vehicle);
        let subscriber = session
            .declare_subscriber(key.clone())
            .wait()
            .map_err(|e| ServiceError::Setup(format!("zenoh subscriber {key}: {e}")))?;
        Some((subscriber, ipc.publisher::<HvInstruction>()?))
    } else {
        None
    };
    let health = session
        .declare_publisher(health_key(vehicle))
        .wait()
        .map_err(|e| {
            ServiceError::Setup(format!("zenoh publisher {}: {e}", health_key(vehicle)))
        })?;
    let started = Instant::now();
    let mut last_health: Option<Instant> = None;
    let mut supervision = Supervision::new("bridge");
    supervision.ready(&format!(
        "zenoh {} on {:?}, remote instructions {}",
        session.zid(),
        b.listen,
        if remote.is_some() {
            "accepted"
        } else {
            "refused"
        }
    ));
    let (mut remote_accepted, mut remote_refused) = (0u64, 0u64);
    while !ipc.termination_requested() {
        // A 20 Hz forwarder needs no wake-up per scene: it reads what arrived every 10 ms
        // (and adds no listener the 100 Hz chain would have to notify).
        if !ipc.sleep(Duration::from_millis(10)) {
            break;
        }
        scenes.pump(|m| SceneFrameJson::try_from(m))?;
        commands.pump(|m| ActorCommandJson::try_from(m))?;
        actuation.pump(|m| ActuationStateJson::try_from(m))?;
        verdicts.pump(|m| ReasonerVerdictJson::try_from(m))?;
        instructions.pump(|m| HvInstructionJson::try_from(m))?;
        if let Some((subscriber, local)) = remote.as_mut() {
            while let Ok(Some(sample)) = subscriber.try_recv() {
                let parsed =
                    serde_json::from_slice::<HvInstructionJson>(&sample.payload().to_bytes())
                        .map_err(|e| e.to_string())
                        .and_then(|j| HvInstruction::try_from(&j).map_err(|e| e.to_string()));
                match parsed {
                    Ok(mut instruction) => {
                        let now = monotonic_ns();
                        instruction.header.stamp_ns = now;
                        instruction.header.trace.clear();
                        instruction
                            .header
                            .trace
                            .push(HopStage::InstructionPublished, now);
                        local.send(instruction)?;
                        remote_accepted += 1;
                    }
                    Err(e) => {
                        remote_refused += 1;
                        tracing::warn!("refused a remote instruction: {e}");
                    }
                }
            }
        }
        if last_health.is_none_or(|t| t.elapsed() >= HEALTH_PERIOD) {
            last_health = Some(Instant::now());
            let report = BridgeHealthJson {
                schema_version: JSON_SCHEMA_VERSION,
                monotonic_ns: monotonic_ns(),
                uptime_s: started.elapsed().as_secs_f64(),
                topics: vec![
                    scenes.health(),
                    commands.health(),
                    actuation.health(),
                    verdicts.health(),
                    instructions.health(),
                ],
                remote_instructions_accepted: remote_accepted,
                remote_instructions_refused: remote_refused,
            };
            match serde_json::to_vec(&report) {
                Ok(bytes) => {
                    if let Err(e) = health.put(bytes).wait() {
                        tracing::warn!("zenoh put on health: {e}");
                    }
                }
                Err(e) => tracing::warn!("JSON of the health report: {e}"),
            }
        }
        if supervision.tick() {
            supervision.status(&format!(
                "sent scene {} command {} actuation {} verdict {} instruction {} (rate-limited {}); remote instructions {remote_accepted} accepted, {remote_refused} refused",
                scenes.sent,
                commands.sent,
                actuation.sent,
                verdicts.sent,
                instructions.sent,
                scenes.skipped + commands.skipped + actuation.skipped
            ));
        }
    }
    // The final counts, for whoever compares them with a recording.
    supervision.status(&format!(
        "final: sent scene {} command {} actuation {} verdict {} instruction {}",
        scenes.sent, commands.sent, actuation.sent, verdicts.sent, instructions.sent
    ));
    supervision.stopping();
    Ok(())
}
