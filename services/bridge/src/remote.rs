//! Remote instructions: JSON `HvInstructionJson` on zenoh `av/<vehicle>/instruction/remote`,
//! checked as perception checks a V2V instruction (`stack::admission`, on the limits of
//! `perception.limits`) before they reach the local `instruction` topic.
//!
//! A remote sender does not share this host's monotonic clock, so on this key two fields
//! read differently from the local mirror's:
//! - `spoken_at_ns`: the sender's wall clock (Unix time, ns) when the words were said; the
//!   instruction goes on with that age on this host's monotonic clock;
//! - `header.sequence`: the sender's count, increasing per `vehicle_id` (at most u32::MAX).

use ipc_schema::mirror::HvInstructionJson;
use ipc_schema::{HopStage, HvInstruction, monotonic_ns};
use stack::admission::{GateLimits, InstructionAdmission};
use stack::ipc::Outbox;
use stack::service::ServiceError;

/// Refusals logged one by one before the log only counts them: a flood must not flood it.
const LOGGED_REFUSALS: u64 = 10;

/// This host's wall clock, Unix milliseconds.
fn unix_now_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// The checks a remote instruction passes; what is published for it.
#[derive(Debug)]
pub struct RemoteAdmission {
    admission: InstructionAdmission,
}

impl RemoteAdmission {
    pub fn new(limits: GateLimits) -> Self {
        Self {
            admission: InstructionAdmission::new(limits),
        }
    }

    /// The local instruction for `payload`, received when this host's clocks read
    /// `now_unix_ms` and `now_monotonic_ns`, or why not.
    pub fn admit(
        &mut self,
        payload: &[u8],
        now_unix_ms: u64,
        now_monotonic_ns: u64,
    ) -> Result<HvInstruction, String> {
        let json = serde_json::from_slice::<HvInstructionJson>(payload)
            .map_err(|e| format!("not an instruction: {e}"))?;
        let mut instruction = HvInstruction::try_from(&json).map_err(|e| e.to_string())?;
        let sequence = u32::try_from(json.header.sequence).map_err(|_| {
            format!(
                "sequence {} from {} is past u32::MAX",
                json.header.sequence, json.vehicle_id
            )
        })?;
        let text = instruction.text.as_str().map_err(|e| e.to_string())?;
        let spoken_at_unix_ms = json.spoken_at_ns / 1_000_000;
        self.admission
            .admit(
                json.vehicle_id,
                sequence,
                spoken_at_unix_ms,
                text,
                now_unix_ms,
            )
            .map_err(|e| e.to_string())?;
        // Admitted: at most the clock tolerance ahead, at most the age limit old.
        let age_ns = now_unix_ms.saturating_sub(spoken_at_unix_ms) * 1_000_000;
        instruction.spoken_at_ns = now_monotonic_ns.saturating_sub(age_ns);
        instruction.header.stamp_ns = now_monotonic_ns;
        instruction.header.trace.clear();
        instruction
            .header
            .trace
            .push(HopStage::InstructionPublished, now_monotonic_ns);
        Ok(instruction)
    }
}

/// The zenoh subscriber, the checks and the local topic remote instructions go to.
pub struct RemoteInstructions {
    subscriber:
        zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    local: Outbox<HvInstruction>,
    admission: RemoteAdmission,
    pub accepted: u64,
    pub refused: u64,
}

impl RemoteInstructions {
    pub fn new(
        subscriber: zenoh::pubsub::Subscriber<
            zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>,
        >,
        local: Outbox<HvInstruction>,
        limits: GateLimits,
    ) -> Self {
        Self {
            subscriber,
            local,
            admission: RemoteAdmission::new(limits),
            accepted: 0,
            refused: 0,
        }
    }

    /// Publishes every remote instruction that passes.
    pub fn take_in(&mut self) -> Result<(), ServiceError> {
        while let Ok(Some(sample)) = self.subscriber.try_recv() {
            let payload = sample.payload().to_bytes();
            match self
                .admission
                .admit(&payload, unix_now_ms(), monotonic_ns())
            {
                Ok(instruction) => {
                    self.local.send(instruction)?;
                    self.accepted += 1;
                }
                Err(e) => {
                    self.refused += 1;
                    if self.refused <= LOGGED_REFUSALS {
                        tracing::warn!("refused a remote instruction: {e}");
                    } else if self.refused == LOGGED_REFUSALS + 1 {
                        tracing::warn!("refusing more remote instructions: counted in the health");
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NOW_MS: u64 = 1_800_000_000_000;
    const MONO_NS: u64 = 50_000_000_000;

    fn json(vehicle: u32, sequence: u64, spoken_at_ms: u64, text: &str) -> Vec<u8> {
        serde_json::to_vec(&serde_json::json!({
            "schema_version": ipc_schema::mirror::JSON_SCHEMA_VERSION,
            "header": { "sequence": sequence, "stamp_ns": 0 },
            "vehicle_id": vehicle,
            "spoken_at_ns": spoken_at_ms * 1_000_000,
            "text": { "text": text },
        }))
        .expect("json")
    }

    #[test]
    fn a_fresh_instruction_gets_its_age_on_this_clock() {
        let mut a = RemoteAdmission::new(GateLimits::default());
        let i = a
            .admit(&json(7, 1, NOW_MS - 300, "after you"), NOW_MS, MONO_NS)
            .expect("fresh");
        assert_eq!(i.vehicle_id, 7);
        assert_eq!(i.spoken_at_ns, MONO_NS - 300_000_000);
        assert_eq!(i.text.as_str(), Ok("after you"));
    }

    #[test]
    fn stale_replayed_forged_and_garbled_instructions_are_refused() {
        let mut a = RemoteAdmission::new(GateLimits::default());
        let mut refused = |payload: Vec<u8>, what: &str| {
            let e = a
                .admit(&payload, NOW_MS, MONO_NS)
                .expect_err("must be refused");
            assert!(e.contains(what), "{e} does not say {what}");
        };
        refused(json(7, 1, NOW_MS - 60_000, "go"), "ago");
        // Words that would never expire: spoken at the end of time.
        refused(json(7, 1, u64::MAX / 1_000_000, "go"), "ago");
        refused(json(7, 1, NOW_MS, "go\u{7}"), "control");
        refused(json(7, 1 << 40, NOW_MS, "go"), "u32");
        refused(b"{not json".to_vec(), "not an instruction");
        assert!(a.admit(&json(7, 5, NOW_MS, "go"), NOW_MS, MONO_NS).is_ok());
        let e = a
            .admit(&json(7, 5, NOW_MS, "go"), NOW_MS + 600, MONO_NS)
            .expect_err("replay");
        assert!(e.contains("replayed"), "{e}");
    }

    #[test]
    fn a_flood_from_one_vehicle_is_cut_to_its_rate() {
        let limits = GateLimits::default();
        let mut a = RemoteAdmission::new(limits);
        let admitted = (1..=1_000u64)
            .filter(|n| {
                a.admit(&json(7, *n, NOW_MS + n, "go"), NOW_MS + n, MONO_NS)
                    .is_ok()
            })
            .count();
        assert!(admitted as f64 <= 2.0 * limits.max_instructions_per_station_per_s);
        assert!(admitted >= 1);
    }
}
