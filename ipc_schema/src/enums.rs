//! Enumerations shared by every process. In shared memory they travel as their `u8` code
//! (an out-of-range discriminant read into a Rust enum would be undefined behaviour), and are
//! decoded with `TryFrom<u8>`, which names the field on failure.

use crate::SchemaError;
use serde::{Deserialize, Serialize};

macro_rules! wire_enum {
    ($(#[$meta:meta])* $name:ident, $field:literal { $($(#[$vmeta:meta])* $variant:ident = $code:literal => $text:literal),+ $(,)? }) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        #[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
        #[serde(rename_all = "snake_case")]
        #[repr(u8)]
        pub enum $name {
            $($(#[$vmeta])* $variant = $code),+
        }

        impl $name {
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            pub const fn code(self) -> u8 {
                self as u8
            }

            pub const fn as_str(self) -> &'static str {
                match self {
                    $($name::$variant => $text),+
                }
            }
        }

        impl TryFrom<u8> for $name {
            type Error = SchemaError;

            fn try_from(code: u8) -> Result<Self, SchemaError> {
                match code {
                    $($code => Ok($name::$variant),)+
                    _ => Err(SchemaError::UnknownCode { field: $field, code }),
                }
            }
        }

        impl std::str::FromStr for $name {
            type Err = SchemaError;

            fn from_str(text: &str) -> Result<Self, SchemaError> {
                match text {
                    $($text => Ok($name::$variant),)+
                    _ => Err(SchemaError::UnknownName {
                        field: $field,
                        name: text.to_owned(),
                        allowed: &[$($text),+],
                    }),
                }
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }
    };
}

wire_enum!(
    /// The three scenario families of the paper.
    ScenarioKind, "scenario" {
        Intersection = 0 => "intersection",
        Roundabout = 1 => "roundabout",
        Merge = 2 => "merge",
    }
);

wire_enum!(
    /// Who drives a vehicle.
    VehicleRole, "role" {
        /// The autonomous vehicle (ego).
        Av = 0 => "av",
        /// A human-driven vehicle.
        Hv = 1 => "hv",
    }
);

wire_enum!(
    /// The AV's meta-actions; see [`MetaAction::acceleration_mps2`].
    MetaAction, "meta_action" {
        Idle = 0 => "idle",
        Faster = 1 => "faster",
        Slower = 2 => "slower",
    }
);

impl MetaAction {
    /// Longitudinal acceleration of the reference controller for this meta-action.
    pub const fn acceleration_mps2(self) -> f64 {
        match self {
            MetaAction::Idle => 0.0,
            MetaAction::Faster => 2.0,
            MetaAction::Slower => -4.0,
        }
    }

    /// The eHMI message a rule shows for this action: what actuation displays when the
    /// Reasoner's message does not match the executed action, and the Reasoner's fallback.
    pub const fn rule_message(self) -> &'static str {
        match self {
            MetaAction::Slower => "I am slowing down, you go first",
            MetaAction::Faster => "I will go first",
            MetaAction::Idle => "I am keeping my speed",
        }
    }
}

wire_enum!(
    /// A human driver's style, as the paper partitions memory by it.
    DrivingStyle, "style" {
        Aggressive = 0 => "aggressive",
        /// "normal" in the reference code, "general" in the paper.
        General = 1 => "general",
        Conservative = 2 => "conservative",
    }
);

wire_enum!(
    /// What a human driver means to do at the conflict.
    HvIntent, "intent" {
        Unknown = 0 => "unknown",
        /// The human lets the AV go first.
        Yield = 1 => "yield",
        /// The human goes first.
        Rush = 2 => "rush",
    }
);

wire_enum!(
    /// How two routes meet.
    ConflictKind, "conflict_kind" {
        /// No shared conflict point.
        None = 0 => "none",
        Crossing = 1 => "crossing",
        Merging = 2 => "merging",
    }
);

wire_enum!(
    /// What actuation is doing and why.
    ActuationStatus, "actuation_status" {
        /// Following fresh commands.
        Nominal = 0 => "nominal",
        /// Commands went stale: braking to a controlled stop.
        StaleCommandBraking = 1 => "stale_command_braking",
        /// Standing still after a fail-safe stop.
        SafeStop = 2 => "safe_stop",
    }
);

wire_enum!(
    /// A point a message passed on its way through the stack (see [`crate::HopTrace`]).
    HopStage, "hop_stage" {
        /// Perception received the V2V packet the scene was built from.
        V2vReceived = 0 => "v2v_received",
        ScenePublished = 1 => "scene_published",
        ActorReceived = 2 => "actor_received",
        CommandPublished = 3 => "command_published",
        ActuationReceived = 4 => "actuation_received",
        ActuationPublished = 5 => "actuation_published",
        ReasonerReceived = 6 => "reasoner_received",
        VerdictPublished = 7 => "verdict_published",
        InstructionPublished = 8 => "instruction_published",
    }
);
