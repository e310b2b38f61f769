//! Recordings: a vehicle's topics into MCAP (JSON messages, a JSON Schema per topic: what
//! Foxglove and ROS 2 tooling open), from zenoh or straight from iceoryx2 on the vehicle, and
//! back onto zenoh at the recorded pace.

use ipc_schema::{
    ActorCommand, ActuationHeartbeat, ActuationState, HvInstruction, ReasonerVerdict, SceneFrame,
    TopicId, TopicPayload,
};
use stack::ipc::{Ipc, Reader, Topic};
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
    Ipc(#[from] stack::ipc::IpcError),
    #[error("{topic}: {detail}")]
    Payload { topic: &'static str, detail: String },
}

/// The MCAP schema name and JSON Schema of the messages on zenoh key `key` (derived from the
/// topic's mirror type; an unknown key gets an open object schema).
pub fn schema_for(key: &str) -> (&'static str, String) {
    let topic = key.rsplit('/').next().unwrap_or(key);
    match TopicId::from_key(topic) {
        Some(t) => (t.schema_name(), t.json_schema().to_string()),
        None => (
            "actor_reasoner.Unknown",
            r#"{"type": "object"}"#.to_string(),
        ),
    }
}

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
                let (name, schema) = schema_for(key);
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
    fn drain_into(
        &self,
        recording: &mut Recording,
        corrupt: &mut u64,
    ) -> Result<(), RecordingError> {
        let mut messages = Vec::new();
        self.reader.drain(|m| messages.push(m))?;
        for message in &messages {
            match <T as TopicPayload>::Json::try_from(message) {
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
    let heartbeats = Tap::<ActuationHeartbeat>::new(ipc, vehicle)?;
    let verdicts = Tap::<ReasonerVerdict>::new(ipc, vehicle)?;
    let instructions = Tap::<HvInstruction>::new(ipc, vehicle)?;
    let mut recording = Recording::create(out)?;
    let mut corrupt = 0;
    // Each subscriber buffers 16 messages: at 100 Hz a 5 ms poll never lets one overflow.
    loop {
        let go_on = ipc.sleep(Duration::from_millis(5));
        scenes.drain_into(&mut recording, &mut corrupt)?;
        commands.drain_into(&mut recording, &mut corrupt)?;
        actuation.drain_into(&mut recording, &mut corrupt)?;
        heartbeats.drain_into(&mut recording, &mut corrupt)?;
        verdicts.drain_into(&mut recording, &mut corrupt)?;
        instructions.drain_into(&mut recording, &mut corrupt)?;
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
