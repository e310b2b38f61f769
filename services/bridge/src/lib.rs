//! `ar-bridge`: every local topic to zenoh, for remote monitors.
//!
//! - input: `scene`, `instruction`, `verdict`, `command`, `actuation`,
//!   `actuation_heartbeat` (iceoryx2); with
//!   `bridge.accept_remote_instructions`, zenoh `av/<vehicle>/instruction/remote`
//! - output: zenoh `av/<vehicle>/<topic>` (JSON mirrors carrying `schema_version`); remote
//!   instructions that pass validation, to the local `instruction` topic; once a second its own
//!   heartbeat `av/<vehicle>/health` (what it sees of each local topic, and whether actuation
//!   is beating: a hung actuation is reported at once, within `actuation.heartbeat_timeout_ms`
//!   and the bridge's 10 ms loop)
//!
//! Defaults keep the vehicle closed: peer mode, loopback only, no multicast scouting, no
//! gossip, remote instructions refused. Who may publish remote instructions is zenoh's
//! access control's business (see deploy/README.md); the bridge still checks each one as
//! perception checks a V2V one ([`remote`]).

pub mod remote;

use ipc_schema::mirror::{BridgeHealthJson, JSON_SCHEMA_VERSION, TopicHealthJson};
use ipc_schema::{
    ActorCommand, ActuationHeartbeat, ActuationState, HvInstruction, ReasonerVerdict, SceneFrame,
    TopicId, TopicPayload, monotonic_ns,
};
use remote::RemoteInstructions;
use stack::config::{BridgeSection, StackConfig};
use stack::ipc::{Ipc, Reader, Topic};
use stack::service::{ServiceError, Supervision};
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
    // Remote instructions move the car: only behind access control, never open to whoever
    // reaches the bridge.
    if section.accept_remote_instructions
        && config.get_json("access_control/enabled").ok().as_deref() != Some("true")
    {
        return Err(ServiceError::Setup(format!(
            "bridge.accept_remote_instructions needs access control: {} does not enable it (access_control.enabled; see deploy/zenoh/bridge-acl.json5)",
            section.zenoh_config.as_ref().map_or_else(
                || "no bridge.zenoh_config".to_string(),
                |p| p.display().to_string()
            )
        )));
    }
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
    fn pump(&mut self) -> Result<(), ServiceError> {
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
        match <T as TopicPayload>::Json::try_from(&message) {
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
    key_of(vehicle, TopicId::Health.key())
}

/// The local topics on their way out, the remote instructions on their way in.
struct Bridge {
    scenes: Forward<SceneFrame>,
    commands: Forward<ActorCommand>,
    actuation: Forward<ActuationState>,
    heartbeats: Forward<ActuationHeartbeat>,
    /// No heartbeat for this long (after one was heard): actuation is lost.
    heartbeat_timeout: Duration,
    actuation_lost: bool,
    verdicts: Forward<ReasonerVerdict>,
    instructions: Forward<HvInstruction>,
    remote: Option<RemoteInstructions>,
    health: zenoh::pubsub::Publisher<'static>,
    started: Instant,
    last_health: Option<Instant>,
}

impl Bridge {
    fn open(
        ipc: &Ipc,
        session: &zenoh::Session,
        config: &StackConfig,
    ) -> Result<Self, ServiceError> {
        let b = &config.bridge;
        let vehicle = config.ipc.vehicle.as_str();
        let limited = Duration::from_secs_f64(1.0 / b.max_rate_hz);
        let remote = if b.accept_remote_instructions {
            let key = remote_instruction_key(vehicle);
            let subscriber = session
                .declare_subscriber(key.clone())
                .wait()
                .map_err(|e| ServiceError::Setup(format!("zenoh subscriber {key}: {e}")))?;
            Some(RemoteInstructions::new(
                subscriber,
                ipc.publisher::<HvInstruction>()?,
                config.perception.limits,
            ))
        } else {
            None
        };
        let health = session
            .declare_publisher(health_key(vehicle))
            .wait()
            .map_err(|e| {
                ServiceError::Setup(format!("zenoh publisher {}: {e}", health_key(vehicle)))
            })?;
        Ok(Self {
            scenes: Forward::new(ipc, session, vehicle, limited)?,
            commands: Forward::new(ipc, session, vehicle, limited)?,
            actuation: Forward::new(ipc, session, vehicle, limited)?,
            heartbeats: Forward::new(ipc, session, vehicle, limited)?,
            heartbeat_timeout: Duration::from_millis(config.actuation.heartbeat_timeout_ms),
            actuation_lost: false,
            // Verdicts and instructions are rare and each one matters: never rate-limited.
            verdicts: Forward::new(ipc, session, vehicle, Duration::ZERO)?,
            instructions: Forward::new(ipc, session, vehicle, Duration::ZERO)?,
            remote,
            health,
            started: Instant::now(),
            last_health: None,
        })
    }

    fn pump(&mut self) -> Result<(), ServiceError> {
        self.scenes.pump()?;
        self.commands.pump()?;
        self.actuation.pump()?;
        self.heartbeats.pump()?;
        self.watch_actuation();
        self.verdicts.pump()?;
        self.instructions.pump()?;
        if let Some(remote) = self.remote.as_mut() {
            remote.take_in()?;
        }
        Ok(())
    }

    /// Notices actuation falling silent (or coming back), and says so at once.
    fn watch_actuation(&mut self) {
        let lost = self
            .heartbeats
            .last_received
            .is_some_and(|t| t.elapsed() > self.heartbeat_timeout);
        if lost != self.actuation_lost {
            self.actuation_lost = lost;
            // The next health report goes out now, not within the second.
            self.last_health = None;
            if lost {
                tracing::error!(
                    "ACTUATION LOST: no heartbeat for {} ms",
                    self.heartbeat_timeout.as_millis()
                );
            } else {
                tracing::warn!("actuation beats again");
            }
        }
    }

    fn remote_counts(&self) -> (u64, u64) {
        self.remote
            .as_ref()
            .map_or((0, 0), |r| (r.accepted, r.refused))
    }

    /// Publishes the heartbeat when it is due.
    fn report_health(&mut self) {
        if self
            .last_health
            .is_some_and(|t| t.elapsed() < HEALTH_PERIOD)
        {
            return;
        }
        self.last_health = Some(Instant::now());
        let (accepted, refused) = self.remote_counts();
        let report = BridgeHealthJson {
            schema_version: JSON_SCHEMA_VERSION,
            monotonic_ns: monotonic_ns(),
            uptime_s: self.started.elapsed().as_secs_f64(),
            topics: vec![
                self.scenes.health(),
                self.commands.health(),
                self.actuation.health(),
                self.heartbeats.health(),
                self.verdicts.health(),
                self.instructions.health(),
            ],
            remote_instructions_accepted: accepted,
            remote_instructions_refused: refused,
            actuation_lost: self.actuation_lost,
        };
        match serde_json::to_vec(&report) {
            Ok(bytes) => {
                if let Err(e) = self.health.put(bytes).wait() {
                    tracing::warn!("zenoh put on health: {e}");
                }
            }
            Err(e) => tracing::warn!("JSON of the health report: {e}"),
        }
    }

    fn sent(&self) -> String {
        format!(
            "sent scene {} command {} actuation {} actuation_heartbeat {} verdict {} instruction {}",
            self.scenes.sent,
            self.commands.sent,
            self.actuation.sent,
            self.heartbeats.sent,
            self.verdicts.sent,
            self.instructions.sent
        )
    }

    fn status(&self) -> String {
        let (accepted, refused) = self.remote_counts();
        format!(
            "{}{} (rate-limited {}); remote instructions {accepted} accepted, {refused} refused",
            if self.actuation_lost {
                "ACTUATION LOST; "
            } else {
                ""
            },
            self.sent(),
            self.scenes.skipped
                + self.commands.skipped
                + self.actuation.skipped
                + self.heartbeats.skipped
        )
    }
}

pub fn run(config: &StackConfig) -> Result<(), ServiceError> {
    let ipc = Ipc::open("ar-bridge", &config.ipc_settings())?;
    let session = zenoh::open(zenoh_config(&config.bridge)?)
        .wait()
        .map_err(|e| ServiceError::Setup(format!("opening the zenoh session: {e}")))?;
    let mut bridge = Bridge::open(&ipc, &session, config)?;
    let mut supervision = Supervision::new("bridge");
    supervision.ready(&format!(
        "zenoh {} on {:?}, remote instructions {}",
        session.zid(),
        config.bridge.listen,
        if bridge.remote.is_some() {
            "accepted"
        } else {
            "refused"
        }
    ));
    while !ipc.termination_requested() {
        // A 20 Hz forwarder needs no wake-up per scene: it reads what arrived every 10 ms
        // (and adds no listener the 100 Hz chain would have to notify).
        if !ipc.sleep(Duration::from_millis(10)) {
            break;
        }
        bridge.pump()?;
        bridge.report_health();
        if supervision.tick() {
            supervision.status(&bridge.status());
        }
    }
    // The final counts, for whoever compares them with a recording.
    supervision.status(&format!("final: {}", bridge.sent()));
    supervision.stopping();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn remote_instructions_need_access_control() {
        let dir = std::env::temp_dir().join(format!("ar-bridge-acl-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let open = dir.join("open.json5");
        std::fs::write(&open, "{ mode: \"peer\" }").expect("write");
        let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../deploy/zenoh/bridge-acl.json5");
        let section = |file: &std::path::Path| BridgeSection {
            zenoh_config: Some(file.to_path_buf()),
            accept_remote_instructions: true,
            ..BridgeSection::default()
        };
        let err = zenoh_config(&section(&open))
            .expect_err("an open zenoh config")
            .to_string();
        assert!(
            err.contains("access control") && err.contains("open.json5"),
            "{err}"
        );
        zenoh_config(&section(&shipped)).expect("the shipped access control");
        let refusing = BridgeSection {
            accept_remote_instructions: false,
            ..section(&open)
        };
        zenoh_config(&refusing).expect("read-only needs no access control");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
