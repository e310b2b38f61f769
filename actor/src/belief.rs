//! What the Actor believes about its opponent: built from the newest verdict payload
//! (`ipc_schema::ReasonerVerdict`) and the human's latest words (`intent::HeardWords`).

use crate::{initial_experience, said_intent};
use intent::InstructionReading;

use ipc_schema::{DrivingStyle, HvIntent, ReasonerVerdict};
use memory_index::Experience;

/// A belief the Actor can hold between ticks.
#[derive(Clone, Debug, PartialEq)]
pub struct HeldBelief {
    pub experience: Experience,
    pub style: DrivingStyle,
    pub intent: HvIntent,
}

impl HeldBelief {
    /// The paper's experience E = [intent, style, instruction, eHMI] from `verdict` (about the
    /// opponent) and the opponent's `words`; before any usable verdict, nothing known and the
    /// general block.
    pub fn of(
        verdict: Option<&ReasonerVerdict>,
        words: Option<&str>,
        reading: Option<&InstructionReading>,
    ) -> Self {
        let known = verdict.and_then(|v| {
            Some(HeldBelief {
                experience: Experience {
                    intent: v.intent().ok()?,
                    style: v.style().ok()?,
                    instruction: words.unwrap_or_default().to_string(),
                    said_intent: said_intent(reading),
                    ehmi: v.ehmi.as_str().ok()?.to_string(),
                },
                style: v.style().ok()?,
                intent: v.intent().ok()?,
            })
        });
        known.unwrap_or_else(|| HeldBelief {
            experience: initial_experience(words, reading),
            style: DrivingStyle::General,
            intent: HvIntent::Unknown,
        })
    }

    pub fn as_belief(&self) -> crate::Belief<'_> {
        crate::Belief {
            experience: &self.experience,
            style: self.style,
            intent: self.intent,
        }
    }
}
