//! The stack's topics, listed once. Every process and tool that names a topic — the iceoryx2
//! services (`stack::ipc`), the zenoh bridge, `record` and `replay`, the monitor and `profile`
//! — reads this table, so a topic added here is carried everywhere.
//!
//! Each topic lives under `av/<vehicle>/<key>`, on iceoryx2 on the vehicle and on zenoh beyond
//! it. Its messages travel in shared memory as the `#[repr(C)]` payload and in JSON as the
//! payload's mirror ([`crate::mirror`]); the JSON Schema of a topic is derived from the mirror
//! type (feature `json-schema`), so it cannot disagree with what is written.

use crate::SchemaError;
use serde::Serialize;
use serde::de::DeserializeOwned;

/// A topic of the stack.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TopicId {
    /// Scene frames from perception (100 Hz).
    Scene,
    /// A human's words, from perception (V2V) or the bridge (remote).
    Instruction,
    /// The Reasoner's verdicts: intent, style, eHMI message.
    Verdict,
    /// The Actor's action on every scene.
    Command,
    /// What actuation applies and shows.
    Actuation,
    /// Actuation's liveness, from its control loop.
    ActuationHeartbeat,
    /// The bridge's heartbeat; exists on zenoh only (no shared-memory payload).
    Health,
}

impl TopicId {
    pub const ALL: [TopicId; 7] = [
        TopicId::Scene,
        TopicId::Verdict,
        TopicId::Command,
        TopicId::Actuation,
        TopicId::ActuationHeartbeat,
        TopicId::Instruction,
        TopicId::Health,
    ];

    /// The topic's key below `av/<vehicle>/`.
    pub const fn key(self) -> &'static str {
        match self {
            TopicId::Scene => "scene",
            TopicId::Instruction => "instruction",
            TopicId::Verdict => "verdict",
            TopicId::Command => "command",
            TopicId::Actuation => "actuation",
            TopicId::ActuationHeartbeat => "actuation_heartbeat",
            TopicId::Health => "health",
        }
    }

    pub fn from_key(key: &str) -> Option<TopicId> {
        TopicId::ALL.into_iter().find(|t| t.key() == key)
    }

    /// The service that publishes it on the vehicle.
    pub const fn producer(self) -> &'static str {
        match self {
            TopicId::Scene | TopicId::Instruction => "perception",
            TopicId::Verdict => "reasoner",
            TopicId::Command => "actor",
            TopicId::Actuation | TopicId::ActuationHeartbeat => "actuation",
            TopicId::Health => "bridge",
        }
    }

    /// True for the topics that travel in shared memory (every one but the bridge's health).
    pub const fn is_local(self) -> bool {
        !matches!(self, TopicId::Health)
    }

    /// The name of its message type in recordings (MCAP schema name).
    pub const fn schema_name(self) -> &'static str {
        match self {
            TopicId::Scene => "actor_reasoner.SceneFrame",
            TopicId::Instruction => "actor_reasoner.HvInstruction",
            TopicId::Verdict => "actor_reasoner.ReasonerVerdict",
            TopicId::Command => "actor_reasoner.ActorCommand",
            TopicId::Actuation => "actor_reasoner.ActuationState",
            TopicId::ActuationHeartbeat => "actor_reasoner.ActuationHeartbeat",
            TopicId::Health => "actor_reasoner.BridgeHealth",
        }
    }

    /// The JSON Schema of its messages, derived from the mirror type.
    #[cfg(feature = "json-schema")]
    pub fn json_schema(self) -> serde_json::Value {
        use crate::mirror::*;
        let schema = match self {
            TopicId::Scene => schemars::schema_for!(SceneFrameJson),
            TopicId::Instruction => schemars::schema_for!(HvInstructionJson),
            TopicId::Verdict => schemars::schema_for!(ReasonerVerdictJson),
            TopicId::Command => schemars::schema_for!(ActorCommandJson),
            TopicId::Actuation => schemars::schema_for!(ActuationStateJson),
            TopicId::ActuationHeartbeat => schemars::schema_for!(ActuationHeartbeatJson),
            TopicId::Health => schemars::schema_for!(BridgeHealthJson),
        };
        schema.to_value()
    }
}

impl std::fmt::Display for TopicId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.key())
    }
}

/// A shared-memory payload: the topic it travels on and its JSON mirror.
pub trait TopicPayload: Sized + 'static {
    const TOPIC: TopicId;
    type Json: Serialize + DeserializeOwned + for<'a> TryFrom<&'a Self, Error = SchemaError>;
    /// The payload of a mirror, bounds enforced.
    fn from_json(json: &Self::Json) -> Result<Self, SchemaError>;
    fn header(&self) -> &crate::MessageHeader;
    fn header_mut(&mut self) -> &mut crate::MessageHeader;
}

macro_rules! topic_payload {
    ($payload:ident, $json:ident, $topic:ident) => {
        impl TopicPayload for crate::$payload {
            const TOPIC: TopicId = TopicId::$topic;
            type Json = crate::mirror::$json;
            fn from_json(json: &Self::Json) -> Result<Self, SchemaError> {
                Self::try_from(json)
            }
            fn header(&self) -> &crate::MessageHeader {
                &self.header
            }
            fn header_mut(&mut self) -> &mut crate::MessageHeader {
                &mut self.header
            }
        }
    };
}

topic_payload!(SceneFrame, SceneFrameJson, Scene);
topic_payload!(HvInstruction, HvInstructionJson, Instruction);
topic_payload!(ReasonerVerdict, ReasonerVerdictJson, Verdict);
topic_payload!(ActorCommand, ActorCommandJson, Command);
topic_payload!(ActuationState, ActuationStateJson, Actuation);
topic_payload!(
    ActuationHeartbeat,
    ActuationHeartbeatJson,
    ActuationHeartbeat
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_unique_and_round_trip() {
        for topic in TopicId::ALL {
            assert_eq!(TopicId::from_key(topic.key()), Some(topic));
        }
        assert_eq!(TopicId::from_key("nope"), None);
    }

    #[cfg(feature = "json-schema")]
    #[test]
    fn every_schema_names_its_required_fields() {
        for topic in TopicId::ALL {
            let schema = topic.json_schema();
            let required = schema["required"].as_array().expect("required list");
            assert!(
                required.iter().any(|f| f == "schema_version"),
                "{topic}: {schema}"
            );
        }
    }
}
