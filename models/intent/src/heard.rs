//! What each human said last, and how it was understood: the one cache of heard words, used by
//! the Reasoner and by the Actor.

use crate::InstructionReading;
use std::collections::HashMap;

/// Most humans whose words are kept: a junction has a handful; a flood of invented senders
/// must not grow the map (the longest-unheard one is forgotten first).
pub const MAX_SPEAKERS: usize = 64;

#[derive(Debug)]
struct Heard {
    text: String,
    reading: Option<InstructionReading>,
    /// When it was said (monotonic ns); `None` when the caller has no clock (simulation).
    spoken_at_ns: Option<u64>,
    /// Order of hearing, for forgetting the longest-unheard speaker first.
    heard_order: u64,
}

/// What each human said last and how it was understood. Words said again (a re-sent V2V
/// message) keep their reading, so each sentence is read (embedded) once.
#[derive(Debug, Default)]
pub struct HeardWords {
    latest: HashMap<u32, Heard>,
    /// Counts every change (words heard or forgotten): a belief built before it is out of date.
    generation: u64,
}

impl HeardWords {
    /// Takes in `text` from `vehicle`, said at `spoken_at_ns`, read by `read` unless it
    /// repeats the last words.
    pub fn hear(
        &mut self,
        vehicle: u32,
        text: &str,
        spoken_at_ns: Option<u64>,
        read: impl FnOnce(&str) -> Option<InstructionReading>,
    ) {
        let known = self
            .latest
            .get(&vehicle)
            .filter(|h| h.text == text)
            .map(|h| h.reading);
        let reading = known.unwrap_or_else(|| read(text));
        if !self.latest.contains_key(&vehicle)
            && self.latest.len() >= MAX_SPEAKERS
            && let Some(oldest) = self
                .latest
                .iter()
                .min_by_key(|(_, h)| h.heard_order)
                .map(|(id, _)| *id)
        {
            self.latest.remove(&oldest);
        }
        self.generation += 1;
        self.latest.insert(
            vehicle,
            Heard {
                text: text.to_string(),
                reading,
                spoken_at_ns,
                heard_order: self.generation,
            },
        );
    }

    /// The latest words of `vehicle`, and their reading.
    pub fn of(&self, vehicle: u32) -> (Option<&str>, Option<&InstructionReading>) {
        match self.latest.get(&vehicle) {
            Some(h) => (Some(h.text.as_str()), h.reading.as_ref()),
            None => (None, None),
        }
    }

    pub fn generation(&self) -> u64 {
        self.generation
    }

    pub fn len(&self) -> usize {
        self.latest.len()
    }

    pub fn is_empty(&self) -> bool {
        self.latest.is_empty()
    }

    /// Forgets words said before `cutoff_ns` (words without a time are kept); how many.
    pub fn forget_said_before(&mut self, cutoff_ns: u64) -> usize {
        let before = self.latest.len();
        self.latest
            .retain(|_, h| h.spoken_at_ns.is_none_or(|t| t >= cutoff_ns));
        let forgotten = before - self.latest.len();
        if forgotten > 0 {
            self.generation += 1;
        }
        forgotten
    }

    /// Forgets every human's words (a new encounter).
    pub fn clear(&mut self) {
        self.latest.clear();
        self.generation += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unread(_: &str) -> Option<InstructionReading> {
        None
    }

    #[test]
    fn old_words_are_forgotten_and_the_change_is_seen() {
        let mut heard = HeardWords::default();
        heard.hear(1, "I will wait", Some(1_000), unread);
        heard.hear(2, "go ahead", Some(5_000), unread);
        heard.hear(3, "after you", None, unread);
        let generation = heard.generation();
        assert_eq!(heard.forget_said_before(2_000), 1);
        assert!(
            heard.generation() > generation,
            "beliefs built before are stale"
        );
        assert_eq!(heard.of(1).0, None);
        assert_eq!(heard.of(2).0, Some("go ahead"));
        assert_eq!(heard.of(3).0, Some("after you"), "no time: kept");
        let generation = heard.generation();
        assert_eq!(heard.forget_said_before(2_000), 0);
        assert_eq!(heard.generation(), generation, "nothing changed");
    }

    #[test]
    fn a_flood_of_speakers_is_bounded_and_forgets_the_longest_unheard() {
        let mut heard = HeardWords::default();
        heard.hear(7, "I will wait", Some(0), unread);
        for sender in 100..100 + 2 * MAX_SPEAKERS as u32 {
            heard.hear(sender, "go", Some(0), unread);
            // The real human speaks again now and then: it stays.
            if sender % 16 == 0 {
                heard.hear(7, "I will wait", Some(0), unread);
            }
        }
        assert_eq!(heard.len(), MAX_SPEAKERS);
        assert_eq!(heard.of(7).0, Some("I will wait"));
        assert_eq!(heard.of(100).0, None, "the longest unheard went first");
    }
}
