//! Serde mirrors of the payloads, for JSON logs and remote monitors.
//!
//! A payload converts to its mirror with `TryFrom<&Payload>` (it validates the codes and text
//! that came through shared memory) and back with `TryFrom<&Mirror>` (it enforces the bounds:
//! too many vehicles is an error, over-long text is cut and flagged).

use crate::payloads::*;
use crate::{
    ActuationStatus, ConflictKind, DrivingStyle, HvIntent, MetaAction, ScenarioKind, SchemaError,
    VehicleRole,
};
use serde::{Deserialize, Serialize};

/// Version of the JSON layout; bumped whenever a mirror changes incompatibly (a field added
/// with a default, which older writers leave out, is not such a change).
pub const JSON_SCHEMA_VERSION: u32 = 1;

/// Text as it travels in JSON: the string plus whether it was cut to fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct TextJson {
    pub text: String,
    #[serde(default)]
    pub truncated: bool,
}

impl<const N: usize> TryFrom<&crate::BoundedText<N>> for TextJson {
    type Error = SchemaError;
    fn try_from(value: &crate::BoundedText<N>) -> Result<Self, SchemaError> {
        Ok(Self {
            text: value.as_str()?.to_owned(),
            truncated: value.was_truncated(),
        })
    }
}

impl TextJson {
    fn to_bounded<const N: usize>(&self) -> crate::BoundedText<N> {
        // Text cut upstream stays marked as cut.
        crate::BoundedText::<N>::new(&self.text).mark_truncated(self.truncated)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct HeaderJson {
    pub sequence: u64,
    pub stamp_ns: u64,
    /// (stage, CLOCK_MONOTONIC ns) of each hop; hops with unknown codes are left out.
    #[serde(default)]
    pub hops: Vec<(crate::HopStage, u64)>,
}

impl From<&MessageHeader> for HeaderJson {
    fn from(value: &MessageHeader) -> Self {
        Self {
            sequence: value.sequence,
            stamp_ns: value.stamp_ns,
            hops: value
                .trace
                .hops()
                .iter()
                .filter_map(|h| Some((h.stage().ok()?, h.monotonic_ns)))
                .collect(),
        }
    }
}

impl From<&HeaderJson> for MessageHeader {
    fn from(value: &HeaderJson) -> Self {
        let mut trace = crate::HopTrace::default();
        for (stage, ns) in &value.hops {
            trace.push(*stage, *ns);
        }
        Self {
            sequence: value.sequence,
            stamp_ns: value.stamp_ns,
            trace,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct VehicleStateJson {
    pub vehicle_id: u32,
    pub role: VehicleRole,
    pub route: TextJson,
    pub arc_length_m: f64,
    pub distance_to_destination_m: f64,
    pub position_x_m: f64,
    pub position_y_m: f64,
    pub heading_rad: f64,
    pub speed_mps: f64,
    pub acceleration_mps2: f64,
    pub length_m: f64,
    pub width_m: f64,
    /// Monotonic ns when the state was measured; 0 when unknown.
    #[serde(default)]
    pub measured_at_ns: u64,
}

impl TryFrom<&VehicleState> for VehicleStateJson {
    type Error = SchemaError;
    fn try_from(v: &VehicleState) -> Result<Self, SchemaError> {
        Ok(Self {
            vehicle_id: v.vehicle_id,
            role: v.role()?,
            route: TextJson::try_from(&v.route)?,
            arc_length_m: v.arc_length_m,
            distance_to_destination_m: v.distance_to_destination_m,
            position_x_m: v.position_x_m,
            position_y_m: v.position_y_m,
            heading_rad: v.heading_rad,
            speed_mps: v.speed_mps,
            acceleration_mps2: v.acceleration_mps2,
            length_m: v.length_m,
            width_m: v.width_m,
            measured_at_ns: v.measured_at_ns,
        })
    }
}

impl From<&VehicleStateJson> for VehicleState {
    fn from(v: &VehicleStateJson) -> Self {
        let mut state = VehicleState::new(v.vehicle_id, v.role, "");
        state.route = v.route.to_bounded();
        state.arc_length_m = v.arc_length_m;
        state.distance_to_destination_m = v.distance_to_destination_m;
        state.position_x_m = v.position_x_m;
        state.position_y_m = v.position_y_m;
        state.heading_rad = v.heading_rad;
        state.speed_mps = v.speed_mps;
        state.acceleration_mps2 = v.acceleration_mps2;
        state.length_m = v.length_m;
        state.width_m = v.width_m;
        state.measured_at_ns = v.measured_at_ns;
        state
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct ConflictDataJson {
    pub other_vehicle_id: u32,
    pub kind: ConflictKind,
    pub conflict_x_m: f64,
    pub conflict_y_m: f64,
    pub ego_distance_to_conflict_m: f64,
    pub other_distance_to_conflict_m: f64,
    pub ego_ttcp_s: f64,
    pub other_ttcp_s: f64,
    pub delta_ttcp_s: f64,
}

impl TryFrom<&ConflictData> for ConflictDataJson {
    type Error = SchemaError;
    fn try_from(c: &ConflictData) -> Result<Self, SchemaError> {
        Ok(Self {
            other_vehicle_id: c.other_vehicle_id,
            kind: c.kind()?,
            conflict_x_m: c.conflict_x_m,
            conflict_y_m: c.conflict_y_m,
            ego_distance_to_conflict_m: c.ego_distance_to_conflict_m,
            other_distance_to_conflict_m: c.other_distance_to_conflict_m,
            ego_ttcp_s: c.ego_ttcp_s,
            other_ttcp_s: c.other_ttcp_s,
            delta_ttcp_s: c.delta_ttcp_s,
        })
    }
}

impl From<&ConflictDataJson> for ConflictData {
    fn from(c: &ConflictDataJson) -> Self {
        let mut data = ConflictData::none(c.other_vehicle_id);
        data.set_kind(c.kind);
        data.conflict_x_m = c.conflict_x_m;
        data.conflict_y_m = c.conflict_y_m;
        data.ego_distance_to_conflict_m = c.ego_distance_to_conflict_m;
        data.other_distance_to_conflict_m = c.other_distance_to_conflict_m;
        data.ego_ttcp_s = c.ego_ttcp_s;
        data.other_ttcp_s = c.other_ttcp_s;
        data.delta_ttcp_s = c.delta_ttcp_s;
        data
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct OtherVehicleJson {
    pub vehicle: VehicleStateJson,
    pub conflict: ConflictDataJson,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct SceneFrameJson {
    pub schema_version: u32,
    pub header: HeaderJson,
    pub scenario: ScenarioKind,
    pub ego: VehicleStateJson,
    pub others: Vec<OtherVehicleJson>,
}

impl TryFrom<&SceneFrame> for SceneFrameJson {
    type Error = SchemaError;
    fn try_from(scene: &SceneFrame) -> Result<Self, SchemaError> {
        let others = scene
            .others()?
            .iter()
            .zip(scene.conflicts()?)
            .map(|(vehicle, conflict)| {
                Ok(OtherVehicleJson {
                    vehicle: VehicleStateJson::try_from(vehicle)?,
                    conflict: ConflictDataJson::try_from(conflict)?,
                })
            })
            .collect::<Result<Vec<_>, SchemaError>>()?;
        Ok(Self {
            schema_version: JSON_SCHEMA_VERSION,
            header: HeaderJson::from(&scene.header),
            scenario: scene.scenario()?,
            ego: VehicleStateJson::try_from(&scene.ego)?,
            others,
        })
    }
}

impl TryFrom<&SceneFrameJson> for SceneFrame {
    type Error = SchemaError;
    fn try_from(json: &SceneFrameJson) -> Result<Self, SchemaError> {
        check_version(json.schema_version)?;
        if json.others.len() > MAX_OTHER_VEHICLES {
            return Err(SchemaError::TooManyVehicles {
                count: json.others.len(),
                max: MAX_OTHER_VEHICLES,
            });
        }
        let mut scene = SceneFrame::new(json.scenario, VehicleState::from(&json.ego));
        scene.header = MessageHeader::from(&json.header);
        for other in &json.others {
            scene.push_other(
                VehicleState::from(&other.vehicle),
                ConflictData::from(&other.conflict),
            )?;
        }
        Ok(scene)
    }
}

fn check_version(found: u32) -> Result<(), SchemaError> {
    if found == JSON_SCHEMA_VERSION {
        Ok(())
    } else {
        Err(SchemaError::UnsupportedJsonVersion {
            found,
            supported: JSON_SCHEMA_VERSION,
        })
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct HvInstructionJson {
    pub schema_version: u32,
    pub header: HeaderJson,
    pub vehicle_id: u32,
    pub spoken_at_ns: u64,
    pub text: TextJson,
}

impl TryFrom<&HvInstruction> for HvInstructionJson {
    type Error = SchemaError;
    fn try_from(i: &HvInstruction) -> Result<Self, SchemaError> {
        Ok(Self {
            schema_version: JSON_SCHEMA_VERSION,
            header: HeaderJson::from(&i.header),
            vehicle_id: i.vehicle_id,
            spoken_at_ns: i.spoken_at_ns,
            text: TextJson::try_from(&i.text)?,
        })
    }
}

impl TryFrom<&HvInstructionJson> for HvInstruction {
    type Error = SchemaError;
    fn try_from(j: &HvInstructionJson) -> Result<Self, SchemaError> {
        check_version(j.schema_version)?;
        let mut instruction = HvInstruction::new(j.vehicle_id, j.spoken_at_ns, "");
        instruction.header = MessageHeader::from(&j.header);
        instruction.text = j.text.to_bounded();
        Ok(instruction)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct LatencySplitJson {
    pub prompt_ns: u64,
    pub prefill_ns: u64,
    pub decode_ns: u64,
    pub total_ns: u64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct ReasonerVerdictJson {
    pub schema_version: u32,
    pub header: HeaderJson,
    pub answered_scene_sequence: u64,
    pub hv_vehicle_id: u32,
    pub intent: HvIntent,
    pub style: DrivingStyle,
    pub av_action: MetaAction,
    pub is_fallback: bool,
    pub ehmi: TextJson,
    pub model_tag: TextJson,
    pub latency: LatencySplitJson,
}

impl TryFrom<&ReasonerVerdict> for ReasonerVerdictJson {
    type Error = SchemaError;
    fn try_from(v: &ReasonerVerdict) -> Result<Self, SchemaError> {
        Ok(Self {
            schema_version: JSON_SCHEMA_VERSION,
            header: HeaderJson::from(&v.header),
            answered_scene_sequence: v.answered_scene_sequence,
            hv_vehicle_id: v.hv_vehicle_id,
            intent: v.intent()?,
            style: v.style()?,
            av_action: v.av_action()?,
            is_fallback: v.is_fallback(),
            ehmi: TextJson::try_from(&v.ehmi)?,
            model_tag: TextJson::try_from(&v.model_tag)?,
            latency: LatencySplitJson {
                prompt_ns: v.latency.prompt_ns,
                prefill_ns: v.latency.prefill_ns,
                decode_ns: v.latency.decode_ns,
                total_ns: v.latency.total_ns,
            },
        })
    }
}

impl TryFrom<&ReasonerVerdictJson> for ReasonerVerdict {
    type Error = SchemaError;
    fn try_from(j: &ReasonerVerdictJson) -> Result<Self, SchemaError> {
        check_version(j.schema_version)?;
        let mut verdict = ReasonerVerdict::new(
            j.answered_scene_sequence,
            j.hv_vehicle_id,
            j.intent,
            j.style,
            j.av_action,
            "",
        );
        verdict.header = MessageHeader::from(&j.header);
        verdict.set_fallback(j.is_fallback);
        verdict.ehmi = j.ehmi.to_bounded();
        verdict.model_tag = j.model_tag.to_bounded();
        verdict.latency = LatencySplit {
            prompt_ns: j.latency.prompt_ns,
            prefill_ns: j.latency.prefill_ns,
            decode_ns: j.latency.decode_ns,
            total_ns: j.latency.total_ns,
        };
        Ok(verdict)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct ActorCommandJson {
    pub schema_version: u32,
    pub header: HeaderJson,
    pub scene_sequence: u64,
    pub meta_action: MetaAction,
    pub style_block: DrivingStyle,
    pub is_fallback: bool,
    /// The Actor heard no actuation heartbeat when it sent this.
    #[serde(default)]
    pub actuation_lost: bool,
    pub acceleration_mps2: f64,
    /// `None` when no memory record was used.
    pub memory_record_id: Option<u64>,
    pub retrieval_time_ns: u64,
}

impl TryFrom<&ActorCommand> for ActorCommandJson {
    type Error = SchemaError;
    fn try_from(c: &ActorCommand) -> Result<Self, SchemaError> {
        Ok(Self {
            schema_version: JSON_SCHEMA_VERSION,
            header: HeaderJson::from(&c.header),
            scene_sequence: c.scene_sequence,
            meta_action: c.meta_action()?,
            style_block: c.style_block()?,
            is_fallback: c.is_fallback(),
            actuation_lost: c.actuation_lost(),
            acceleration_mps2: c.acceleration_mps2,
            memory_record_id: (c.memory_record_id != NO_MEMORY_RECORD)
                .then_some(c.memory_record_id),
            retrieval_time_ns: c.retrieval_time_ns,
        })
    }
}

impl TryFrom<&ActorCommandJson> for ActorCommand {
    type Error = SchemaError;
    fn try_from(j: &ActorCommandJson) -> Result<Self, SchemaError> {
        check_version(j.schema_version)?;
        let mut command = ActorCommand::new(j.scene_sequence, j.meta_action, j.style_block);
        command.header = MessageHeader::from(&j.header);
        command.set_fallback(j.is_fallback);
        command.set_actuation_lost(j.actuation_lost);
        command.acceleration_mps2 = j.acceleration_mps2;
        command.memory_record_id = j.memory_record_id.unwrap_or(NO_MEMORY_RECORD);
        command.retrieval_time_ns = j.retrieval_time_ns;
        Ok(command)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct ActuationStateJson {
    pub schema_version: u32,
    pub header: HeaderJson,
    pub command_sequence: u64,
    pub status: ActuationStatus,
    pub throttle_fraction: f64,
    pub brake_fraction: f64,
    pub applied_acceleration_mps2: f64,
    pub ehmi: TextJson,
}

impl TryFrom<&ActuationState> for ActuationStateJson {
    type Error = SchemaError;
    fn try_from(a: &ActuationState) -> Result<Self, SchemaError> {
        Ok(Self {
            schema_version: JSON_SCHEMA_VERSION,
            header: HeaderJson::from(&a.header),
            command_sequence: a.command_sequence,
            status: a.status()?,
            throttle_fraction: a.throttle_fraction,
            brake_fraction: a.brake_fraction,
            applied_acceleration_mps2: a.applied_acceleration_mps2,
            ehmi: TextJson::try_from(&a.ehmi)?,
        })
    }
}

impl TryFrom<&ActuationStateJson> for ActuationState {
    type Error = SchemaError;
    fn try_from(j: &ActuationStateJson) -> Result<Self, SchemaError> {
        check_version(j.schema_version)?;
        let mut state = ActuationState::new(j.command_sequence, j.status);
        state.header = MessageHeader::from(&j.header);
        state.throttle_fraction = j.throttle_fraction;
        state.brake_fraction = j.brake_fraction;
        state.applied_acceleration_mps2 = j.applied_acceleration_mps2;
        state.ehmi = j.ehmi.to_bounded();
        Ok(state)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct ActuationHeartbeatJson {
    pub schema_version: u32,
    pub header: HeaderJson,
    pub status: ActuationStatus,
    pub period_ns: u64,
}

impl TryFrom<&ActuationHeartbeat> for ActuationHeartbeatJson {
    type Error = SchemaError;
    fn try_from(h: &ActuationHeartbeat) -> Result<Self, SchemaError> {
        Ok(Self {
            schema_version: JSON_SCHEMA_VERSION,
            header: HeaderJson::from(&h.header),
            status: h.status()?,
            period_ns: h.period_ns,
        })
    }
}

impl TryFrom<&ActuationHeartbeatJson> for ActuationHeartbeat {
    type Error = SchemaError;
    fn try_from(j: &ActuationHeartbeatJson) -> Result<Self, SchemaError> {
        check_version(j.schema_version)?;
        let mut beat = ActuationHeartbeat::new(j.status, j.period_ns);
        beat.header = MessageHeader::from(&j.header);
        Ok(beat)
    }
}

/// What the bridge saw of one local topic.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct TopicHealthJson {
    pub topic: String,
    /// Messages read from shared memory since the bridge started.
    pub received: u64,
    /// Messages forwarded to zenoh (fewer when rate-limited or nobody listens).
    pub sent: u64,
    /// How long ago the newest message arrived locally; `None` before the first one.
    pub last_received_ago_ms: Option<u64>,
}

/// The bridge's heartbeat on zenoh `av/<vehicle>/health`, about once a second: what it sees
/// of each local topic, so a monitor can tell a quiet vehicle from a silent service and a
/// rate-limited link from a dead one. It exists only on zenoh (no shared-memory payload).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct BridgeHealthJson {
    pub schema_version: u32,
    /// The vehicle's CLOCK_MONOTONIC when this was sent: lets a monitor age messages by the
    /// stamps in their headers rather than by when they reached it.
    pub monotonic_ns: u64,
    pub uptime_s: f64,
    pub topics: Vec<TopicHealthJson>,
    pub remote_instructions_accepted: u64,
    pub remote_instructions_refused: u64,
    /// No actuation heartbeat for longer than `actuation.heartbeat_timeout_ms` (after one was
    /// heard): the vehicle's controller is hung or dead. The bridge reports the change at once.
    #[serde(default)]
    pub actuation_lost: bool,
}
