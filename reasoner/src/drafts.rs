//! Drafts for the eHMI message: the messages the model wrote before and those of the worked
//! examples, as token ids. The decoder checks a draft in one forward pass and keeps it only as
//! far as greedy decoding agrees (`Continuation::generate_drafted`), so a draft makes a message
//! cheaper, never different. The small model writes a handful of messages over and over, which
//! is what makes this pay.

use super::prompt::MessageKind;
use ipc_schema::{DrivingStyle, HvIntent, MetaAction};

/// Messages kept per decision and in all.
const PER_DECISION: usize = 4;
const IN_ALL: usize = 32;

type Decision = (HvIntent, DrivingStyle, MetaAction);

#[derive(Clone, Debug, Default)]
pub struct MessageDrafts {
    /// The worked examples' messages (never forgotten).
    examples: Vec<(MessageKind, Vec<u32>)>,
    /// Written messages, newest last.
    written: Vec<(Decision, Vec<u32>)>,
}

impl MessageDrafts {
    pub fn new(examples: Vec<(MessageKind, Vec<u32>)>) -> Self {
        Self {
            examples,
            written: Vec::new(),
        }
    }

    /// Keeps a message the model wrote for `decision` (its tokens as generated).
    pub fn remember(&mut self, decision: Decision, tokens: Vec<u32>) {
        if tokens.is_empty() {
            return;
        }
        self.written
            .retain(|(d, t)| !(*d == decision && *t == tokens));
        self.written.push((decision, tokens));
        while self.written.iter().filter(|(d, _)| *d == decision).count() > PER_DECISION {
            if let Some(oldest) = self.written.iter().position(|(d, _)| *d == decision) {
                self.written.remove(oldest);
            }
        }
        if self.written.len() > IN_ALL {
            self.written.remove(0);
        }
    }

    /// Drafts most likely to be right first: what was written for the same decision (newest
    /// first), then for the same kind of message, then the examples of that kind, then the
    /// rest.
    pub fn for_decision(&self, decision: Decision) -> Vec<Vec<u32>> {
        let kind = MessageKind::of(decision.0, decision.2);
        let same_kind = |d: &Decision| MessageKind::of(d.0, d.2) == kind;
        let newest_first = || self.written.iter().rev();
        let mut drafts: Vec<Vec<u32>> = Vec::new();
        let mut add = |t: &Vec<u32>| {
            if !drafts.contains(t) {
                drafts.push(t.clone());
            }
        };
        newest_first()
            .filter(|(d, _)| *d == decision)
            .for_each(|(_, t)| add(t));
        newest_first()
            .filter(|(d, _)| same_kind(d))
            .for_each(|(_, t)| add(t));
        self.examples
            .iter()
            .filter(|(k, _)| *k == kind)
            .for_each(|(_, t)| add(t));
        newest_first().for_each(|(_, t)| add(t));
        self.examples.iter().for_each(|(_, t)| add(t));
        drafts
    }

    pub fn written(&self) -> usize {
        self.written.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SLOW: Decision = (HvIntent::Rush, DrivingStyle::Aggressive, MetaAction::Slower);
    const GO: Decision = (
        HvIntent::Yield,
        DrivingStyle::Conservative,
        MetaAction::Faster,
    );

    #[test]
    fn the_same_decision_comes_first_and_memory_is_bounded() {
        let mut drafts = MessageDrafts::new(vec![
            (MessageKind::HumanFirst, vec![9]),
            (MessageKind::AvFirstFaster, vec![8]),
        ]);
        assert_eq!(drafts.for_decision(GO), vec![vec![8], vec![9]]);
        drafts.remember(SLOW, vec![1, 2]);
        drafts.remember(GO, vec![3, 4]);
        drafts.remember(GO, vec![3, 4]);
        assert_eq!(drafts.written(), 2, "a message is kept once");
        assert_eq!(
            drafts.for_decision(GO),
            vec![vec![3, 4], vec![8], vec![1, 2], vec![9]]
        );
        for k in 0..10 {
            drafts.remember(GO, vec![5, k]);
        }
        let for_go = drafts.for_decision(GO);
        assert_eq!(for_go[0], vec![5, 9], "newest first");
        assert_eq!(drafts.written(), PER_DECISION + 1);
        for k in 0..100 {
            drafts.remember(
                (HvIntent::Yield, DrivingStyle::General, MetaAction::Idle),
                vec![k],
            );
        }
        assert!(drafts.written() <= IN_ALL);
    }
}
