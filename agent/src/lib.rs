//! The Actor-Reasoner as AV policies of the simulator (issue 9):
//!
//! - [`ReasonerDriver`]: the Reasoner drives the AV in training mode; its decisions pass the
//!   insertion filter into the style block it inferred (the paper's Algorithm 1). [`train`]
//!   runs it over seeded episodes into a memory file, resumably.
//! - [`ActorReasoner`]: the Actor acts every step from the memory while the Reasoner runs in
//!   parallel, its verdicts landing in simulated time as late as its latency makes them (the
//!   paper's Algorithm 2); the ablations and the Reasoner-only driver are its variants.
//!
//! The same library code runs here, in the tests and in the services.

pub mod actor;
pub mod driver;
pub mod guard;
pub mod train;

pub use actor::{Actor, ActorReasoner, ActorStats, Belief, Decision, ReasonerLatency, Variant};
pub use driver::{DriverStats, ReasonerDriver};
pub use guard::{GuardConfig, GuardOverride, guard};
pub use train::{TrainError, TrainLock, TrainOptions, TrainProgress, train};

use ipc_schema::{HvIntent, MetaAction};
use memory_index::Experience;
use models::intent::InstructionReading;
use models::reasoner::Verdict;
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
/// with the understood intent of the words beside them (issue 7).
pub fn experience_of(verdict: &Verdict) -> Experience {
    Experience {
        intent: verdict.intent,
        style: verdict.style,
        instruction: verdict.instruction.clone().unwrap_or_default(),
        said_intent: said_intent(verdict.instruction_reading.as_ref()),
        ehmi: verdict.ehmi.clone(),
    }
}

/// The experience before any verdict: nothing known, the general block, what was said and
/// how it was understood.
pub fn initial_experience(
    instruction: Option<&str>,
    reading: Option<&InstructionReading>,
) -> Experience {
    Experience {
        intent: HvIntent::Unknown,
        style: ipc_schema::DrivingStyle::General,
        instruction: instruction.unwrap_or_default().to_string(),
        said_intent: said_intent(reading),
        ehmi: String::new(),
    }
}

/// The intent the words were understood as; words the model could not read are "unclear".
pub fn said_intent(reading: Option<&InstructionReading>) -> Option<HvIntent> {
    Some(reading.map_or(HvIntent::Unknown, |r| r.intent.to_hv_intent()))
}

/// The AV's opponent in `scene` (the human of highest risk): its index among the others and
/// its vehicle id.
pub fn opponent(scene: &ipc_schema::SceneFrame) -> Option<(usize, u32)> {
    let index = memory_index::select_opponent(scene).ok().flatten()?;
    let id = scene.others().ok()?.get(index)?.vehicle_id;
    Some((index, id))
}

/// Without a conflict ahead the AV drives on to its cruising speed.
pub const NO_CONFLICT_ACTION: MetaAction = MetaAction::Faster;
