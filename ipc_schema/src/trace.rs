//! Hop time stamps carried in every message header, so latency can be accounted hop by hop
//! across processes. Stamps are CLOCK_MONOTONIC nanoseconds, one clock for every process on
//! the host.

use crate::{HopStage, SchemaError};
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Most hops one message records (scene -> command -> actuation takes six).
pub const MAX_HOPS: usize = 8;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
pub struct Hop {
    stage: u8,
    reserved: [u8; 7],
    pub monotonic_ns: u64,
}

impl Hop {
    pub fn stage(&self) -> Result<HopStage, SchemaError> {
        HopStage::try_from(self.stage)
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
pub struct HopTrace {
    count: u32,
    reserved: u32,
    hops: [Hop; MAX_HOPS],
}

impl HopTrace {
    /// Appends a hop; a full trace keeps its first hops (the oldest are the informative ones).
    pub fn push(&mut self, stage: HopStage, monotonic_ns: u64) {
        let index = self.count as usize;
        if index < MAX_HOPS {
            self.hops[index] = Hop {
                stage: stage.code(),
                reserved: [0; 7],
                monotonic_ns,
            };
            self.count += 1;
        }
    }

    /// The recorded hops (a corrupt count from shared memory is clamped).
    pub fn hops(&self) -> &[Hop] {
        &self.hops[..(self.count as usize).min(MAX_HOPS)]
    }

    /// The time stamp of the first hop at `stage`.
    pub fn at(&self, stage: HopStage) -> Option<u64> {
        self.hops()
            .iter()
            .find(|h| h.stage == stage.code())
            .map(|h| h.monotonic_ns)
    }

    pub fn clear(&mut self) {
        *self = Self::default();
    }
}

/// CLOCK_MONOTONIC now, in nanoseconds: comparable between processes on one host.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec and CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return 0;
    }
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_trace_keeps_its_first_hops() {
        let mut t = HopTrace::default();
        for i in 0..(MAX_HOPS as u64 + 3) {
            t.push(HopStage::ScenePublished, i);
        }
        assert_eq!(t.hops().len(), MAX_HOPS);
        assert_eq!(t.hops()[0].monotonic_ns, 0);
        t.count = u32::MAX;
        assert_eq!(t.hops().len(), MAX_HOPS, "a corrupt count is clamped");
    }

    #[test]
    fn monotonic_clock_moves_forward() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0 && b >= a);
    }
}
