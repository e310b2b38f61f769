//! V2V packets as perception receives them over UDP: ETSI CAMs (with or without
//! GeoNetworking/BTP headers) and the stack's own instruction messages. [`PacketGate`] is the
//! one door: every datagram is classified, checked for size, age and replay, and counted;
//! nothing that comes through the air can make it panic.

// The V2V decoder turns a dependency's panic on malformed input into an error
// (`catch_unwind`): that needs unwinding panics.
#[cfg(not(panic = "unwind"))]
compile_error!(
    "the V2V decoder needs panic = \"unwind\" (see the workspace Cargo.toml's profiles)"
);

pub mod cam;
pub mod geo;
pub mod gn;
pub mod instruction;
pub mod security;

use cam::{CamError, CamReport};
use instruction::{InstructionError, InstructionMessage};
use security::{TrustStore, Unverified};
use serde::{Deserialize, Serialize};
use stack::admission::{InstructionAdmission, PerStation, PerStationRate, Refused, TokenBucket};
use stack::config::{GateLimits, HeaderMode};

/// Milliseconds from the Unix epoch to the ITS epoch (2004-01-01T00:00:00 UTC), less the five
/// leap seconds TAI gained since (TimestampIts counts TAI milliseconds).
const UNIX_TO_ITS_MS: i64 = 1_072_915_200_000 - 5_000;
/// CAM generation time wraps every 65 536 ms.
const GENERATION_WRAP_MS: i64 = 65_536;

/// TimestampIts (TAI milliseconds since 2004) of the host clock now.
pub fn its_now_ms() -> u64 {
    let unix_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64);
    (unix_ms - UNIX_TO_ITS_MS).max(0) as u64
}

/// A CAM's generationDeltaTime for the ITS time `its_ms`.
pub fn generation_delta_time(its_ms: u64) -> u16 {
    (its_ms % GENERATION_WRAP_MS as u64) as u16
}

/// How old a CAM's data is at ITS time `now_its_ms`, from its generationDeltaTime (which
/// wraps every 65 536 ms, so ages are taken modulo the wrap); a sender up to
/// `clock_tolerance_ms` ahead of this clock reads as 0 rather than almost a full wrap.
fn cam_age_ms(generation_delta_time_ms: u16, now_its_ms: u64, clock_tolerance_ms: u64) -> u64 {
    let now = i64::from(generation_delta_time(now_its_ms));
    let age_ms = (now - i64::from(generation_delta_time_ms)).rem_euclid(GENERATION_WRAP_MS);
    if GENERATION_WRAP_MS - age_ms <= clock_tolerance_ms as i64 {
        0
    } else {
        age_ms as u64
    }
}

thread_local! {
    static DECODING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// [`cam::decode`] with panics turned into errors: the GeoNetworking decoder (geonetworking
/// 0.4.2, decode.rs:1223) reaches `unimplemented!()` on some corrupted headers, which the
/// property test below found. A radio must not be able to stop perception with one packet.
fn guarded_decode(datagram: &[u8], headers: c_its_parser::Headers) -> Result<CamReport, CamError> {
    DECODING.with(|d| d.set(true));
    let outcome = std::panic::catch_unwind(|| cam::decode(datagram, headers));
    DECODING.with(|d| d.set(false));
    outcome.unwrap_or_else(|panic| {
        let what = panic
            .downcast_ref::<&str>()
            .map(|s| (*s).to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "panic".to_string());
        Err(CamError::Decode(format!("decoder panicked: {what}")))
    })
}

/// Keeps the panic hook quiet for panics caught inside the decoder (each is counted as a
/// malformed packet instead), so a flood of bad packets cannot flood the log.
pub fn install_quiet_decoder_panic_hook() {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !DECODING.with(std::cell::Cell::get) {
            previous(info);
        }
    }));
}

/// What came through the gate.
#[derive(Clone, Debug, PartialEq)]
pub enum Packet {
    /// A CAM and how old its data was on arrival (from its generationDeltaTime).
    Cam {
        report: CamReport,
        age_ms: u64,
    },
    Instruction(InstructionMessage),
}

/// Why a datagram was dropped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Dropped {
    #[error("oversized datagram: {len} bytes (limit {limit})")]
    Oversized { len: usize, limit: usize },
    #[error("malformed CAM: {0}")]
    MalformedCam(CamError),
    #[error("malformed instruction: {0}")]
    MalformedInstruction(InstructionError),
    #[error("stale {what}: {age_ms} ms old (limit {limit_ms})")]
    Stale {
        what: &'static str,
        age_ms: i64,
        limit_ms: u64,
    },
    #[error("replayed {what} from station {station}")]
    Replayed { what: &'static str, station: u32 },
    #[error("{0}")]
    Instruction(Refused),
    #[error("datagrams arrive faster than {per_s} a second: dropped unread")]
    Flood { per_s: f64 },
    #[error("station {station} sends CAMs faster than {per_s} a second")]
    CamRate { station: u32, per_s: f64 },
    #[error("secured mode: {0}")]
    Unverified(Unverified),
    #[error("station {station} signed by another ticket than its CAMs")]
    Spoofed { station: u32 },
}

/// Counts of everything the gate saw, for the service status and the tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GateCounters {
    pub received: u64,
    pub cams: u64,
    pub instructions: u64,
    pub oversized: u64,
    pub malformed: u64,
    pub stale: u64,
    pub replayed: u64,
    /// Dropped for coming too fast (from one station or from all).
    #[serde(default)]
    pub rate_limited: u64,
    /// Secured mode: not signed.
    #[serde(default)]
    pub unsigned: u64,
    /// Secured mode: signed, but not by a valid ticket of a trusted authority, or wrongly;
    /// or signed by another ticket than the station's CAMs.
    #[serde(default)]
    pub unverified: u64,
}

impl GateCounters {
    pub fn dropped(&self) -> u64 {
        self.oversized
            + self.malformed
            + self.stale
            + self.replayed
            + self.rate_limited
            + self.unsigned
            + self.unverified
    }
}

pub use stack::admission::{MAX_REMEMBERED_STATIONS, MAX_SEQUENCE_JUMP};

/// Classifies, checks and counts datagrams.
#[derive(Debug)]
pub struct PacketGate {
    limits: GateLimits,
    headers: HeaderMode,
    last_cam_generation: PerStation<u16>,
    cam_rates: PerStationRate,
    /// Every datagram, before it is decoded.
    datagrams: Option<TokenBucket>,
    instructions: InstructionAdmission,
    /// Secured mode: the authorities trusted, and which ticket signs each station's CAMs.
    trust: Option<TrustStore>,
    cam_signers: PerStation<[u8; 8]>,
    pub counters: GateCounters,
}

impl PacketGate {
    pub fn new(limits: GateLimits, headers: HeaderMode) -> Self {
        Self {
            limits,
            headers,
            last_cam_generation: PerStation::default(),
            cam_rates: PerStationRate::default(),
            datagrams: None,
            instructions: InstructionAdmission::new(limits),
            trust: None,
            cam_signers: PerStation::default(),
            counters: GateCounters::default(),
        }
    }

    /// Secured mode: only what tickets of `trust`'s authorities signed passes.
    pub fn secured(mut self, trust: TrustStore) -> Self {
        self.trust = Some(trust);
        self
    }

    /// Stations remembered for replay checks (CAMs, instructions).
    pub fn remembered_stations(&self) -> (usize, usize) {
        (
            self.last_cam_generation.len(),
            self.instructions.remembered(),
        )
    }

    /// One datagram received when the host's ITS clock read `now_its_ms`.
    pub fn admit(&mut self, datagram: &[u8], now_its_ms: u64) -> Result<Packet, Dropped> {
        self.counters.received += 1;
        let result = self.classify(datagram, now_its_ms);
        match &result {
            Ok(Packet::Cam { .. }) => self.counters.cams += 1,
            Ok(Packet::Instruction(_)) => self.counters.instructions += 1,
            Err(Dropped::Oversized { .. }) => self.counters.oversized += 1,
            Err(Dropped::MalformedCam(_) | Dropped::MalformedInstruction(_)) => {
                self.counters.malformed += 1
            }
            Err(Dropped::Stale { .. } | Dropped::Instruction(Refused::Stale { .. })) => {
                self.counters.stale += 1
            }
            Err(
                Dropped::Replayed { .. }
                | Dropped::Instruction(Refused::Replayed { .. } | Refused::SequenceJump { .. }),
            ) => self.counters.replayed += 1,
            Err(
                Dropped::Flood { .. }
                | Dropped::CamRate { .. }
                | Dropped::Instruction(Refused::StationRate { .. } | Refused::TotalRate { .. }),
            ) => self.counters.rate_limited += 1,
            Err(Dropped::Instruction(Refused::ControlCharacters { .. })) => {
                self.counters.malformed += 1
            }
            Err(Dropped::Unverified(Unverified::NotSigned)) => self.counters.unsigned += 1,
            Err(Dropped::Unverified(_) | Dropped::Spoofed { .. }) => self.counters.unverified += 1,
        }
        result
    }

    fn classify(&mut self, datagram: &[u8], now_its_ms: u64) -> Result<Packet, Dropped> {
        if datagram.len() > self.limits.max_datagram_bytes {
            return Err(Dropped::Oversized {
                len: datagram.len(),
                limit: self.limits.max_datagram_bytes,
            });
        }
        // Decoding costs: a flood is cut before it.
        let per_s = self.limits.max_datagrams_per_s;
        if !self
            .datagrams
            .get_or_insert_with(|| TokenBucket::full(per_s, now_its_ms))
            .take(per_s, now_its_ms)
        {
            return Err(Dropped::Flood { per_s });
        }
        if self.trust.is_some() {
            return self.classify_secured(datagram, now_its_ms);
        }
        if datagram.starts_with(instruction::MAGIC) {
            let message =
                InstructionMessage::decode(datagram).map_err(Dropped::MalformedInstruction)?;
            self.check_instruction(&message, now_its_ms)?;
            return Ok(Packet::Instruction(message));
        }
        let report = self.decode_cam(datagram)?;
        let age_ms = self.check_cam(&report, now_its_ms)?;
        Ok(Packet::Cam { report, age_ms })
    }

    /// Secured mode: a signed instruction or a secured GeoNetworking CAM, nothing else.
    fn classify_secured(&mut self, datagram: &[u8], now_its_ms: u64) -> Result<Packet, Dropped> {
        let Some(trust) = self.trust.as_mut() else {
            return Err(Dropped::Unverified(Unverified::NotSigned));
        };
        if datagram.starts_with(&[0x03, 0x81]) {
            let verified = trust
                .verify(datagram, security::PSID_INSTRUCTION, now_its_ms)
                .map_err(Dropped::Unverified)?;
            let message = InstructionMessage::decode(verified.payload)
                .map_err(Dropped::MalformedInstruction)?;
            // The speaker is the station whose CAMs this ticket signs, or no one.
            let station = message.sender_station_id;
            if self
                .cam_signers
                .get(station)
                .is_none_or(|s| s.last != verified.signer)
            {
                return Err(Dropped::Spoofed { station });
            }
            self.check_instruction(&message, now_its_ms)?;
            return Ok(Packet::Instruction(message));
        }
        let (unsecured, verified) = trust
            .verify_gn(datagram, now_its_ms)
            .map_err(Dropped::Unverified)?;
        let (signer, generated) = (verified.signer, verified.generated_its_ms);
        // The signed time is whole: a recording replayed a wrap (65.5 s) later is stale.
        stack::admission::fresh_age_ms(
            generated,
            now_its_ms,
            self.limits.max_cam_age_ms,
            self.limits.clock_tolerance_ms,
        )
        .map_err(|age_ms| Dropped::Stale {
            what: "signed CAM",
            age_ms,
            limit_ms: self.limits.max_cam_age_ms,
        })?;
        let report = guarded_decode(&unsecured, c_its_parser::Headers::GnBtp)
            .map_err(Dropped::MalformedCam)?;
        let station = report.station_id;
        // A station keeps its ticket while it is heard (a pseudonym change changes both).
        if let Some(seen) = self.cam_signers.get(station)
            && seen.last != signer
            && now_its_ms.saturating_sub(seen.at_ms) <= self.limits.max_instruction_age_ms
        {
            return Err(Dropped::Spoofed { station });
        }
        let age_ms = self.check_cam(&report, now_its_ms)?;
        self.cam_signers.remember(station, signer, now_its_ms);
        Ok(Packet::Cam { report, age_ms })
    }

    fn decode_cam(&self, datagram: &[u8]) -> Result<CamReport, Dropped> {
        use c_its_parser::Headers;
        let result = match self.headers {
            HeaderMode::None => guarded_decode(datagram, Headers::None),
            HeaderMode::GnBtp => guarded_decode(datagram, Headers::GnBtp),
            HeaderMode::Auto => guarded_decode(datagram, Headers::None)
                .or_else(|bare| guarded_decode(datagram, Headers::GnBtp).map_err(|_| bare)),
        };
        result.map_err(Dropped::MalformedCam)
    }

    /// The CAM's age in ms when it may pass.
    fn check_cam(&mut self, report: &CamReport, now_its_ms: u64) -> Result<u64, Dropped> {
        let generated = i64::from(report.generation_delta_time_ms);
        let age_ms = cam_age_ms(
            report.generation_delta_time_ms,
            now_its_ms,
            self.limits.clock_tolerance_ms,
        );
        if age_ms > self.limits.max_cam_age_ms {
            return Err(Dropped::Stale {
                what: "CAM",
                age_ms: age_ms as i64,
                limit_ms: self.limits.max_cam_age_ms,
            });
        }
        if let Some(seen) = self.last_cam_generation.get(report.station_id) {
            let ahead = (generated - i64::from(seen.last)).rem_euclid(GENERATION_WRAP_MS);
            if ahead == 0 || ahead >= GENERATION_WRAP_MS / 2 {
                return Err(Dropped::Replayed {
                    what: "CAM",
                    station: report.station_id,
                });
            }
        }
        let per_s = self.limits.max_cams_per_station_per_s;
        if !self.cam_rates.allow(report.station_id, per_s, now_its_ms) {
            return Err(Dropped::CamRate {
                station: report.station_id,
                per_s,
            });
        }
        // A CAM stamped ahead of this clock counts as generated now: remembered as it claims,
        // it would make the real station's next CAMs look like replays (a hijack).
        let now = generation_delta_time(now_its_ms);
        let claimed_ahead =
            (generated - i64::from(now)).rem_euclid(GENERATION_WRAP_MS) < GENERATION_WRAP_MS / 2;
        let remembered = if claimed_ahead && age_ms == 0 {
            now
        } else {
            report.generation_delta_time_ms
        };
        self.last_cam_generation
            .remember(report.station_id, remembered, now_its_ms);
        Ok(age_ms)
    }

    fn check_instruction(
        &mut self,
        message: &InstructionMessage,
        now_its_ms: u64,
    ) -> Result<(), Dropped> {
        self.instructions
            .admit(
                message.sender_station_id,
                message.sequence,
                message.spoken_at_its_ms,
                &message.text,
                now_its_ms,
            )
            .map_err(Dropped::Instruction)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cam::{STATION_TYPE_PASSENGER_CAR, TurnSignal};
    use proptest::prelude::*;

    const NOW: u64 = 700_000_000_000;

    fn cam_at(station: u32, its_ms: u64) -> Vec<u8> {
        cam::encode(&CamReport {
            station_id: station,
            station_type: STATION_TYPE_PASSENGER_CAR,
            generation_delta_time_ms: generation_delta_time(its_ms),
            latitude_deg: 31.0,
            longitude_deg: 121.0,
            heading_deg: Some(90.0),
            speed_mps: Some(5.0),
            longitudinal_accel_mps2: Some(0.0),
            length_m: 4.0,
            width_m: 2.0,
            turn_signal: Some(TurnSignal::None),
        })
        .expect("encode")
    }

    /// Station 3's "after you", numbered `sequence`, said at ITS time `at`.
    fn said(sequence: u32, at: u64) -> Vec<u8> {
        InstructionMessage {
            sender_station_id: 3,
            sequence,
            spoken_at_its_ms: at,
            text: "after you".into(),
        }
        .encode()
        .expect("encode")
    }

    fn gate() -> PacketGate {
        static QUIET: std::sync::Once = std::sync::Once::new();
        QUIET.call_once(install_quiet_decoder_panic_hook);
        PacketGate::new(GateLimits::default(), HeaderMode::Auto)
    }

    #[test]
    fn fresh_cams_pass_and_replays_do_not() {
        let mut g = gate();
        assert!(g.admit(&cam_at(1, NOW - 50), NOW).is_ok());
        assert!(matches!(
            g.admit(&cam_at(1, NOW - 50), NOW),
            Err(Dropped::Replayed { .. })
        ));
        assert!(matches!(
            g.admit(&cam_at(1, NOW - 150), NOW),
            Err(Dropped::Replayed { .. })
        ));
        assert!(g.admit(&cam_at(1, NOW), NOW).is_ok());
        assert!(
            g.admit(&cam_at(2, NOW - 50), NOW).is_ok(),
            "another station"
        );
        assert_eq!(g.counters.cams, 3);
        assert_eq!(g.counters.replayed, 2);
    }

    #[test]
    fn stale_and_oversized_are_dropped() {
        let mut g = gate();
        assert!(matches!(
            g.admit(&cam_at(1, NOW - 2_000), NOW),
            Err(Dropped::Stale { .. })
        ));
        assert!(
            g.admit(&cam_at(1, NOW + 50), NOW).is_ok(),
            "clock skew tolerated"
        );
        assert!(matches!(
            g.admit(&vec![0u8; 4_000], NOW),
            Err(Dropped::Oversized { .. })
        ));
        assert_eq!(g.counters.dropped(), 2);
    }

    #[test]
    fn instructions_are_checked_for_age_and_order() {
        let mut g = gate();
        assert!(g.admit(&said(1, NOW - 10), NOW).is_ok());
        assert!(matches!(
            g.admit(&said(1, NOW - 10), NOW),
            Err(Dropped::Instruction(Refused::Replayed { .. }))
        ));
        assert!(matches!(
            g.admit(&said(2, NOW - 60_000), NOW),
            Err(Dropped::Instruction(Refused::Stale { .. }))
        ));
        assert!(g.admit(&said(3, NOW), NOW).is_ok());
    }

    #[test]
    fn a_cam_stamped_ahead_does_not_hijack_the_station() {
        let mut g = gate();
        assert!(g.admit(&cam_at(1, NOW - 100), NOW - 100).is_ok());
        // A forger sends station 1's CAM stamped 90 ms ahead (within the clock tolerance).
        assert!(g.admit(&cam_at(1, NOW + 90), NOW).is_ok());
        // The real station's next CAMs, generated after now, still pass.
        assert!(g.admit(&cam_at(1, NOW + 10), NOW + 10).is_ok());
        assert!(g.admit(&cam_at(1, NOW + 60), NOW + 60).is_ok());
    }

    #[test]
    fn one_forged_sequence_number_does_not_silence_a_human() {
        let mut g = gate();
        assert!(g.admit(&said(5, NOW), NOW).is_ok());
        assert!(matches!(
            g.admit(&said(u32::MAX, NOW + 1), NOW + 1),
            Err(Dropped::Instruction(Refused::SequenceJump { .. }))
        ));
        assert!(
            g.admit(&said(6, NOW + 2), NOW + 2).is_ok(),
            "the human is still heard"
        );
        // A sender silent for longer than an instruction lives may start again from 1.
        let later = NOW + 2 + GateLimits::default().max_instruction_age_ms + 1;
        assert!(g.admit(&said(1, later), later).is_ok());
    }

    #[test]
    fn a_flood_of_station_ids_is_bounded() {
        let mut g = gate();
        let stations = 3 * MAX_REMEMBERED_STATIONS as u32;
        for station in 0..stations {
            let _ = g.admit(&cam_at(station, NOW), NOW);
        }
        assert_eq!(g.counters.cams, u64::from(stations));
        assert_eq!(g.remembered_stations().0, MAX_REMEMBERED_STATIONS);
        // The newest are remembered: a replay of the last one is still caught.
        assert!(matches!(
            g.admit(&cam_at(stations - 1, NOW), NOW),
            Err(Dropped::Replayed { .. })
        ));
    }

    #[test]
    fn a_station_sending_cams_too_fast_is_cut_to_its_rate() {
        let mut g = gate();
        let per_s = GateLimits::default().max_cams_per_station_per_s;
        // One station, a CAM every millisecond for two seconds (each newer than the last).
        let passed = (0..2_000u64)
            .filter(|ms| g.admit(&cam_at(1, NOW + ms), NOW + ms).is_ok())
            .count();
        assert!(passed as f64 <= 3.0 * per_s, "{passed} passed");
        assert!(passed as f64 >= 2.0 * per_s, "{passed} passed");
        assert_eq!(g.counters.rate_limited as usize, 2_000 - passed);
        // Another station is not held back by it.
        assert!(g.admit(&cam_at(2, NOW + 2_000), NOW + 2_000).is_ok());
    }

    #[test]
    fn a_flood_of_datagrams_is_dropped_unread() {
        let limits = GateLimits {
            max_datagrams_per_s: 100.0,
            ..GateLimits::default()
        };
        let mut g = PacketGate::new(limits, HeaderMode::Auto);
        let junk = vec![0xA5u8; 64];
        for _ in 0..1_000 {
            let _ = g.admit(&junk, NOW);
        }
        assert_eq!(g.counters.malformed, 100, "only a second's worth decoded");
        assert_eq!(g.counters.rate_limited, 900);
        assert!(matches!(g.admit(&junk, NOW), Err(Dropped::Flood { .. })));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2_000))]

        /// Any bytes at all: a verdict, never a panic.
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2_000)) {
            let mut g = gate();
            let _ = g.admit(&bytes, NOW);
            prop_assert_eq!(g.counters.received, 1);
        }

        /// A valid CAM with bytes flipped or cut: counted either way, never a panic.
        #[test]
        fn corrupted_cams_never_panic(flips in proptest::collection::vec((0usize..64, any::<u8>()), 1..6), cut in 0usize..64) {
            let mut bytes = cam_at(9, NOW);
            for (at, x) in flips {
                let i = at % bytes.len();
                bytes[i] ^= x;
            }
            bytes.truncate(bytes.len().saturating_sub(cut % 8));
            let mut g = gate();
            let _ = g.admit(&bytes, NOW);
            prop_assert_eq!(g.counters.received, g.counters.cams + g.counters.instructions + g.counters.dropped());
        }
    }
}
