//! What every input from outside the vehicle passes before it is believed: its age, its order
//! (per sender, no replay, no jump), and its rate (per sender and in all). The V2V gate
//! (perception) and the remote instructions (the bridge) use these same checks, on the
//! limits of `perception.limits`.
//!
//! Times are integer milliseconds on whatever clock the caller keeps (ITS time on the V2V
//! side, Unix time for remote instructions); every map is bounded.

use serde::{Deserialize, Serialize};
use std::collections::HashMap;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GateLimits {
    /// Datagrams longer than this are dropped unread.
    pub max_datagram_bytes: usize,
    /// CAMs whose data is older than this are stale.
    pub max_cam_age_ms: u64,
    /// Instructions spoken longer ago than this are stale.
    pub max_instruction_age_ms: u64,
    /// How far ahead of this host's clock a sender's clock may run.
    pub clock_tolerance_ms: u64,
    /// Datagrams decoded per second, from all senders together (the rest dropped unread).
    pub max_datagrams_per_s: f64,
    /// CAMs per second from one station.
    pub max_cams_per_station_per_s: f64,
    /// Instructions per second from one station (or one remote vehicle id).
    pub max_instructions_per_station_per_s: f64,
    /// Instructions per second from all stations together: each one is read by a model.
    pub max_instructions_per_s: f64,
}

impl Default for GateLimits {
    fn default() -> Self {
        Self {
            // A CAM with a long path history is a few hundred bytes; 1 500 is one Ethernet MTU.
            max_datagram_bytes: 1_500,
            max_cam_age_ms: 500,
            max_instruction_age_ms: 5_000,
            clock_tolerance_ms: 100,
            // A hundred stations at the highest CAM rate (10 Hz, ETSI EN 302 637-2) is 1 000.
            max_datagrams_per_s: 4_000.0,
            // Twice the highest CAM rate.
            max_cams_per_station_per_s: 20.0,
            // A driver says a sentence in a second or two.
            max_instructions_per_station_per_s: 2.0,
            max_instructions_per_s: 20.0,
        }
    }
}

/// Whether V2V packets must be signed (ETSI TS 103 097; see docs/ARCHITECTURE.md).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SecurityMode {
    /// Packets taken as they come: checked for age, order, rate and plausibility only.
    #[default]
    Off,
    /// Only packets signed by a ticket of a trusted authority: CAMs as secured
    /// GeoNetworking, instructions as signed data from the ticket that signs the speaker's
    /// CAMs. Everything else is dropped and counted.
    Secured,
}

/// Senders remembered at most: a junction has dozens; a flood of invented ids must not grow
/// a map without end.
pub const MAX_REMEMBERED_STATIONS: usize = 1_024;
/// A sender unheard for this long is forgotten first when a map is full.
const FORGET_AFTER_MS: u64 = 60_000;
/// An instruction's sequence may run at most this far ahead of the sender's last one: one
/// forged message numbered u32::MAX must not make every later one look like a replay.
pub const MAX_SEQUENCE_JUMP: u32 = 1_024;

/// What is remembered of one sender.
#[derive(Clone, Copy, Debug)]
pub struct Seen<T> {
    pub last: T,
    /// When it was last heard.
    pub at_ms: u64,
}

/// Per-sender memory, bounded: full, it forgets the senders unheard longest.
#[derive(Debug)]
pub struct PerStation<T>(HashMap<u32, Seen<T>>);

impl<T: Copy> Default for PerStation<T> {
    fn default() -> Self {
        Self(HashMap::new())
    }
}

impl<T: Copy> PerStation<T> {
    pub fn get(&self, station: u32) -> Option<Seen<T>> {
        self.0.get(&station).copied()
    }

    pub fn remember(&mut self, station: u32, last: T, at_ms: u64) {
        if !self.0.contains_key(&station) && self.0.len() >= MAX_REMEMBERED_STATIONS {
            self.0
                .retain(|_, s| at_ms.saturating_sub(s.at_ms) <= FORGET_AFTER_MS);
            if self.0.len() >= MAX_REMEMBERED_STATIONS
                && let Some(oldest) = self
                    .0
                    .iter()
                    .min_by_key(|(_, s)| s.at_ms)
                    .map(|(id, _)| *id)
            {
                self.0.remove(&oldest);
            }
        }
        self.0.insert(station, Seen { last, at_ms });
    }

    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// A token bucket: `per_s` tokens a second, at most one second's worth (and at least one)
/// saved up.
#[derive(Clone, Copy, Debug)]
pub struct TokenBucket {
    tokens: f64,
    at_ms: u64,
}

impl TokenBucket {
    /// A full bucket at `now_ms`.
    pub fn full(per_s: f64, now_ms: u64) -> Self {
        Self {
            tokens: per_s.max(1.0),
            at_ms: now_ms,
        }
    }

    /// Takes one token at `now_ms` if there is one.
    pub fn take(&mut self, per_s: f64, now_ms: u64) -> bool {
        let elapsed_s = now_ms.saturating_sub(self.at_ms) as f64 / 1e3;
        self.tokens = (self.tokens + elapsed_s * per_s).min(per_s.max(1.0));
        self.at_ms = self.at_ms.max(now_ms);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// Per-sender token buckets, bounded like [`PerStation`].
#[derive(Debug, Default)]
pub struct PerStationRate(PerStation<TokenBucket>);

impl PerStationRate {
    /// Whether `station` may send one more at `now_ms`, at most `per_s` a second.
    pub fn allow(&mut self, station: u32, per_s: f64, now_ms: u64) -> bool {
        let mut bucket = self
            .0
            .get(station)
            .map_or_else(|| TokenBucket::full(per_s, now_ms), |s| s.last);
        let allowed = bucket.take(per_s, now_ms);
        self.0.remember(station, bucket, now_ms);
        allowed
    }

    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// The age of something stamped `at_ms` when the clock reads `now_ms` (negative: stamped
/// ahead), if it is at most `max_age_ms` old and at most `clock_tolerance_ms` ahead; else
/// `Err` with that age.
pub fn fresh_age_ms(
    at_ms: u64,
    now_ms: u64,
    max_age_ms: u64,
    clock_tolerance_ms: u64,
) -> Result<i64, i64> {
    let age_ms = now_ms as i64 - at_ms as i64;
    if age_ms > max_age_ms as i64 || -age_ms > clock_tolerance_ms as i64 {
        Err(age_ms)
    } else {
        Ok(age_ms)
    }
}

/// Why an instruction was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refused {
    #[error("instruction from {station} spoken {age_ms} ms ago (limit {limit_ms}, or ahead)")]
    Stale {
        station: u32,
        age_ms: i64,
        limit_ms: u64,
    },
    #[error("replayed instruction from {station}")]
    Replayed { station: u32 },
    #[error(
        "instruction from {station} numbered {to}, {from} before: a jump past {MAX_SEQUENCE_JUMP}"
    )]
    SequenceJump { station: u32, from: u32, to: u32 },
    #[error("{station} sends instructions faster than {per_s} a second")]
    StationRate { station: u32, per_s: f64 },
    #[error("instructions arrive faster than {per_s} a second in all")]
    TotalRate { per_s: f64 },
    #[error("instruction from {station} contains control characters")]
    ControlCharacters { station: u32 },
}

/// The checks every instruction passes, wherever it came from: fresh, in order, not too fast
/// (per sender and in all), printable.
#[derive(Debug)]
pub struct InstructionAdmission {
    limits: GateLimits,
    last_sequence: PerStation<u32>,
    per_station: PerStationRate,
    total: Option<TokenBucket>,
}

impl InstructionAdmission {
    pub fn new(limits: GateLimits) -> Self {
        Self {
            limits,
            last_sequence: PerStation::default(),
            per_station: PerStationRate::default(),
            total: None,
        }
    }

    /// Senders whose sequence is remembered.
    pub fn remembered(&self) -> usize {
        self.last_sequence.len()
    }

    /// Admits `sequence` from `station`, spoken at `spoken_at_ms`, saying `text`, at `now_ms`
    /// (one clock for both). A refused instruction leaves the sender's sequence as it was.
    pub fn admit(
        &mut self,
        station: u32,
        sequence: u32,
        spoken_at_ms: u64,
        text: &str,
        now_ms: u64,
    ) -> Result<(), Refused> {
        let limits = self.limits;
        fresh_age_ms(
            spoken_at_ms,
            now_ms,
            limits.max_instruction_age_ms,
            limits.clock_tolerance_ms,
        )
        .map_err(|age_ms| Refused::Stale {
            station,
            age_ms,
            limit_ms: limits.max_instruction_age_ms,
        })?;
        if text.chars().any(char::is_control) {
            return Err(Refused::ControlCharacters { station });
        }
        // A sender unheard for longer than an instruction lives may have restarted its count.
        let recent = self
            .last_sequence
            .get(station)
            .filter(|s| now_ms.saturating_sub(s.at_ms) <= limits.max_instruction_age_ms);
        if let Some(seen) = recent {
            if sequence <= seen.last {
                return Err(Refused::Replayed { station });
            }
            if sequence - seen.last > MAX_SEQUENCE_JUMP {
                return Err(Refused::SequenceJump {
                    station,
                    from: seen.last,
                    to: sequence,
                });
            }
        }
        let per_s = limits.max_instructions_per_station_per_s;
        if !self.per_station.allow(station, per_s, now_ms) {
            return Err(Refused::StationRate { station, per_s });
        }
        let total_per_s = limits.max_instructions_per_s;
        let total = self
            .total
            .get_or_insert_with(|| TokenBucket::full(total_per_s, now_ms));
        if !total.take(total_per_s, now_ms) {
            return Err(Refused::TotalRate { per_s: total_per_s });
        }
        self.last_sequence.remember(station, sequence, now_ms);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NOW: u64 = 1_000_000;

    #[test]
    fn a_bucket_gives_its_rate_and_one_second_of_burst() {
        let mut bucket = TokenBucket::full(10.0, NOW);
        let burst = (0..100).filter(|_| bucket.take(10.0, NOW)).count();
        assert_eq!(burst, 10);
        // Over the next two seconds, at 1 kHz: 20 more.
        let later = (1..=2_000).filter(|ms| bucket.take(10.0, NOW + ms)).count();
        assert_eq!(later, 20);
        // A clock that steps back gives nothing extra.
        assert!(!bucket.take(10.0, NOW));
    }

    #[test]
    fn a_slow_rate_still_lets_one_through() {
        let mut bucket = TokenBucket::full(0.5, NOW);
        assert!(bucket.take(0.5, NOW));
        assert!(!bucket.take(0.5, NOW + 1_000));
        assert!(bucket.take(0.5, NOW + 2_000));
    }

    #[test]
    fn per_station_rates_are_bounded_and_separate() {
        let mut rates = PerStationRate::default();
        assert!(rates.allow(1, 1.0, NOW));
        assert!(!rates.allow(1, 1.0, NOW + 10));
        assert!(rates.allow(2, 1.0, NOW + 10), "another station");
        for station in 0..3 * MAX_REMEMBERED_STATIONS as u32 {
            rates.allow(station, 1.0, NOW + 20);
        }
        assert_eq!(rates.len(), MAX_REMEMBERED_STATIONS);
    }

    fn admission() -> InstructionAdmission {
        InstructionAdmission::new(GateLimits::default())
    }

    #[test]
    fn instructions_are_checked_for_age_order_and_text() {
        let mut a = admission();
        assert_eq!(a.admit(3, 1, NOW - 10, "after you", NOW), Ok(()));
        assert_eq!(
            a.admit(3, 1, NOW - 10, "after you", NOW + 1_000),
            Err(Refused::Replayed { station: 3 })
        );
        assert!(matches!(
            a.admit(3, 2, NOW - 60_000, "go", NOW + 1_000),
            Err(Refused::Stale { .. })
        ));
        assert!(matches!(
            a.admit(3, 2, NOW + 5_000, "go", NOW + 1_000),
            Err(Refused::Stale { .. })
        ));
        assert_eq!(
            a.admit(3, 2, NOW + 1_000, "go\u{1b}[2J", NOW + 1_000),
            Err(Refused::ControlCharacters { station: 3 })
        );
        assert_eq!(a.admit(3, 2, NOW + 1_000, "go", NOW + 1_000), Ok(()));
    }

    #[test]
    fn one_forged_sequence_number_does_not_silence_a_sender() {
        let mut a = admission();
        assert_eq!(a.admit(3, 5, NOW, "a", NOW), Ok(()));
        assert!(matches!(
            a.admit(3, u32::MAX, NOW + 600, "b", NOW + 600),
            Err(Refused::SequenceJump { .. })
        ));
        assert_eq!(a.admit(3, 6, NOW + 1_200, "c", NOW + 1_200), Ok(()));
        // Silent for longer than an instruction lives, a sender may start again from 1.
        let later = NOW + 1_200 + GateLimits::default().max_instruction_age_ms + 1;
        assert_eq!(a.admit(3, 1, later, "d", later), Ok(()));
    }

    #[test]
    fn a_flood_is_cut_per_sender_and_in_all() {
        let mut a = admission();
        let limits = GateLimits::default();
        // Ten senders, 1 000 instructions a second each, for two seconds.
        let mut admitted = [0u32; 10];
        let mut sequence = [0u32; 10];
        for ms in 0..2_000u64 {
            for (station, n) in admitted.iter_mut().enumerate() {
                sequence[station] += 1;
                if a.admit(station as u32, sequence[station], NOW + ms, "x", NOW + ms)
                    .is_ok()
                {
                    *n += 1;
                }
            }
        }
        let total: u32 = admitted.iter().sum();
        let most = f64::from(*admitted.iter().max().unwrap_or(&0));
        // At most one second of burst plus two of rate, per sender and in all.
        assert!(most <= 3.0 * limits.max_instructions_per_station_per_s);
        assert!(f64::from(total) <= 3.0 * limits.max_instructions_per_s);
        assert!(total > 0);
    }
}
