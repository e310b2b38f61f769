//! The deployed Actor-Reasoner: the processes of design.md as library code, so the `ar-*`
//! binaries, `actor-reasoner launch` and the tests run the same loops.
//!
//! - [`ipc`]: the iceoryx2 topics every process shares.
//! - [`v2v`]: ETSI CAMs and instruction messages over UDP, and the gate that checks them.

pub mod ipc;
pub mod v2v;
