//! What the monitor knows of one vehicle: the newest message of every topic, when it came,
//! and short histories of the latencies the messages carry.
//!
//! Everything here comes from zenoh payloads, i.e. from outside the process: a message that
//! does not parse is counted and dropped, never trusted.

use ipc_schema::mirror::{
    ActorCommandJson, ActuationHeartbeatJson, ActuationStateJson, BridgeHealthJson,
    HvInstructionJson, ReasonerVerdictJson, SceneFrameJson,
};
use ipc_schema::{DrivingStyle, HopStage, SceneFrame, TopicId};
use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

/// How many samples each latency history keeps (at the bridge's 20 Hz, about six seconds).
pub const HISTORY_LEN: usize = 120;

/// A message and when it arrived here.
#[derive(Clone, Debug)]
pub struct Received<T> {
    pub message: T,
    pub at: Instant,
}

impl<T> Received<T> {
    pub fn age(&self, now: Instant) -> Duration {
        now.saturating_duration_since(self.at)
    }
}

/// One latency series, in microseconds.
#[derive(Clone, Debug, Default)]
pub struct LatencyHistory {
    samples_us: VecDeque<u64>,
}

impl LatencyHistory {
    fn push(&mut self, us: u64) {
        if self.samples_us.len() == HISTORY_LEN {
            self.samples_us.pop_front();
        }
        self.samples_us.push_back(us);
    }

    pub fn samples_us(&self) -> Vec<u64> {
        self.samples_us.iter().copied().collect()
    }

    pub fn latest_us(&self) -> Option<u64> {
        self.samples_us.back().copied()
    }

    /// The median of what is kept.
    pub fn p50_us(&self) -> Option<u64> {
        let mut sorted = self.samples_us();
        sorted.sort_unstable();
        sorted.get(sorted.len() / 2).copied()
    }
}

/// The latencies the monitor draws: each between two hops of one message's trace, all on the
/// vehicle's clock (so the network to the monitor adds nothing to them).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Latency {
    /// V2V packet received -> scene published: the age of the newest CAM behind a scene
    /// (scenes are dead-reckoned at 100 Hz from CAMs that come at up to 10 Hz).
    Perception,
    /// Scene published -> command published (transport to the Actor and its decision).
    Actor,
    /// Command published -> actuation published.
    Actuation,
    /// V2V packet (or scene) -> actuation: the whole fast path.
    EndToEnd,
    /// The Reasoner's own time for its verdict.
    Reasoner,
}

impl Latency {
    pub const ALL: [Latency; 5] = [
        Latency::Perception,
        Latency::Actor,
        Latency::Actuation,
        Latency::EndToEnd,
        Latency::Reasoner,
    ];

    pub fn label(self) -> &'static str {
        match self {
            Latency::Perception => "CAM age at scene",
            Latency::Actor => "scene->command",
            Latency::Actuation => "command->actuation",
            Latency::EndToEnd => "CAM->actuation",
            Latency::Reasoner => "reasoner verdict",
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    #[error("{key}: not a topic of vehicle {vehicle}")]
    ForeignKey { key: String, vehicle: String },
    #[error("{key}: unknown topic")]
    UnknownTopic { key: String },
    #[error("{key}: {detail}")]
    Malformed { key: String, detail: String },
    #[error("{key}: schema version {found}, this monitor reads {expected}")]
    SchemaVersion {
        key: String,
        found: u32,
        expected: u32,
    },
}

/// The monitor's picture of one vehicle.
#[derive(Debug)]
pub struct VehicleView {
    pub vehicle: String,
    pub scene: Option<Received<SceneFrameJson>>,
    /// The newest verdict about each human, by vehicle id.
    pub verdicts: BTreeMap<u32, Received<ReasonerVerdictJson>>,
    pub command: Option<Received<ActorCommandJson>>,
    pub actuation: Option<Received<ActuationStateJson>>,
    pub heartbeat: Option<Received<ActuationHeartbeatJson>>,
    pub instruction: Option<Received<HvInstructionJson>>,
    pub health: Option<Received<BridgeHealthJson>>,
    pub latencies: BTreeMap<Latency, LatencyHistory>,
    /// Messages taken, per topic.
    pub received: BTreeMap<&'static str, u64>,
    /// Messages refused (unparsable, wrong schema version), with the newest reason.
    pub refused: u64,
    pub last_refusal: Option<String>,
    /// When anything at all last arrived.
    pub last_message_at: Option<Instant>,
}

fn parse<T: serde::de::DeserializeOwned>(key: &str, payload: &[u8]) -> Result<T, IngestError> {
    serde_json::from_slice(payload).map_err(|e| IngestError::Malformed {
        key: key.to_string(),
        detail: e.to_string(),
    })
}

fn check_version(key: &str, found: u32) -> Result<(), IngestError> {
    let expected = ipc_schema::mirror::JSON_SCHEMA_VERSION;
    if found == expected {
        Ok(())
    } else {
        Err(IngestError::SchemaVersion {
            key: key.to_string(),
            found,
            expected,
        })
    }
}

/// Nanoseconds between two hops of a trace, if both are there and in order.
fn between(hops: &[(HopStage, u64)], from: HopStage, to: HopStage) -> Option<u64> {
    let at = |stage| hops.iter().find(|(s, _)| *s == stage).map(|(_, ns)| *ns);
    let (start, end) = (at(from)?, at(to)?);
    end.checked_sub(start)
}

impl VehicleView {
    pub fn new(vehicle: &str) -> Self {
        Self {
            vehicle: vehicle.to_string(),
            scene: None,
            verdicts: BTreeMap::new(),
            command: None,
            actuation: None,
            heartbeat: None,
            instruction: None,
            health: None,
            latencies: BTreeMap::new(),
            received: BTreeMap::new(),
            refused: 0,
            last_refusal: None,
            last_message_at: None,
        }
    }

    /// The key expression that covers every topic of this vehicle.
    pub fn key_expr(&self) -> String {
        format!("av/{}/*", self.vehicle)
    }

    /// Takes one zenoh sample; a refused one is counted and its reason kept and returned.
    pub fn ingest(&mut self, key: &str, payload: &[u8], now: Instant) -> Result<(), IngestError> {
        let result = self.ingest_inner(key, payload, now);
        if let Err(e) = &result {
            self.refused += 1;
            self.last_refusal = Some(e.to_string());
        }
        result
    }

    // Kept whole: one match arm per topic, so each topic's parse, checks and latency hops read side by side.
    fn ingest_inner(&mut self, key: &str, payload: &[u8], now: Instant) -> Result<(), IngestError> {
        let prefix = format!("av/{}/", self.vehicle);
        let Some(topic) = key.strip_prefix(&prefix) else {
            return Err(IngestError::ForeignKey {
                key: key.to_string(),
                vehicle: self.vehicle.clone(),
            });
        };
        let topic = TopicId::from_key(topic).ok_or_else(|| IngestError::UnknownTopic {
            key: key.to_string(),
        })?;
        match topic {
            TopicId::Scene => {
                let scene: SceneFrameJson = parse(key, payload)?;
                check_version(key, scene.schema_version)?;
                // The same bounds the vehicle enforces (vehicle count, text) before it is drawn.
                SceneFrame::try_from(&scene).map_err(|e| IngestError::Malformed {
                    key: key.to_string(),
                    detail: e.to_string(),
                })?;
                let hops = &scene.header.hops;
                if let Some(ns) = between(hops, HopStage::V2vReceived, HopStage::ScenePublished) {
                    self.record(Latency::Perception, ns);
                }
                self.scene = Some(Received {
                    message: scene,
                    at: now,
                });
            }
            TopicId::Verdict => {
                let verdict: ReasonerVerdictJson = parse(key, payload)?;
                check_version(key, verdict.schema_version)?;
                self.record(Latency::Reasoner, verdict.latency.total_ns);
                self.verdicts.insert(
                    verdict.hv_vehicle_id,
                    Received {
                        message: verdict,
                        at: now,
                    },
                );
            }
            TopicId::Command => {
                let command: ActorCommandJson = parse(key, payload)?;
                check_version(key, command.schema_version)?;
                let hops = &command.header.hops;
                if let Some(ns) =
                    between(hops, HopStage::ScenePublished, HopStage::CommandPublished)
                {
                    self.record(Latency::Actor, ns);
                }
                self.command = Some(Received {
                    message: command,
                    at: now,
                });
            }
            TopicId::Actuation => {
                let actuation: ActuationStateJson = parse(key, payload)?;
                check_version(key, actuation.schema_version)?;
                let hops = &actuation.header.hops;
                if let Some(ns) = between(
                    hops,
                    HopStage::CommandPublished,
                    HopStage::ActuationPublished,
                ) {
                    self.record(Latency::Actuation, ns);
                }
                // From the V2V packet where there was one (live), else from the scene.
                let end_to_end = between(hops, HopStage::V2vReceived, HopStage::ActuationPublished)
                    .or_else(|| {
                        between(hops, HopStage::ScenePublished, HopStage::ActuationPublished)
                    });
                if let Some(ns) = end_to_end {
                    self.record(Latency::EndToEnd, ns);
                }
                self.actuation = Some(Received {
                    message: actuation,
                    at: now,
                });
            }
            TopicId::ActuationHeartbeat => {
                let heartbeat: ActuationHeartbeatJson = parse(key, payload)?;
                check_version(key, heartbeat.schema_version)?;
                self.heartbeat = Some(Received {
                    message: heartbeat,
                    at: now,
                });
            }
            TopicId::Instruction => {
                let instruction: HvInstructionJson = parse(key, payload)?;
                check_version(key, instruction.schema_version)?;
                self.instruction = Some(Received {
                    message: instruction,
                    at: now,
                });
            }
            TopicId::Health => {
                let health: BridgeHealthJson = parse(key, payload)?;
                check_version(key, health.schema_version)?;
                self.health = Some(Received {
                    message: health,
                    at: now,
                });
            }
        }
        *self.received.entry(topic.key()).or_default() += 1;
        self.last_message_at = Some(now);
        Ok(())
    }

    fn record(&mut self, latency: Latency, ns: u64) {
        self.latencies.entry(latency).or_default().push(ns / 1_000);
    }

    /// The age of a message stamped `stamp_ns` on the vehicle's clock, by the bridge's newest
    /// heartbeat; `None` without one (or with stamps from another clock).
    pub fn vehicle_age(&self, stamp_ns: u64, now: Instant) -> Option<Duration> {
        let health = self.health.as_ref()?;
        let vehicle_now = health
            .message
            .monotonic_ns
            .checked_add(health.age(now).as_nanos() as u64)?;
        vehicle_now.checked_sub(stamp_ns).map(Duration::from_nanos)
    }

    /// How long nothing has arrived; `None` before the first message.
    pub fn silent_for(&self, now: Instant) -> Option<Duration> {
        self.last_message_at
            .map(|t| now.saturating_duration_since(t))
    }

    /// The human the Actor should be watching in the newest scene (highest risk), by the
    /// very rule the Actor uses.
    pub fn opponent_id(&self) -> Option<u32> {
        let scene = SceneFrame::try_from(&self.scene.as_ref()?.message).ok()?;
        let index = world_model::select_opponent(&scene).ok().flatten()?;
        Some(
            self.scene
                .as_ref()?
                .message
                .others
                .get(index)?
                .vehicle
                .vehicle_id,
        )
    }

    /// The style the Reasoner inferred for a human, if it said anything about it.
    pub fn style_of(&self, vehicle_id: u32) -> Option<DrivingStyle> {
        self.verdicts.get(&vehicle_id).map(|v| v.message.style)
    }
}

/// How the monitor judges freshness.
#[derive(Clone, Copy, Debug)]
pub struct Staleness {
    /// A topic that normally flows continuously (scene, command, actuation, health) is stale
    /// after this long without a message.
    pub stream_after: Duration,
}

impl Default for Staleness {
    fn default() -> Self {
        Self {
            stream_after: Duration::from_millis(1_000),
        }
    }
}
