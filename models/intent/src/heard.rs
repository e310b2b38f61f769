//! What each human said last, and how it was understood: the one cache of heard words, used by
//! the Reasoner and by the Actor.

use crate::InstructionReading;
use std::collections::HashMap;

/// What each human said last and how it was understood. Words said again (a re-sent V2V
/// message) keep their reading, so each sentence is read (embedded) once.
#[derive(Debug, Default)]
pub struct HeardWords {
    latest: HashMap<u32, (String, Option<InstructionReading>)>,
    /// Counts every utterance heard: a belief built before it is out of date.
    generation: u64,
}

impl HeardWords {
    /// Takes in `text` from `vehicle`, read by `read` unless it repeats the last words.
    pub fn hear(
        &mut self,
        vehicle: u32,
        text: &str,
        read: impl FnOnce(&str) -> Option<InstructionReading>,
    ) {
        let known = self
            .latest
            .get(&vehicle)
            .filter(|(t, _)| t == text)
            .map(|(_, r)| *r);
        let reading = known.unwrap_or_else(|| read(text));
        self.latest.insert(vehicle, (text.to_string(), reading));
        self.generation += 1;
    }

    /// The latest words of `vehicle`, and their reading.
    pub fn of(&self, vehicle: u32) -> (Option<&str>, Option<&InstructionReading>) {
        match self.latest.get(&vehicle) {
            Some((text, reading)) => (Some(text.as_str()), reading.as_ref()),
            None => (None, None),
        }
    }

    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Forgets every human's words (a new encounter).
    pub fn clear(&mut self) {
        self.latest.clear();
        self.generation += 1;
    }
}
