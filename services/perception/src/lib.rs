//! `ar-perception`: the V2V bridge.
//!
//! - input: UDP datagrams on `perception.listen` (the radio: ETSI CAMs, instruction
//!   messages), and the ego's own state on `perception.ego_listen` (its GNSS and odometry as
//!   CAMs of `perception.ego_station_id`; the ego's station id on the radio is a forgery)
//! - output: `scene` (at `perception.scene_rate_hz`, tracks dead-reckoned between CAMs),
//!   `instruction` (one per accepted instruction message)

pub mod tracks;

use crate::tracks::{Perception, PerceptionSettings, TrackError};
use ipc_schema::{HopStage, HvInstruction, SceneFrame, monotonic_ns};
use stack::config::StackConfig;
use stack::ipc::Ipc;
use stack::service::{ServiceError, Supervision};
use std::net::UdpSocket;
use std::sync::Arc;
use std::time::{Duration, Instant};
use v2v::geo::LocalFrame;
use v2v::{Packet, PacketGate, its_now_ms};

/// Room for bursts (a dozen vehicles' CAMs arriving together, or a flood of bad packets)
/// while the loop publishes a scene; the kernel caps it at `net.core.rmem_max`.
const RECEIVE_BUFFER_BYTES: libc::c_int = 1 << 20;

fn enlarge_receive_buffer(socket: &UdpSocket) {
    use std::os::fd::AsRawFd;
    let size = RECEIVE_BUFFER_BYTES;
    // SAFETY: a valid socket descriptor and a c_int option value of the right size.
    let rc = unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&size as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if rc != 0 {
        tracing::warn!(
            "could not enlarge the V2V receive buffer: {}",
            std::io::Error::last_os_error()
        );
    }
}

/// Waits until one of `sockets` has a datagram or `timeout` passed or a signal came: which
/// ones are readable.
fn ready_within<const N: usize>(sockets: [&UdpSocket; N], timeout: Duration) -> [bool; N] {
    use std::os::fd::AsRawFd;
    let mut fds = sockets.map(|s| libc::pollfd {
        fd: s.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    });
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
    };
    // SAFETY: N valid pollfds, a valid timespec, no signal mask change.
    let ready = unsafe { libc::ppoll(fds.as_mut_ptr(), N as libc::nfds_t, &ts, std::ptr::null()) };
    fds.map(|fd| ready > 0 && fd.revents & libc::POLLIN != 0)
}

/// A non-blocking UDP socket with a large receive buffer.
fn open_socket(address: std::net::SocketAddr, what: &str) -> Result<UdpSocket, ServiceError> {
    let socket = UdpSocket::bind(address).map_err(ServiceError::io(format!(
        "binding the {what} socket {address}"
    )))?;
    enlarge_receive_buffer(&socket);
    socket
        .set_nonblocking(true)
        .map_err(ServiceError::io(format!(
            "making the {what} socket non-blocking"
        )))?;
    Ok(socket)
}

/// The radio's gate (secured when configured) and the ego source's.
fn gates(p: &stack::config::PerceptionSection) -> Result<(PacketGate, PacketGate), ServiceError> {
    let mut gate = PacketGate::new(p.limits, p.headers);
    if p.security == stack::config::SecurityMode::Secured {
        let path = p.trust_store.as_deref().ok_or_else(|| {
            ServiceError::Setup(
                "perception.security = \"secured\" needs perception.trust_store".into(),
            )
        })?;
        let store = v2v::security::TrustStore::load(path)
            .map_err(|e| ServiceError::Setup(e.to_string()))?;
        tracing::info!(
            "secured V2V: {} trusted authorities from {}",
            store.authorities(),
            path.display()
        );
        gate = gate.secured(store);
    }
    // The vehicle's own sensors may report at their own rate (100 Hz odometry).
    let ego_limits = stack::config::GateLimits {
        max_cams_per_station_per_s: 1_000.0,
        max_datagrams_per_s: 10_000.0,
        ..p.limits
    };
    Ok((gate, PacketGate::new(ego_limits, p.headers)))
}

/// Where a datagram came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Source {
    Radio,
    /// `perception.ego_listen`: the vehicle's own state.
    Ego,
}

/// What comes in over the radio: the gate, the tracks it feeds, the instructions it passes on.
struct Intake<'a> {
    gate: &'a mut PacketGate,
    /// The ego source's gate.
    ego_gate: &'a mut PacketGate,
    ego_station_id: u32,
    /// CAMs on the radio claiming the ego's station id.
    forged_ego: u64,
    /// Datagrams on the ego source that were not the ego's CAMs.
    not_ego: u64,
    perception: &'a mut Perception,
    instructions: &'a mut stack::ipc::Outbox<HvInstruction>,
    /// CAMs of stations on no route of the map.
    off_map: u64,
    /// CAMs that cannot be the vehicle their station's track follows.
    implausible: u64,
    last_dropped_log: Instant,
}

impl Intake<'_> {
    /// Reads one datagram (if one is there) through the gate.
    fn receive(
        &mut self,
        socket: &UdpSocket,
        buffer: &mut [u8],
        source: Source,
    ) -> Result<(), ServiceError> {
        let len = match socket.recv_from(buffer) {
            Ok((len, _from)) => len,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                return Ok(());
            }
            Err(e) => {
                tracing::warn!("V2V socket: {e}");
                return Ok(());
            }
        };
        let received_ns = monotonic_ns();
        let admitted = match source {
            Source::Ego => self.ego_gate.admit(&buffer[..len], its_now_ms()),
            Source::Radio => self.gate.admit(&buffer[..len], its_now_ms()),
        };
        match admitted {
            Ok(Packet::Cam { report, .. })
                if source == Source::Radio && report.station_id == self.ego_station_id =>
            {
                self.forged_ego += 1;
                self.log_dropped(&"a CAM with the ego's station id on the radio");
            }
            Ok(Packet::Cam { report, .. })
                if source == Source::Ego && report.station_id != self.ego_station_id =>
            {
                self.not_ego += 1;
            }
            Ok(Packet::Instruction(_)) if source == Source::Ego => self.not_ego += 1,
            Ok(Packet::Cam { report, age_ms }) => {
                match self
                    .perception
                    .ingest(&report, received_ns, age_ms * 1_000_000)
                {
                    Ok(()) => {}
                    Err(e @ TrackError::Implausible { .. }) => {
                        self.implausible += 1;
                        self.log_dropped(&e);
                    }
                    Err(e) => {
                        self.off_map += 1;
                        tracing::debug!("{e}");
                    }
                }
            }
            Ok(Packet::Instruction(message)) => {
                let age_ms = its_now_ms().saturating_sub(message.spoken_at_its_ms);
                let spoken_at_ns = received_ns.saturating_sub(age_ms * 1_000_000);
                let mut instruction =
                    HvInstruction::new(message.sender_station_id, spoken_at_ns, &message.text);
                instruction.header.stamp_ns = received_ns;
                instruction
                    .header
                    .trace
                    .push(HopStage::V2vReceived, received_ns);
                instruction
                    .header
                    .trace
                    .push(HopStage::InstructionPublished, monotonic_ns());
                self.instructions.send(instruction)?;
            }
            Err(dropped) => self.log_dropped(&dropped),
        }
        Ok(())
    }

    fn status(&self, published: u64) -> String {
        let c = self.gate.counters;
        format!(
            "{} tracks, {published} scenes, {} CAMs, {} instructions, dropped {} (malformed {}, oversized {}, stale {}, replayed {}, too fast {}, unsigned {}, unverified {}), off map {}, implausible {}, forged ego {}, not the ego on its own source {}",
            self.perception.track_count(),
            c.cams,
            c.instructions,
            c.dropped(),
            c.malformed,
            c.oversized,
            c.stale,
            c.replayed,
            c.rate_limited,
            c.unsigned,
            c.unverified,
            self.off_map,
            self.implausible,
            self.forged_ego,
            self.not_ego
        )
    }

    /// One line a second at most: a flood must not flood the log.
    fn log_dropped(&mut self, why: &dyn std::fmt::Display) {
        if self.last_dropped_log.elapsed() >= Duration::from_secs(1) {
            tracing::warn!("dropped a V2V datagram: {why}");
            self.last_dropped_log = Instant::now();
        }
    }
}

/// The routes of `[map] routes_file`, checked to be of `[map] scenario`.
fn map_of(
    path: &std::path::Path,
    scenario: ipc_schema::ScenarioKind,
) -> Result<world_model::scenario::Scenario, ServiceError> {
    let map = world_model::map_file::MapFile::load(path)
        .map_err(|e| ServiceError::Setup(format!("map.routes_file: {e}")))?;
    if map.scenario != scenario {
        return Err(ServiceError::Setup(format!(
            "map.routes_file {}: its routes are a {}, [map] scenario is the {scenario}",
            path.display(),
            map.scenario
        )));
    }
    Ok(map.scenario())
}

// Kept whole: the service's event loop: its inputs, state and outputs are named in one place.
pub fn run(config: &StackConfig) -> Result<(), ServiceError> {
    v2v::install_quiet_decoder_panic_hook();
    let p = &config.perception;
    stack::service::set_realtime("perception", config.scheduling.perception);
    let ipc = Ipc::open("ar-perception", &config.ipc_settings())?;
    let mut scenes = ipc.publisher::<SceneFrame>()?;
    let mut instructions = ipc.publisher::<HvInstruction>()?;
    let socket = open_socket(p.listen, "V2V")?;
    let ego_socket = open_socket(p.ego_listen, "ego state")?;
    let frame = LocalFrame::new(config.map.origin)
        .map_err(|e| ServiceError::Setup(format!("map origin: {e}")))?;
    let mut perception = Perception::new(
        PerceptionSettings {
            scenario: config.map.scenario,
            ego_station_id: p.ego_station_id,
            ego_speed_limit_mps: p.ego_speed_limit_mps,
            road_speed_limit_mps: p.road_speed_limit_mps,
            track_timeout_ns: p.track_timeout_ms * 1_000_000,
        },
        frame,
    );
    if let Some(path) = &config.map.routes_file {
        perception = perception.on_map(Arc::new(map_of(path, config.map.scenario)?));
    }
    let (mut gate, mut ego_gate) = gates(p)?;
    let period = Duration::from_secs_f64(1.0 / p.scene_rate_hz);
    let mut supervision = Supervision::new("perception");
    supervision.ready(&format!(
        "listening on {} (the ego's own state on {})",
        p.listen, p.ego_listen
    ));
    let mut buffer = vec![0u8; 65_536];
    let mut next_scene = Instant::now() + period;
    let mut intake = Intake {
        gate: &mut gate,
        ego_gate: &mut ego_gate,
        ego_station_id: p.ego_station_id,
        forged_ego: 0,
        not_ego: 0,
        perception: &mut perception,
        instructions: &mut instructions,
        off_map: 0,
        implausible: 0,
        last_dropped_log: Instant::now() - Duration::from_secs(10),
    };
    let mut published = 0u64;
    while !ipc.termination_requested() {
        let now = Instant::now();
        if now < next_scene {
            // Sleep until the next datagram or the next scene is due. ppoll's timeout is a
            // high-resolution timer; SO_RCVTIMEO would round up to the next jiffy (4 ms).
            let [radio, ego] = ready_within([&socket, &ego_socket], next_scene - now);
            if radio {
                intake.receive(&socket, &mut buffer, Source::Radio)?;
            }
            if ego {
                intake.receive(&ego_socket, &mut buffer, Source::Ego)?;
            }
            continue;
        }
        next_scene += period;
        if next_scene < now {
            // Behind (the host was busy): skip the missed scenes rather than burst them.
            next_scene = now + period;
        }
        let now_ns = monotonic_ns();
        if let Some(mut scene) = intake.perception.scene(now_ns, scenes.next_sequence()) {
            if let Some(received) = intake.perception.last_received_ns() {
                scene.header.trace.push(HopStage::V2vReceived, received);
            }
            scene
                .header
                .trace
                .push(HopStage::ScenePublished, monotonic_ns());
            scenes.send(scene)?;
            published += 1;
        }
        if supervision.tick() {
            supervision.status(&intake.status(published));
        }
    }
    supervision.stopping();
    Ok(())
}
