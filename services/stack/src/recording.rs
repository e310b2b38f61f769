//! Recordings: a vehicle's topics into MCAP (JSON messages, a JSON Schema per topic: what
//! Foxglove and ROS 2 tooling open), from zenoh or straight from iceoryx2 on the vehicle, and
//! back onto zenoh at the recorded pace.

use crate::ipc::{Ipc, Reader, Topic};
use ipc_schema::mirror::{
    ActorCommandJson, ActuationStateJson, HvInstructionJson, ReasonerVerdictJson, SceneFrameJson,
};
use ipc_schema::{
    ActorCommand, ActuationState, HvInstruction, ReasonerVerdict, SceneFrame, SchemaError,
};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::io::BufWriter;
use std::path::Path;
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("MCAP {path}: {detail}")]
    Mcap { path: String, detail: String },
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("shared memory: {0}")]
    Ipc(#[from] crate::ipc::IpcError),
    #[error("{topic}: {detail}")]
    Payload { topic: &'static str, detail: String },
}

/// The JSON Schema of a topic's messages (the mirrors of `ipc_schema::mirror`).
pub fn schema_for(topic: &str) -> (&'static str, &'static str) {
    match topic {
        "scene" => ("actor_reasoner.SceneFrame", SCENE_SCHEMA),
        "verdict" => ("actor_reasoner.ReasonerVerdict", VERDICT_SCHEMA),
        "command" => ("actor_reasoner.ActorCommand", COMMAND_SCHEMA),
        "actuation" => ("actor_reasoner.ActuationState", ACTUATION_SCHEMA),
        "instruction" => ("actor_reasoner.HvInstruction", INSTRUCTION_SCHEMA),
        "health" => ("actor_reasoner.BridgeHealth", HEALTH_SCHEMA),
        _ => ("actor_reasoner.Unknown", r#"{"type": "object"}"#),
    }
}

const SCENE_SCHEMA: &str = r#"{"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "SceneFrame", "type": "object",
 "properties": {"schema_version": {"type": "integer"}, "header": {"type": "object"}, "scenario": {"type": "string"},
  "ego": {"type": "object"}, "others": {"type": "array", "items": {"type": "object", "properties": {"vehicle": {"type": "object"}, "conflict": {"type": "object"}}}}},
 "required": ["schema_version", "header", "scenario", "ego", "others"]}"#;
const VERDICT_SCHEMA: &str = r#"{"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "ReasonerVerdict", "type": "object",
 "properties": {"schema_version": {"type": "integer"}, "header": {"type": "object"}, "answered_scene_sequence": {"type": "integer"},
  "hv_vehicle_id": {"type": "integer"}, "intent": {"type": "string"}, "style": {"type": "string"}, "av_action": {"type": "string"},
  "is_fallback": {"type": "boolean"}, "ehmi": {"type": "object"}, "model_tag": {"type": "object"}, "latency": {"type": "object"}},
 "required": ["schema_version", "header", "hv_vehicle_id", "intent", "style", "av_action", "ehmi"]}"#;
const COMMAND_SCHEMA: &str = r#"{"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "ActorCommand", "type": "object",
 "properties": {"schema_version": {"type": "integer"}, "header": {"type": "object"}, "scene_sequence": {"type": "integer"},
  "meta_action": {"type": "string"}, "style_block": {"type": "string"}, "is_fallback": {"type": "boolean"},
  "acceleration_mps2": {"type": "number"}, "memory_record_id": {"type": ["integer", "null"]}, "retrieval_time_ns": {"type": "integer"}},
 "required": ["schema_version", "header", "meta_action", "style_block", "acceleration_mps2"]}"#;
const ACTUATION_SCHEMA: &str = r#"{"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "ActuationState", "type": "object",
 "properties": {"schema_version": {"type": "integer"}, "header": {"type": "object"}, "command_sequence": {"type": "integer"},
  "status": {"type": "string"}, "throttle_fraction": {"type": "number"}, "brake_fraction": {"type": "number"},
  "applied_acceleration_mps2": {"type": "number"}, "ehmi": {"type": "object"}},
 "required": ["schema_version", "header", "status", "throttle_fraction", "brake_fraction", "ehmi"]}"#;
const INSTRUCTION_SCHEMA: &str = r#"{"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "HvInstruction", "type": "object",
 "properties": {"schema_version": {"type": "integer"}, "header": {"type": "object"}, "vehicle_id": {"type": "integer"},
  "spoken_at_ns": {"type": "integer"}, "text": {"type": "object"}},
 "required": ["schema_version", "header", "vehicle_id", "text"]}"#;

const HEALTH_SCHEMA: &str = r#"{"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "BridgeHealth", "type": "object",
 "properties": {"schema_version": {"type": "integer"}, "monotonic_ns": {"type": "integer"}, "uptime_s": {"type": "number"},
  "topics": {"type": "array", "items": {"type": "object", "properties": {"topic": {"type": "string"}, "received": {"type": "integer"},
   "sent": {"type": "integer"}, "last_received_ago_ms": {"type": ["integer", "null"]}}}},
  "remote_instructions_accepted": {"type": "integer"}, "remote_instructions_refused": {"type": "integer"}},
 "required": ["schema_version", "monotonic_ns", "uptime_s", "topics"]}"#;

/// An MCAP file being written: one channel per zenoh key, created on its first message.
pub struct Recording {
    path: String,
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    channels: HashMap<String, u16>,
    sequences: HashMap<u16, u32>,
    pub counts: BTreeMap<String, u64>,
    last_log_time_ns: u64,
}

impl Recording {
    pub fn create(path: &Path) -> Result<Self, RecordingError> {
        let name = path.display().to_string();
        let file = std::fs::File::create(path).map_err(|source| RecordingError::Io {
            path: name.clone(),
            source,
        })?;
        let writer = mcap::WriteOptions::new()
            .profile("")
            .library("actor-reasoner")
            .create(BufWriter::new(file))
            .map_err(|e| RecordingError::Mcap {
                path: name.clone(),
                detail: e.to_string(),
            })?;
        Ok(Self {
            path: name,
            writer,
            channels: HashMap::new(),
            sequences: HashMap::new(),
            counts: BTreeMap::new(),
            last_log_time_ns: 0,
        })
    }

    fn mcap_error(&self, e: mcap::McapError) -> RecordingError {
        RecordingError::Mcap {
            path: self.path.clone(),
            detail: e.to_string(),
        }
    }

    /// Appends one message of `key`, received at `wall_ns` (ns since the Unix epoch; kept
    /// monotonic in the file even if the clock steps back).
    pub fn write(&mut self, key: &str, payload: &[u8], wall_ns: u64) -> Result<(), RecordingError> {
        let channel = match self.channels.get(key) {
            Some(c) => *c,
            None => {
                let topic = key.rsplit('/').next().unwrap_or(key);
                let (name, schema) = schema_for(topic);
                let schema_id = self
                    .writer
                    .add_schema(name, "jsonschema", schema.as_bytes())
                    .map_err(|e| self.mcap_error(e))?;
                let channel = self
                    .writer
                    .add_channel(schema_id, key, "json", &BTreeMap::new())
                    .map_err(|e| self.mcap_error(e))?;
                self.channels.insert(key.to_string(), channel);
                channel
            }
        };
        let log_time = wall_ns.max(self.last_log_time_ns);
        self.last_log_time_ns = log_time;
        let sequence = self.sequences.entry(channel).or_default();
        *sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: *sequence,
            log_time,
            publish_time: log_time,
        };
        self.writer
            .write_to_known_channel(&header, payload)
            .map_err(|e| self.mcap_error(e))?;
        *self.counts.entry(key.to_string()).or_default() += 1;
        Ok(())
    }

    /// Writes the summary and closes the file; the message count per key.
    pub fn finish(mut self) -> Result<BTreeMap<String, u64>, RecordingError> {
        self.writer.finish().map_err(|e| self.mcap_error(e))?;
        Ok(self.counts)
    }
}

fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Records every topic of `vehicle` from `session` into `out` until `stop` says so.
pub fn record(
    session: &zenoh::Session,
    vehicle: &str,
    out: &Path,
    mut stop: impl FnMut(&Recording) -> bool,
) -> Result<BTreeMap<String, u64>, RecordingError> {
    let subscriber = session
        .declare_subscriber(format!("av/{vehicle}/*"))
        .wait()
        .map_err(|e| RecordingError::Zenoh(e.to_string()))?;
    let mut recording = Recording::create(out)?;
    while !stop(&recording) {
        match subscriber.recv_timeout(Duration::from_millis(50)) {
            Ok(Some(sample)) => {
                let key = sample.key_expr().as_str().to_string();
                recording.write(&key, &sample.payload().to_bytes(), wall_ns())?;
            }
            Ok(None) => {}
            Err(e) => return Err(RecordingError::Zenoh(e.to_string())),
        }
    }
    recording.finish()
}

/// One local topic read for a recording.
struct Tap<T: Topic> {
    reader: Reader<T>,
    key: String,
}

impl<T: Topic> Tap<T> {
    fn new(ipc: &Ipc, vehicle: &str) -> Result<Self, RecordingError> {
        Ok(Self {
            reader: ipc.reader::<T>()?,
            key: format!("av/{vehicle}/{}", T::NAME),
        })
    }

    /// Writes every message that arrived as its JSON mirror; a corrupt one is counted, not
    /// written (the file holds only what a reader can parse).
    fn drain_into<J: Serialize>(
        &self,
        recording: &mut Recording,
        corrupt: &mut u64,
        to_json: impl Fn(&T) -> Result<J, SchemaError>,
    ) -> Result<(), RecordingError> {
        let mut messages = Vec::new();
        self.reader.drain(|m| messages.push(m))?;
        for message in &messages {
            match to_json(message) {
                Ok(json) => {
                    let bytes = serde_json::to_vec(&json).map_err(|e| RecordingError::Payload {
                        topic: T::NAME,
                        detail: e.to_string(),
                    })?;
                    recording.write(&self.key, &bytes, wall_ns())?;
                }
                Err(e) => {
                    *corrupt += 1;
                    tracing::warn!("not recording a {}: {e}", T::NAME);
                }
            }
        }
        Ok(())
    }
}

/// Records every topic straight from iceoryx2 (on the vehicle: no bridge, no rate limit, no
/// message lost while the reader keeps up) under the same keys the bridge uses, until `stop`
/// says so or the process is asked to terminate. The counts per key, and how many messages
/// were corrupt.
pub fn record_local(
    ipc: &Ipc,
    vehicle: &str,
    out: &Path,
    mut stop: impl FnMut(&Recording) -> bool,
) -> Result<(BTreeMap<String, u64>, u64), RecordingError> {
    let scenes = Tap::<SceneFrame>::new(ipc, vehicle)?;
    let commands = Tap::<ActorCommand>::new(ipc, vehicle)?;
    let actuation = Tap::<ActuationState>::new(ipc, vehicle)?;
    let verdicts = Tap::<ReasonerVerdict>::new(ipc, vehicle)?;
    let instructions = Tap::<HvInstruction>::new(ipc, vehicle)?;
    let mut recording = Recording::create(out)?;
    let mut corrupt = 0;
    // Each subscriber buffers 16 messages: at 100 Hz a 5 ms poll never lets one overflow.
    loop {
        let go_on = ipc.sleep(Duration::from_millis(5));
        scenes.drain_into(&mut recording, &mut corrupt, |m| {
            SceneFrameJson::try_from(m)
        })?;
        commands.drain_into(&mut recording, &mut corrupt, |m| {
            ActorCommandJson::try_from(m)
        })?;
        actuation.drain_into(&mut recording, &mut corrupt, |m| {
            ActuationStateJson::try_from(m)
        })?;
        verdicts.drain_into(&mut recording, &mut corrupt, |m| {
            ReasonerVerdictJson::try_from(m)
        })?;
        instructions.drain_into(&mut recording, &mut corrupt, |m| {
            HvInstructionJson::try_from(m)
        })?;
        if !go_on || stop(&recording) {
            break;
        }
    }
    Ok((recording.finish()?, corrupt))
}

/// Republishes a recording on `session` at `speed` times the recorded pace; the number of
/// messages sent.
pub fn replay(
    session: &zenoh::Session,
    path: &Path,
    speed: f64,
    mut stop: impl FnMut() -> bool,
) -> Result<u64, RecordingError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| RecordingError::Io {
        path: name.clone(),
        source,
    })?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| RecordingError::Mcap {
        path: name.clone(),
        detail: e.to_string(),
    })?;
    let started = Instant::now();
    let mut first: Option<u64> = None;
    let mut sent = 0;
    for message in stream {
        let message = message.map_err(|e| RecordingError::Mcap {
            path: name.clone(),
            detail: e.to_string(),
        })?;
        if stop() {
            break;
        }
        let first = *first.get_or_insert(message.log_time);
        let due = Duration::from_nanos(((message.log_time - first) as f64 / speed) as u64);
        if let Some(wait) = due.checked_sub(started.elapsed()) {
            std::thread::sleep(wait);
        }
        session
            .put(message.channel.topic.as_str(), message.data.as_ref())
            .wait()
            .map_err(|e| RecordingError::Zenoh(e.to_string()))?;
        sent += 1;
    }
    Ok(sent)
}
