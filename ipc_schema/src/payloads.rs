//! The payloads published over iceoryx2. All are `#[repr(C)]`, fixed size and free of
//! pointers; enumerations travel as `u8` codes and are decoded by accessor methods.

use crate::text::BoundedText;
use crate::trace::HopTrace;
use crate::{
    ActuationStatus, ConflictKind, DrivingStyle, HvIntent, MetaAction, ScenarioKind, SchemaError,
    VehicleRole,
};
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Most other vehicles a scene frame carries besides the ego vehicle.
pub const MAX_OTHER_VEHICLES: usize = 16;
/// TTCP of a vehicle that never reaches the conflict point (stopped or stopping short).
pub const TTCP_NEVER_S: f64 = 1.0e4;
/// `ActorCommand::memory_record_id` when no memory record was used.
pub const NO_MEMORY_RECORD: u64 = u64::MAX;

pub type RouteName = BoundedText<32>;
pub type InstructionText = BoundedText<256>;
pub type EhmiText = BoundedText<64>;
pub type ModelTag = BoundedText<48>;

/// Sequence number and time stamp of every message.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
pub struct MessageHeader {
    /// Per-publisher counter, strictly increasing.
    pub sequence: u64,
    /// Time of the data (simulated or monotonic clock), nanoseconds.
    pub stamp_ns: u64,
    /// The hops this message (and the messages it was computed from) passed.
    pub trace: HopTrace,
}

impl MessageHeader {
    /// Makes this message a continuation of `source`: its data time and hops, then the hop
    /// at which `source` was received and the one at which this message leaves (now).
    pub fn continue_from(
        &mut self,
        source: &MessageHeader,
        received: (crate::HopStage, u64),
        leaving: crate::HopStage,
    ) {
        self.stamp_ns = source.stamp_ns;
        self.trace = source.trace;
        self.trace.push(received.0, received.1);
        self.trace.push(leaving, crate::monotonic_ns());
    }
}

/// One vehicle as perception sees it, along its own route.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("actor_reasoner::VehicleState.v2")]
pub struct VehicleState {
    pub vehicle_id: u32,
    role: u8,
    reserved: [u8; 3],
    pub route: RouteName,
    pub arc_length_m: f64,
    pub distance_to_destination_m: f64,
    pub position_x_m: f64,
    pub position_y_m: f64,
    pub heading_rad: f64,
    pub speed_mps: f64,
    pub acceleration_mps2: f64,
    pub length_m: f64,
    pub width_m: f64,
    /// When the state was measured (the sender's CAM generation time, on this host's
    /// monotonic clock): a track dead-reckoned since is this old, however fresh the scene.
    /// 0 when unknown (the in-process simulator, which measures every step).
    pub measured_at_ns: u64,
}

impl VehicleState {
    pub fn new(vehicle_id: u32, role: VehicleRole, route: &str) -> Self {
        Self {
            vehicle_id,
            role: role.code(),
            reserved: [0; 3],
            route: RouteName::new(route),
            arc_length_m: 0.0,
            distance_to_destination_m: 0.0,
            position_x_m: 0.0,
            position_y_m: 0.0,
            heading_rad: 0.0,
            speed_mps: 0.0,
            acceleration_mps2: 0.0,
            length_m: 4.0,
            width_m: 2.0,
            measured_at_ns: 0,
        }
    }

    /// How old the measurement is at monotonic time `now_ns` (`None` when unknown).
    pub fn data_age_ns(&self, now_ns: u64) -> Option<u64> {
        (self.measured_at_ns != 0).then(|| now_ns.saturating_sub(self.measured_at_ns))
    }

    pub fn role(&self) -> Result<VehicleRole, SchemaError> {
        VehicleRole::try_from(self.role)
    }

    pub fn set_role(&mut self, role: VehicleRole) {
        self.role = role.code();
    }
}

impl Default for VehicleState {
    fn default() -> Self {
        Self::new(0, VehicleRole::Hv, "")
    }
}

/// The ego vehicle's conflict with one other vehicle.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
pub struct ConflictData {
    pub other_vehicle_id: u32,
    kind: u8,
    reserved: [u8; 3],
    pub conflict_x_m: f64,
    pub conflict_y_m: f64,
    /// Arc length still to drive to the conflict point (negative once past it).
    pub ego_distance_to_conflict_m: f64,
    pub other_distance_to_conflict_m: f64,
    /// Times to reach the conflict point; [`TTCP_NEVER_S`] if a vehicle never arrives.
    pub ego_ttcp_s: f64,
    pub other_ttcp_s: f64,
    /// `other_ttcp_s - ego_ttcp_s`: positive when the ego vehicle arrives first.
    pub delta_ttcp_s: f64,
}

impl ConflictData {
    pub fn none(other_vehicle_id: u32) -> Self {
        Self {
            other_vehicle_id,
            kind: ConflictKind::None.code(),
            reserved: [0; 3],
            conflict_x_m: 0.0,
            conflict_y_m: 0.0,
            ego_distance_to_conflict_m: 0.0,
            other_distance_to_conflict_m: 0.0,
            ego_ttcp_s: TTCP_NEVER_S,
            other_ttcp_s: TTCP_NEVER_S,
            delta_ttcp_s: 0.0,
        }
    }

    pub fn kind(&self) -> Result<ConflictKind, SchemaError> {
        ConflictKind::try_from(self.kind)
    }

    pub fn set_kind(&mut self, kind: ConflictKind) {
        self.kind = kind.code();
    }
}

impl Default for ConflictData {
    fn default() -> Self {
        Self::none(0)
    }
}

/// Ego plus up to [`MAX_OTHER_VEHICLES`] others; `conflicts[i]` pairs the ego with `others[i]`.
#[repr(C)]
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[type_name("actor_reasoner::SceneFrame.v3")]
pub struct SceneFrame {
    pub header: MessageHeader,
    scenario: u8,
    reserved: [u8; 3],
    other_count: u32,
    pub ego: VehicleState,
    others: [VehicleState; MAX_OTHER_VEHICLES],
    conflicts: [ConflictData; MAX_OTHER_VEHICLES],
}

impl SceneFrame {
    pub fn new(scenario: ScenarioKind, ego: VehicleState) -> Self {
        Self {
            header: MessageHeader::default(),
            scenario: scenario.code(),
            reserved: [0; 3],
            other_count: 0,
            ego,
            others: [VehicleState::default(); MAX_OTHER_VEHICLES],
            conflicts: [ConflictData::default(); MAX_OTHER_VEHICLES],
        }
    }

    pub fn scenario(&self) -> Result<ScenarioKind, SchemaError> {
        ScenarioKind::try_from(self.scenario)
    }

    fn checked_count(&self) -> Result<usize, SchemaError> {
        let count = self.other_count as usize;
        if count > MAX_OTHER_VEHICLES {
            return Err(SchemaError::TooManyVehicles {
                count,
                max: MAX_OTHER_VEHICLES,
            });
        }
        Ok(count)
    }

    pub fn others(&self) -> Result<&[VehicleState], SchemaError> {
        Ok(&self.others[..self.checked_count()?])
    }

    pub fn others_mut(&mut self) -> Result<&mut [VehicleState], SchemaError> {
        let count = self.checked_count()?;
        Ok(&mut self.others[..count])
    }

    pub fn conflicts(&self) -> Result<&[ConflictData], SchemaError> {
        Ok(&self.conflicts[..self.checked_count()?])
    }

    pub fn clear_others(&mut self) {
        self.other_count = 0;
    }

    /// Adds another vehicle and the ego's conflict with it.
    pub fn push_other(
        &mut self,
        vehicle: VehicleState,
        conflict: ConflictData,
    ) -> Result<(), SchemaError> {
        let count = self.checked_count()?;
        if count == MAX_OTHER_VEHICLES {
            return Err(SchemaError::TooManyVehicles {
                count: count + 1,
                max: MAX_OTHER_VEHICLES,
            });
        }
        self.others[count] = vehicle;
        self.conflicts[count] = conflict;
        self.other_count += 1;
        Ok(())
    }
}

/// Words a human driver said, as text.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("actor_reasoner::HvInstruction.v2")]
pub struct HvInstruction {
    pub header: MessageHeader,
    pub vehicle_id: u32,
    reserved: [u8; 4],
    /// When the human said it (same clock as `header.stamp_ns`).
    pub spoken_at_ns: u64,
    pub text: InstructionText,
}

impl HvInstruction {
    pub fn new(vehicle_id: u32, spoken_at_ns: u64, text: &str) -> Self {
        Self {
            header: MessageHeader::default(),
            vehicle_id,
            reserved: [0; 4],
            spoken_at_ns,
            text: InstructionText::new(text),
        }
    }
}

/// Where the Reasoner spent its time on one verdict.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
pub struct LatencySplit {
    pub prompt_ns: u64,
    pub prefill_ns: u64,
    pub decode_ns: u64,
    pub total_ns: u64,
}

/// The Reasoner's answer about one HV.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("actor_reasoner::ReasonerVerdict.v2")]
pub struct ReasonerVerdict {
    pub header: MessageHeader,
    /// `header.sequence` of the scene this verdict answered.
    pub answered_scene_sequence: u64,
    pub hv_vehicle_id: u32,
    intent: u8,
    style: u8,
    av_action: u8,
    /// Non-zero when the model's answer was unusable and a safe default was substituted.
    is_fallback: u8,
    pub ehmi: EhmiText,
    pub model_tag: ModelTag,
    pub latency: LatencySplit,
}

impl ReasonerVerdict {
    pub fn new(
        answered_scene_sequence: u64,
        hv_vehicle_id: u32,
        intent: HvIntent,
        style: DrivingStyle,
        av_action: MetaAction,
        ehmi: &str,
    ) -> Self {
        Self {
            header: MessageHeader::default(),
            answered_scene_sequence,
            hv_vehicle_id,
            intent: intent.code(),
            style: style.code(),
            av_action: av_action.code(),
            is_fallback: 0,
            ehmi: EhmiText::new(ehmi),
            model_tag: ModelTag::empty(),
            latency: LatencySplit::default(),
        }
    }

    pub fn intent(&self) -> Result<HvIntent, SchemaError> {
        HvIntent::try_from(self.intent)
    }

    pub fn style(&self) -> Result<DrivingStyle, SchemaError> {
        DrivingStyle::try_from(self.style)
    }

    pub fn av_action(&self) -> Result<MetaAction, SchemaError> {
        MetaAction::try_from(self.av_action)
    }

    pub fn is_fallback(&self) -> bool {
        self.is_fallback != 0
    }

    pub fn set_fallback(&mut self, fallback: bool) {
        self.is_fallback = u8::from(fallback);
    }
}

/// The Actor's decision for one scene.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("actor_reasoner::ActorCommand.v3")]
pub struct ActorCommand {
    pub header: MessageHeader,
    pub scene_sequence: u64,
    meta_action: u8,
    /// Memory block the Actor searched.
    style_block: u8,
    /// Non-zero when no memory applied and the fail-safe action was taken.
    is_fallback: u8,
    /// Non-zero when the Actor hears no actuation heartbeat: nothing may be executing this.
    actuation_lost: u8,
    reserved: [u8; 4],
    pub acceleration_mps2: f64,
    /// [`NO_MEMORY_RECORD`] when no record was used.
    pub memory_record_id: u64,
    pub retrieval_time_ns: u64,
}

impl ActorCommand {
    pub fn new(scene_sequence: u64, action: MetaAction, style_block: DrivingStyle) -> Self {
        Self {
            header: MessageHeader::default(),
            scene_sequence,
            meta_action: action.code(),
            style_block: style_block.code(),
            is_fallback: 0,
            actuation_lost: 0,
            reserved: [0; 4],
            acceleration_mps2: action.acceleration_mps2(),
            memory_record_id: NO_MEMORY_RECORD,
            retrieval_time_ns: 0,
        }
    }

    pub fn meta_action(&self) -> Result<MetaAction, SchemaError> {
        MetaAction::try_from(self.meta_action)
    }

    pub fn style_block(&self) -> Result<DrivingStyle, SchemaError> {
        DrivingStyle::try_from(self.style_block)
    }

    pub fn is_fallback(&self) -> bool {
        self.is_fallback != 0
    }

    pub fn set_fallback(&mut self, fallback: bool) {
        self.is_fallback = u8::from(fallback);
    }

    pub fn actuation_lost(&self) -> bool {
        self.actuation_lost != 0
    }

    pub fn set_actuation_lost(&mut self, lost: bool) {
        self.actuation_lost = u8::from(lost);
    }
}

/// What actuation applied and what the eHMI shows.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("actor_reasoner::ActuationState.v2")]
pub struct ActuationState {
    pub header: MessageHeader,
    /// `header.sequence` of the command being executed.
    pub command_sequence: u64,
    status: u8,
    reserved: [u8; 7],
    /// 0..=1
    pub throttle_fraction: f64,
    /// 0..=1
    pub brake_fraction: f64,
    pub applied_acceleration_mps2: f64,
    pub ehmi: EhmiText,
}

impl ActuationState {
    pub fn new(command_sequence: u64, status: ActuationStatus) -> Self {
        Self {
            header: MessageHeader::default(),
            command_sequence,
            status: status.code(),
            reserved: [0; 7],
            throttle_fraction: 0.0,
            brake_fraction: 0.0,
            applied_acceleration_mps2: 0.0,
            ehmi: EhmiText::empty(),
        }
    }

    pub fn status(&self) -> Result<ActuationStatus, SchemaError> {
        ActuationStatus::try_from(self.status)
    }

    pub fn set_status(&mut self, status: ActuationStatus) {
        self.status = status.code();
    }
}

/// Actuation's heartbeat, sent from its control loop on every output (`actuation.rate_hz`):
/// a hung controller stops beating, and whoever listens (the Actor, the bridge, the vehicle
/// simulator) knows within `actuation.heartbeat_timeout_ms`, long before systemd's watchdog.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("actor_reasoner::ActuationHeartbeat.v1")]
pub struct ActuationHeartbeat {
    pub header: MessageHeader,
    status: u8,
    reserved: [u8; 7],
    /// The period the controller promises to beat at.
    pub period_ns: u64,
}

impl ActuationHeartbeat {
    pub fn new(status: ActuationStatus, period_ns: u64) -> Self {
        Self {
            header: MessageHeader::default(),
            status: status.code(),
            reserved: [0; 7],
            period_ns,
        }
    }

    pub fn status(&self) -> Result<ActuationStatus, SchemaError> {
        ActuationStatus::try_from(self.status)
    }
}
