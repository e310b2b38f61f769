//! Co-simulation with Eclipse SUMO: SUMO drives the humans (its car-following and junction
//! models, its vehicle types), one of our policies drives the AV through TraCI.
//!
//! Each step SUMO's vehicles become the simulator's [`world_model::scene::Vehicle`]s on
//! routes built from SUMO's lane shapes ([`network`]), in a [`sim::World`] moved from outside,
//! so the policies, the scene frames and the metrics are the simulator's own; the AV follows
//! the policy's acceleration with SUMO's own control of it off (speed mode 0). Collisions are
//! SUMO's; its SSM device's PET is read beside ours ([`files::read_ssm`]).

pub mod episode;
pub mod files;
pub mod network;
mod session;
pub mod sumo;

pub use episode::{CosimEpisode, CosimPlan, CosimRun, PetPair, run_episode};
pub use sumo::{SumoInstall, SumoProcess};

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum CosimError {
    #[error(transparent)]
    Install(#[from] model_fetch::FetchError),
    #[error("cannot start {program}: {source}")]
    Spawn {
        program: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("sumo exited ({status}); its last output:\n{output}")]
    SumoExited { status: String, output: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("SUMO: {0}")]
    Traci(#[from] traci::TraciError),
    #[error("{what}: unexpected answer from SUMO: {detail}")]
    Answer { what: String, detail: String },
    #[error("{path}: {detail}")]
    BadFile { path: PathBuf, detail: String },
    #[error("route {route:?}: {detail}")]
    Route { route: String, detail: String },
    #[error(
        "the AV {av:?} did not enter the simulation in its first {waited_s} s (is it in the route files?)"
    )]
    NoAv { av: String, waited_s: f64 },
    #[error(transparent)]
    Sim(#[from] sim::world::SimError),
}

impl CosimError {
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CosimError + '_ {
        move |source| CosimError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
