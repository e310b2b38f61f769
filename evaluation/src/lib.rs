//! Evaluation: the Actor-Reasoner and its ablations as AV policies of the simulator, the
//! Reasoner driving to build memories, and the style observer scored against the simulator's
//! ground truth.
//!
//! - [`ReasonerDriver`]: the Reasoner drives the AV; its decisions pass the insertion filter
//!   into the style block it inferred (the paper's Algorithm 1). [`train`] runs it over seeded
//!   episodes on parallel workers into a memory file, resumably; [`reflection`] replays the
//!   decisions of episodes that went wrong under the other actions ([`training_episode`]).
//! - [`ActorReasoner`]: the Actor acts every step from the memory while the Reasoner runs in
//!   parallel, its verdicts landing in simulated time as late as its latency makes them (the
//!   paper's Algorithm 2); the ablations and the Reasoner-only driver are its variants.
//! - [`observer_eval`]: the style observer on seeded baseline episodes, with its ceiling;
//!   [`reasoner_styles`]: the Reasoner asked beside it.
//! - [`agent_runs`]: the Actor-Reasoner variants over seeded episodes, with what they measured.
//! - [`intent_eval`]: the instruction intent model on the corpus's held-out split;
//!   [`label_agreement`]: each verdict source against hand-labelled scenes.
//! - [`calibration_runs`]: IRL of the humans' parameters from recorded trajectories;
//!   [`trajectory_recording`]: what `eval --trajectories` records of each human.
//! - [`runner`]: `eval`'s engine over all of these; [`tables`]: what it prints.
//! - [`run_file`]: the files `eval --results` keeps; [`report`] turns them into the paper's
//!   tables and figures ([`plots`]).

pub mod actor_reasoner;
pub mod agent_runs;
pub mod calibration_runs;
pub mod error;
pub mod intent_eval;
pub mod label_agreement;
pub mod observer_eval;
pub mod plots;
pub mod reasoner_driver;
pub mod reasoner_styles;
pub mod reflection;
pub mod report;
pub mod run_file;
pub mod runner;
pub mod shipped_memory;
pub mod tables;
pub mod train;
mod train_lock;
pub mod training_episode;
pub mod trajectory_recording;

pub use error::{EvalError, prepare_output};

pub use actor_reasoner::{ActorReasoner, ActorStats, ActorStep, ReasonerLatency, Variant};
pub use reasoner_driver::{DriverStats, ReasonerDriver};
pub use train::{
    TrainError, TrainLock, TrainOptions, TrainProgress, TrainTotals, TrainWorker, train,
};

use memory_index::Experience;
use reasoner::Verdict;
use sim::World;

/// What each human said last, from the world's instruction events.
#[derive(Clone, Debug, Default)]
pub struct Ears {
    latest: Vec<(u32, String)>,
}

impl Ears {
    /// Takes in what was said during the last step.
    pub fn listen(&mut self, world: &World) {
        for event in world.new_instructions() {
            self.latest.retain(|(id, _)| *id != event.vehicle_id);
            self.latest.push((event.vehicle_id, event.text.clone()));
        }
    }

    pub fn latest(&self, vehicle_id: u32) -> Option<&str> {
        self.latest
            .iter()
            .find(|(id, _)| *id == vehicle_id)
            .map(|(_, t)| t.as_str())
    }

    pub fn clear(&mut self) {
        self.latest.clear();
    }
}

/// The paper's experience description E = [intent, style, instruction, eHMI] of a verdict,
/// with the understood intent of the words beside them.
pub fn experience_of(verdict: &Verdict) -> Experience {
    Experience {
        intent: verdict.intent,
        style: verdict.style,
        instruction: verdict.instruction.clone().unwrap_or_default(),
        said_intent: actor::said_intent(verdict.instruction_reading.as_ref()),
        ehmi: verdict.ehmi.clone(),
    }
}
