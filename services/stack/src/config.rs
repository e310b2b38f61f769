//! The stack's configuration: one TOML file per vehicle, one section per service. Every key
//! has a default; an unknown key or a bad value is an error naming it, at start-up.

use ipc_schema::{EmptyLayerRule, ScenarioKind, WeightChoice};
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

mod ranges;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapOrigin {
    /// WGS84 latitude of the map's (0, 0), degrees north.
    pub latitude_deg: f64,
    /// WGS84 longitude of the map's (0, 0), degrees east.
    pub longitude_deg: f64,
}

impl MapOrigin {
    /// Why the origin cannot be used (a latitude beyond 89 degrees or a longitude beyond 180).
    pub fn check(&self) -> Result<(), String> {
        if self.latitude_deg.is_nan() || self.latitude_deg.abs() > 89.0 {
            return Err(format!(
                "map origin latitude {} is outside -89..=89 degrees",
                self.latitude_deg
            ));
        }
        if self.longitude_deg.is_nan() || self.longitude_deg.abs() > 180.0 {
            return Err(format!(
                "map origin longitude {} is outside -180..=180 degrees",
                self.longitude_deg
            ));
        }
        Ok(())
    }
}

impl Default for MapOrigin {
    /// A test ground's coordinates (Tongji University's campus, Shanghai, where the paper's
    /// authors work): any origin will do for a simulated run.
    fn default() -> Self {
        Self {
            latitude_deg: 31.2856,
            longitude_deg: 121.2148,
        }
    }
}

/// How the datagrams on the V2V port are framed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HeaderMode {
    /// Bare UPER CAMs.
    None,
    /// GeoNetworking + BTP headers before every CAM (as an OBU forwards them).
    GnBtp,
    /// Bare first; GeoNetworking + BTP when that fails.
    #[default]
    Auto,
}

/// The V2V gate's limits live beside the checks that use them.
pub use crate::admission::{GateLimits, SecurityMode};

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("reading config {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("config {path}: {detail}")]
    Parse { path: PathBuf, detail: String },
    #[error("config key `{key}`: {detail}")]
    Invalid { key: &'static str, detail: String },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IpcSection {
    /// iceoryx2 file prefix; processes of one stack share it.
    pub prefix: String,
    /// Vehicle name, part of every topic name (`av/<vehicle>/scene`).
    pub vehicle: String,
    /// iceoryx2's directory for its service and node files (default /tmp/iceoryx2/).
    pub root_dir: Option<PathBuf>,
}

impl Default for IpcSection {
    fn default() -> Self {
        Self {
            prefix: "ar_".into(),
            vehicle: "av1".into(),
            root_dir: None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapSection {
    pub scenario: ScenarioKind,
    pub origin: MapOrigin,
    /// The routes of a network the simulator does not know (a SUMO network's), as a map file
    /// (`world_model::map_file`, written by `actor-reasoner cosim --write-map`); without it
    /// the map is `scenario`'s built-in one. Its scenario must be `scenario`.
    pub routes_file: Option<PathBuf>,
}

impl Default for MapSection {
    fn default() -> Self {
        Self {
            scenario: ScenarioKind::Intersection,
            origin: MapOrigin::default(),
            routes_file: None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionSection {
    /// UDP address the V2V bridge listens on (CAMs and instruction messages).
    pub listen: SocketAddr,
    pub headers: HeaderMode,
    pub limits: GateLimits,
    pub security: SecurityMode,
    /// Authority certificates trusted in `secured` mode: one per line, hex COER.
    pub trust_store: Option<PathBuf>,
    /// The AV's own state (its GNSS and odometry, as CAMs of `ego_station_id`) on a socket
    /// of its own: a CAM claiming the ego's station id on `listen` (the radio) is a forgery.
    pub ego_listen: SocketAddr,
    /// The AV's own CAM station id.
    pub ego_station_id: u32,
    pub scene_rate_hz: f64,
    pub track_timeout_ms: u64,
    pub road_speed_limit_mps: f64,
    pub ego_speed_limit_mps: f64,
    /// How long a human's words count after they were spoken: the Actor and the Reasoner
    /// forget them then ("I will wait" said a minute ago is no promise).
    pub words_max_age_ms: u64,
}

impl Default for PerceptionSection {
    fn default() -> Self {
        Self {
            listen: SocketAddr::from(([127, 0, 0, 1], 47_001)),
            headers: HeaderMode::Auto,
            limits: GateLimits::default(),
            security: SecurityMode::Off,
            trust_store: None,
            ego_listen: SocketAddr::from(([127, 0, 0, 1], 47_002)),
            ego_station_id: 100,
            scene_rate_hz: 100.0,
            track_timeout_ms: 1_000,
            road_speed_limit_mps: 10.0,
            ego_speed_limit_mps: 8.0,
            // An encounter lasts at most 20 s (the simulator's 200 steps of 0.1 s).
            words_max_age_ms: 15_000,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReasonerSection {
    /// A llama, qwen2 or gemma3 GGUF (default: the fetched SmolLM2-135M-Instruct).
    pub model: Option<PathBuf>,
    pub weights: WeightChoice,
    /// Scenes are fed to the evidence at most this often (the observer expects ~10 Hz).
    pub observe_period_ms: u64,
    /// The population the style observer assumes the humans come from: `reference` (the
    /// reference's humans) or `mixed` (it samples that population; set it with the
    /// simulator's `[world] humans = "mixed"`).
    pub humans: ipc_schema::HumanPopulation,
}

impl Default for ReasonerSection {
    fn default() -> Self {
        Self {
            model: None,
            weights: WeightChoice::default(),
            observe_period_ms: 100,
            humans: ipc_schema::HumanPopulation::Reference,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActorSection {
    /// The trained memory file.
    pub memory: PathBuf,
    pub empty_layer: EmptyLayerRule,
    /// The kinematic guard around retrieved actions (actor::guard; `eval --guard`).
    pub guard: bool,
    /// Scenes older than this, or whose ego measurement is older, are not acted on.
    pub max_scene_age_ms: u64,
    /// An opponent measured longer ago than this (its CAMs stopped; perception dead-reckons
    /// it) is not trusted: the Actor slows down.
    pub max_opponent_age_ms: u64,
    /// Without a verdict for this long the Actor reports the Reasoner lost (and goes on with
    /// the last verdict).
    pub verdict_timeout_ms: u64,
    /// A verdict older than this is no longer acted on: the general block and the Actor's own
    /// reading of the words.
    pub verdict_max_age_ms: u64,
    /// Pin the Actor's thread to this CPU core.
    pub cpu_core: Option<usize>,
}

impl Default for ActorSection {
    fn default() -> Self {
        Self {
            memory: PathBuf::from("out/memory.sqlite"),
            empty_layer: EmptyLayerRule::default(),
            guard: false,
            max_scene_age_ms: 200,
            // CAMs come at 1 to 10 Hz (EN 302 637-2); a moving vehicle's at 2 Hz or more.
            max_opponent_age_ms: 500,
            verdict_timeout_ms: 5_000,
            verdict_max_age_ms: 10_000,
            cpu_core: None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActuationSection {
    /// Without a fresh command for this long, brake to a stop.
    pub command_deadline_ms: u64,
    pub rate_hz: f64,
    pub max_accel_mps2: f64,
    pub max_decel_mps2: f64,
    pub max_jerk_mps3: f64,
    /// Deceleration of the controlled stop after commands went stale (or the last command's,
    /// when that braked harder).
    pub safe_stop_decel_mps2: f64,
    /// No actuation heartbeat for this long means actuation is hung or dead: the Actor and
    /// the bridge report it, the vehicle (`ar-world`) brakes on its own.
    pub heartbeat_timeout_ms: u64,
}

impl ActuationSection {
    /// The control loop's period.
    pub fn period(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(1.0 / self.rate_hz)
    }
}

impl Default for ActuationSection {
    fn default() -> Self {
        Self {
            command_deadline_ms: 300,
            rate_hz: 100.0,
            max_accel_mps2: 2.0,
            max_decel_mps2: 6.0,
            max_jerk_mps3: 40.0,
            safe_stop_decel_mps2: 3.0,
            heartbeat_timeout_ms: 100,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldSection {
    /// Where the simulated radio sends CAMs and instructions (perception's `listen`).
    pub v2v_target: SocketAddr,
    /// Where the AV's own CAMs go (as its GNSS and odometry would): `perception.ego_listen`.
    pub ego_target: SocketAddr,
    /// Seed of the episodes (the same episodes as `eval --seed`).
    pub seed: u64,
    /// Episodes to play one after another.
    pub episodes: u64,
    pub hvs: usize,
    /// Simulated seconds per wall-clock second.
    pub speed: f64,
    /// How long to wait for the stack's first actuation output before starting.
    pub start_timeout_s: f64,
    /// Episode outcomes, one JSON line per episode.
    pub summary: Option<PathBuf>,
    /// Each vehicle's CAM station id is this plus its index (the AV is index 0).
    pub station_id_base: u32,
    /// Send CAMs behind GeoNetworking + BTP-B headers, as an OBU forwards them.
    pub gn_btp_headers: bool,
    /// A V2V authority's secret (from `actor-reasoner credentials v2v`): the radio signs each
    /// human's CAMs (secured GeoNetworking) and words with a ticket of it, for
    /// `perception.security = "secured"`.
    pub sign_with: Option<PathBuf>,
    /// The simulated humans: `reference` or `mixed` (as `eval --humans`).
    pub humans: ipc_schema::HumanPopulation,
    /// The humans' phrasings from this corpus TSV (`default`: the shipped one) instead of
    /// their population's own (the reference's sentences; the shipped corpus for `mixed`).
    pub phrases: Option<String>,
    /// Which split of the corpus they speak (`train`, `heldout` or `all`; as `eval`, the
    /// held-out split by default: phrasings the intent model never learnt from).
    pub phrases_split: ipc_schema::CorpusSplit,
    /// A scripted encounter (TOML, as `eval --encounter`) every episode plays instead of a
    /// drawn one; its scenario must be `[map] scenario`, and its humans replace `hvs`.
    pub encounter: Option<PathBuf>,
    /// The simulated vehicle's own brake when actuation falls silent for
    /// `actuation.heartbeat_timeout_ms`, as a vehicle's ECU does when commands stop.
    pub ecu_stop_decel_mps2: f64,
    /// Play SUMO's humans instead of the simulator's: a SUMO configuration (as `cosim
    /// --sumo-config`) whose vehicle `sumo_av` is the AV; perception then needs the network's
    /// routes (`[map] routes_file`).
    pub sumo_config: Option<PathBuf>,
    /// The SUMO vehicle the stack drives.
    pub sumo_av: String,
}

impl Default for WorldSection {
    fn default() -> Self {
        Self {
            v2v_target: SocketAddr::from(([127, 0, 0, 1], 47_001)),
            ego_target: SocketAddr::from(([127, 0, 0, 1], 47_002)),
            seed: 1,
            episodes: 1,
            hvs: 1,
            speed: 1.0,
            start_timeout_s: 120.0,
            summary: None,
            station_id_base: 100,
            gn_btp_headers: false,
            sign_with: None,
            humans: ipc_schema::HumanPopulation::Reference,
            phrases: None,
            phrases_split: ipc_schema::CorpusSplit::HeldOut,
            encounter: None,
            ecu_stop_decel_mps2: 3.0,
            sumo_config: None,
            sumo_av: "AV".into(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BridgeSection {
    /// zenoh endpoints this bridge listens on.
    pub listen: Vec<String>,
    /// zenoh endpoints it connects to (a router, for remote monitors).
    pub connect: Vec<String>,
    /// Most messages per second and topic sent to zenoh (scenes come at 100 Hz).
    pub max_rate_hz: f64,
    /// A zenoh JSON5 config file to start from (access control, TLS, credentials).
    pub zenoh_config: Option<PathBuf>,
    /// Accept HV instructions published remotely on `av/<vehicle>/instruction/remote`.
    pub accept_remote_instructions: bool,
}

impl Default for BridgeSection {
    fn default() -> Self {
        Self {
            listen: vec!["tcp/127.0.0.1:7447".into()],
            connect: Vec::new(),
            max_rate_hz: 20.0,
            zenoh_config: None,
            accept_remote_instructions: false,
        }
    }
}

/// Real-time priorities of the latency chain: SCHED_FIFO 1..=99, 0 for the normal scheduler.
/// Raising them needs CAP_SYS_NICE (root, or `LimitRTPRIO=` under systemd); without it the
/// service warns and runs normally.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SchedulingSection {
    pub perception: u8,
    pub actor: u8,
    pub actuation: u8,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StackConfig {
    pub ipc: IpcSection,
    pub map: MapSection,
    pub perception: PerceptionSection,
    pub reasoner: ReasonerSection,
    pub actor: ActorSection,
    pub actuation: ActuationSection,
    pub world: WorldSection,
    pub bridge: BridgeSection,
    pub scheduling: SchedulingSection,
}

/// CPU_SETSIZE of glibc: `libc::CPU_SET` panics beyond it.
pub const MAX_CPU_CORES: usize = 1024;

impl StackConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// The file at `path`, or every default when there is none.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self, ConfigError> {
        path.map_or_else(|| Ok(Self::default()), Self::load)
    }

    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let config: StackConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        config.validate()?;
        Ok(config)
    }

    // Kept whole: one list checking every bounded config key, each error naming its key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let ipc_name_ok = |s: &str| {
            !s.is_empty()
                && s.len() <= 32
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        };
        if !ipc_name_ok(&self.ipc.prefix) {
            return Err(ConfigError::Invalid {
                key: "ipc.prefix",
                detail: format!(
                    "{:?}: 1 to 32 ASCII letters, digits, '_' or '-'",
                    self.ipc.prefix
                ),
            });
        }
        if !ipc_name_ok(&self.ipc.vehicle) {
            return Err(ConfigError::Invalid {
                key: "ipc.vehicle",
                detail: format!(
                    "{:?}: 1 to 32 ASCII letters, digits, '_' or '-'",
                    self.ipc.vehicle
                ),
            });
        }
        self.map
            .origin
            .check()
            .map_err(|detail| ConfigError::Invalid {
                key: "map.origin",
                detail,
            })?;
        self.check_ranges()?;
        if self.perception.security == SecurityMode::Secured
            && self.perception.trust_store.is_none()
        {
            return Err(ConfigError::Invalid {
                key: "perception.trust_store",
                detail: "secured mode needs the authorities it trusts".into(),
            });
        }
        if self.world.sumo_config.is_some() && self.map.routes_file.is_none() {
            return Err(ConfigError::Invalid {
                key: "map.routes_file",
                detail: "world.sumo_config needs the SUMO network's routes for perception \
                         (actor-reasoner cosim --write-map FILE)"
                    .into(),
            });
        }
        if self.perception.ego_listen == self.perception.listen {
            return Err(ConfigError::Invalid {
                key: "perception.ego_listen",
                detail: "must differ from perception.listen (the radio)".into(),
            });
        }
        let a = &self.actuation;
        if a.safe_stop_decel_mps2 > a.max_decel_mps2 {
            return Err(ConfigError::Invalid {
                key: "actuation.safe_stop_decel_mps2",
                detail: "exceeds actuation.max_decel_mps2".into(),
            });
        }
        // Two missed beats at the least, or a busy host would read as a hung actuation.
        let min_heartbeat_ms = (2_000.0 / a.rate_hz).ceil() as u64;
        if a.heartbeat_timeout_ms < min_heartbeat_ms {
            return Err(ConfigError::Invalid {
                key: "actuation.heartbeat_timeout_ms",
                detail: format!(
                    "{} ms is under two periods of actuation.rate_hz ({min_heartbeat_ms} ms)",
                    a.heartbeat_timeout_ms
                ),
            });
        }
        if self.actor.cpu_core.is_some_and(|c| c >= MAX_CPU_CORES) {
            return Err(ConfigError::Invalid {
                key: "actor.cpu_core",
                detail: format!(
                    "{:?}: CPU cores are numbered 0 to {}",
                    self.actor.cpu_core,
                    MAX_CPU_CORES - 1
                ),
            });
        }
        for (key, priority) in [
            ("scheduling.perception", self.scheduling.perception),
            ("scheduling.actor", self.scheduling.actor),
            ("scheduling.actuation", self.scheduling.actuation),
        ] {
            if priority > 99 {
                return Err(ConfigError::Invalid {
                    key,
                    detail: format!("{priority}: SCHED_FIFO priorities are 1 to 99 (0: normal)"),
                });
            }
        }
        if self.bridge.accept_remote_instructions && self.bridge.zenoh_config.is_none() {
            return Err(ConfigError::Invalid {
                key: "bridge.accept_remote_instructions",
                detail: "needs bridge.zenoh_config with access control (deploy/zenoh/bridge-acl.json5): without it anyone who reaches the bridge could instruct the car".into(),
            });
        }
        if self.world.episodes == 0 {
            return Err(ConfigError::Invalid {
                key: "world.episodes",
                detail: "must be at least 1".into(),
            });
        }
        Ok(())
    }

    pub fn ipc_settings(&self) -> crate::ipc::IpcSettings {
        crate::ipc::IpcSettings {
            prefix: self.ipc.prefix.clone(),
            vehicle: self.ipc.vehicle.clone(),
            root_dir: self.ipc.root_dir.clone(),
        }
    }
}

#[cfg(test)]
mod tests;
