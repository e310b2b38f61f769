//! The eHMI message: bounded to what a display may show, and checked against the decision it
//! announces (a message that says the opposite about who passes first is replaced by the
//! rule's message for that decision, `ipc_schema::MetaAction::rule_message`).

use crate::prompt::MessageKind;

/// The eHMI message as the display may show it: one line of printable text with at least one
/// word, cut to `max_words` words; anything else is garbage and says why.
pub fn bound_ehmi(raw: &str, max_words: usize) -> Result<String, String> {
    let line = raw.lines().next().unwrap_or("").trim();
    let cleaned: String = line
        .chars()
        .filter(|c| !matches!(c, '"' | '\u{201c}' | '\u{201d}' | '*'))
        .collect();
    if cleaned.chars().any(|c| c.is_control()) {
        return Err(format!("eHMI message has control characters: {raw:?}"));
    }
    let words: Vec<&str> = cleaned.split_whitespace().collect();
    let wordy = words
        .iter()
        .filter(|w| w.chars().filter(|c| c.is_alphabetic()).count() >= 1)
        .count();
    if words.is_empty() || wordy * 2 < words.len() {
        return Err(format!("eHMI message is not text: {raw:?}"));
    }
    let mut text = words
        .iter()
        .take(max_words)
        .copied()
        .collect::<Vec<_>>()
        .join(" ");
    if words.len() > max_words {
        text = text.trim_end_matches([',', ';', ':']).to_string();
    }
    Ok(text)
}

/// Why `message` cannot be shown for a decision of `kind`, if it says the opposite about who
/// passes first: a display that tells the human "I will go first" while the AV gives way is
/// worse than none. The message is read with the instruction model's role reader, the AV
/// being the speaker ("I will slow down, you go first": the speaker waits, the listener goes).
pub fn message_contradiction(message: &str, kind: MessageKind) -> Option<String> {
    let roles = intent::roles(message);
    let says_av_goes = roles.speaker_goes > 0.0 || roles.listener_waits > 0.0;
    let says_human_goes = roles.listener_goes > 0.0;
    let says_av_waits = roles.speaker_waits > 0.0;
    let wrong = match kind {
        MessageKind::HumanFirst => says_av_goes.then_some("the AV goes first"),
        MessageKind::AvFirstFaster | MessageKind::AvFirstSteady => {
            (says_human_goes || says_av_waits).then_some("the AV gives way")
        }
        MessageKind::AvFirstSlower => says_human_goes.then_some("the human goes first"),
    }?;
    let decided = if kind.human_first() {
        "the AV gives way"
    } else {
        "the AV passes first"
    };
    Some(format!(
        "eHMI message {message:?} says {wrong}, but {decided}"
    ))
}

/// The model's message bounded and checked against the decision, or the kind's rule message
/// with the reason it was not shown.
pub(crate) fn checked_message(
    raw: &str,
    max_words: usize,
    kind: MessageKind,
) -> (String, Option<String>) {
    match bound_ehmi(raw, max_words) {
        Ok(text) => match message_contradiction(&text, kind) {
            None => (text, None),
            Some(why) => (kind.rule_message().to_string(), Some(why)),
        },
        Err(why) => (kind.rule_message().to_string(), Some(why)),
    }
}

#[cfg(test)]
mod tests {
    use super::{MessageKind, bound_ehmi, message_contradiction};

    #[test]
    fn messages_that_say_the_opposite_of_the_decision_are_caught() {
        for kind in MessageKind::ALL {
            assert_eq!(
                message_contradiction(kind.rule_message(), kind),
                None,
                "{kind:?}"
            );
        }
        for (kind, message) in crate::prompt::example_messages() {
            assert_eq!(
                message_contradiction(message, kind),
                None,
                "{kind:?}: {message}"
            );
        }
        let human_first = MessageKind::HumanFirst;
        for wrong in [
            "Thank you, I will go first",
            "I am going first, please wait",
            "I will not let you in, thank you",
            "I will go first, you go first",
        ] {
            assert!(
                message_contradiction(wrong, human_first).is_some(),
                "{wrong}"
            );
        }
        for right in [
            "I will stop, you go first",
            "Go ahead, I am waiting",
            "After you",
        ] {
            assert_eq!(message_contradiction(right, human_first), None, "{right}");
        }
        for wrong in [
            "I will wait for you",
            "I will let you merge",
            "Go ahead, after you",
        ] {
            assert!(
                message_contradiction(wrong, MessageKind::AvFirstFaster).is_some(),
                "{wrong}"
            );
        }
        // Neither party named: nothing to contradict.
        assert_eq!(
            message_contradiction("Hello there", MessageKind::AvFirstSteady),
            None
        );
    }

    #[test]
    fn messages_are_bounded_or_refused() {
        assert_eq!(
            bound_ehmi(" \"I will slow down, you go first\"\nmore", 8).as_deref(),
            Ok("I will slow down, you go first")
        );
        assert_eq!(
            bound_ehmi("one two three four five six seven eight, nine ten", 8).as_deref(),
            Ok("one two three four five six seven eight")
        );
        for garbage in ["", "   ", "!!! ??? ...", "1 2 3 4", "ok\u{7}bell"] {
            assert!(bound_ehmi(garbage, 8).is_err(), "{garbage:?}");
        }
    }
}
