//! Running the stack from one command: the [`supervisor`] that starts each service as its own
//! process and restarts it when it dies, the README's [`demo`] (a memory, the whole stack on
//! simulated encounters, decisions printed as they happen) and the hop-by-hop latency
//! [`profile`] of a running or recorded stack, and the hour-long memory [`soak`].

pub mod demo;
pub mod error;
pub mod profile;
pub mod soak;
pub mod supervisor;

pub use error::{LaunchError, Result};
