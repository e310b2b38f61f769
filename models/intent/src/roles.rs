//! Who the words say goes: a shallow reading of roles for the intent model's third feature group.
//!
//! Why: in "after me" / "after you", "give way to me" / "I'll give way", "let me through" / "let
//! you through" the going and the waiting are the same words; only whose going or waiting it is
//! differs, and neither a mean-pooled embedding nor an n-gram seen in training carries that to
//! a new phrasing. This reads, clause by clause, each going or waiting word together with its
//! party (the speaker or the listener, i.e. the human or the AV) and its negation, and sums
//! them into a sign: how much the words say the speaker goes first. The weights on these
//! features are learnt with the rest; nothing here decides an intent by itself.

use super::words;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Party {
    Speaker,
    Listener,
}

/// Role counts of one instruction.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Roles {
    pub speaker_goes: f32,
    pub speaker_waits: f32,
    pub listener_goes: f32,
    pub listener_waits: f32,
    /// The words end in a question mark (asking is not telling).
    pub question: bool,
}

impl Roles {
    /// Positive: the words say the speaker (the human) goes first; negative: the listener does.
    pub fn speaker_first_sign(&self) -> f32 {
        self.speaker_goes + self.listener_waits - self.speaker_waits - self.listener_goes
    }

    /// The feature values, in a fixed order ([`ROLE_FEATURES`] of them).
    pub fn values(&self) -> [f32; ROLE_FEATURES] {
        let sign = self.speaker_first_sign().clamp(-2.0, 2.0);
        [
            self.speaker_goes.min(2.0),
            self.speaker_waits.min(2.0),
            self.listener_goes.min(2.0),
            self.listener_waits.min(2.0),
            sign,
            sign.abs(),
            f32::from(u8::from(self.question)),
        ]
    }

    fn add(&mut self, party: Party, goes: bool) {
        match (party, goes) {
            (Party::Speaker, true) => self.speaker_goes += 1.0,
            (Party::Speaker, false) => self.speaker_waits += 1.0,
            (Party::Listener, true) => self.listener_goes += 1.0,
            (Party::Listener, false) => self.listener_waits += 1.0,
        }
    }
}

pub const ROLE_FEATURES: usize = 7;

fn subject(word: &str) -> Option<Party> {
    match word {
        "i" | "we" => Some(Party::Speaker),
        "you" | "u" | "ya" | "ye" => Some(Party::Listener),
        _ => None,
    }
}

/// A pronoun in any case (object and possessive too).
fn party(word: &str) -> Option<Party> {
    match word {
        "i" | "we" | "me" | "us" | "my" | "our" | "mine" | "myself" => Some(Party::Speaker),
        "you" | "u" | "ya" | "ye" | "your" | "yours" | "yourself" => Some(Party::Listener),
        _ => None,
    }
}

// Kept whole: two vocabulary lists, one word a line; splitting them would only scatter the lists.
/// A word of going (Some(true)) or of waiting (Some(false)).
pub(crate) fn motion(word: &str) -> Option<bool> {
    const GOING: &[&str] = &[
        "go",
        "goes",
        "going",
        "gone",
        "come",
        "coming",
        "pass",
        "passing",
        "proceed",
        "proceeding",
        "cross",
        "crossing",
        "merge",
        "merging",
        "move",
        "moving",
        "drive",
        "driving",
        "enter",
        "entering",
        "turn",
        "turning",
        "pull",
        "pulling",
        "nip",
        "nipping",
        "shoot",
        "shooting",
        "head",
        "heading",
        "push",
        "pushing",
        "squeeze",
        "squeezing",
        "cut",
        "cutting",
        "continue",
        "continuing",
        "carry",
        "carrying",
        "accelerate",
        "accelerating",
        "speed",
        "speeding",
        "faster",
        "quicker",
        "race",
        "racing",
        "hurry",
        "rush",
        "rushing",
        "take",
        "taking",
        "takes",
        "beat",
        "beating",
        "lead",
        "leading",
        "overtake",
        "overtaking",
        "jump",
        "jumping",
        "first",
        "through",
        "ahead",
        "priority",
        "right",
    ];
    const WAITING: &[&str] = &[
        "wait",
        "waiting",
        "waits",
        "stop",
        "stopping",
        "stopped",
        "stops",
        "yield",
        "yielding",
        "brake",
        "braking",
        "hold",
        "holding",
        "slow",
        "slowing",
        "slower",
        "decelerate",
        "decelerating",
        "stay",
        "staying",
        "pause",
        "pausing",
        "hang",
        "hanging",
        "back",
        "backing",
        "ease",
        "easing",
        "behind",
        "after",
        "give",
        "giving",
        "idle",
        "idling",
        "follow",
        "following",
        "second",
        "last",
        "room",
    ];
    if GOING.contains(&word) {
        Some(true)
    } else if WAITING.contains(&word) {
        Some(false)
    } else {
        None
    }
}

/// Words of going that are not verbs: they name a motion only with a subject ("I'm through",
/// "you have priority", "I will be slower"), never as a bare command ("first come, first
/// served").
fn needs_subject(word: &str) -> bool {
    matches!(
        word,
        "first"
            | "through"
            | "ahead"
            | "priority"
            | "right"
            | "second"
            | "last"
            | "room"
            | "faster"
            | "quicker"
            | "slower"
    )
}

fn negator(word: &str) -> bool {
    matches!(word, "not" | "never" | "no" | "nope" | "refuse" | "without")
}

/// One clause's words, and whether it shares the previous clause's subject ("I'll speed up
/// and go").
struct Clause {
    words: Vec<String>,
    same_subject: bool,
}

/// A clause ends at punctuation or at a conjunction.
fn clauses(text: &str) -> Vec<Clause> {
    let mut out = Vec::new();
    for piece in text.split([',', '.', ';', ':', '!', '?', '-', '\u{2014}', '(', ')']) {
        let mut clause = Clause {
            words: Vec::new(),
            same_subject: false,
        };
        for w in words(piece) {
            let same_subject = matches!(w.as_str(), "and" | "then" | "or");
            if same_subject
                || matches!(
                    w.as_str(),
                    "but"
                        | "so"
                        | "because"
                        | "cause"
                        | "cos"
                        | "while"
                        | "until"
                        | "till"
                        | "when"
                        | "once"
                        | "if"
                )
            {
                let done = std::mem::replace(
                    &mut clause,
                    Clause {
                        words: Vec::new(),
                        same_subject,
                    },
                );
                out.push(done);
            } else {
                clause.words.push(w);
            }
        }
        out.push(clause);
    }
    out.retain(|c| !c.words.is_empty());
    out
}

/// Reads the roles of `text`.
pub fn roles(text: &str) -> Roles {
    let mut roles = Roles {
        question: text.trim_end().ends_with('?'),
        ..Roles::default()
    };
    let mut agent = None;
    for clause in clauses(text) {
        let inherited = if clause.same_subject { agent } else { None };
        agent = read_clause(&clause.words, inherited, &mut roles);
    }
    roles
}

// Kept whole: a left-to-right parser over one clause; its constructions share the cursor and state.
/// Reads one clause; returns its subject, if it named one.
fn read_clause(w: &[String], inherited: Option<Party>, roles: &mut Roles) -> Option<Party> {
    let at = |i: usize| w.get(i).map(String::as_str).unwrap_or("");
    let mut agent: Option<Party> = inherited;
    // A clause's own subject comes before its objects: "I'm ignoring you".
    let mut named_subject = false;
    let mut negated = false;
    let mut i = 0;
    while i < w.len() {
        let word = at(i);
        let next = at(i + 1);
        if negator(word) {
            negated = true;
            i += 1;
            continue;
        }
        if let Some(p) = subject(word)
            && !named_subject
        {
            agent = Some(p);
            named_subject = true;
        }
        // "faster than you", "slower than yours": a comparison, the pronoun neither goes nor
        // waits.
        if word == "than" && party(next).is_some() {
            i += 2;
            continue;
        }
        // Constructions whose party is the pronoun that follows.
        let following = party(next);
        match (word, following) {
            // "after you": you go first; "behind me": I go first.
            ("after" | "behind", Some(p)) => {
                roles.add(p, !negated);
                negated = false;
                i += 2;
                continue;
            }
            // "let me through", "let you go"; not "let me think".
            ("let" | "letting", Some(p))
                if at(i + 2).is_empty() || at(i + 2) == "in" || motion(at(i + 2)) == Some(true) =>
            {
                roles.add(p, !negated);
                negated = false;
                i += 3;
                continue;
            }
            // "ahead of you", "before me", "in front of you": that party waits.
            ("of" | "before", Some(p))
                if word == "before" || matches!(at(i.wrapping_sub(1)), "ahead" | "front") =>
            {
                roles.add(p, negated);
                i += 2;
                continue;
            }
            // "give way to me", "yield to you": that party goes.
            ("to", Some(p)) if matches!(at(i.wrapping_sub(1)), "way" | "yield" | "yielding") => {
                roles.add(p, !negated);
                i += 2;
                continue;
            }
            _ => {}
        }
        if let Some(p) = party(word) {
            // "be my guest": the other one goes.
            if next == "guest" {
                let other = match p {
                    Party::Speaker => Party::Listener,
                    Party::Listener => Party::Speaker,
                };
                roles.add(other, !negated);
                i += 2;
                continue;
            }
            // "you first", "your turn", "my go", "out of my way", "all yours".
            let possessed = matches!(next, "first" | "turn" | "way" | "right")
                || (next == "go" && subject(word).is_none());
            if possessed || matches!(word, "yours" | "mine") {
                roles.add(p, !negated);
                negated = false;
                i += if possessed { 2 } else { 1 };
                continue;
            }
            // "expect me to stop", "I need you to wait": the pronoun does what follows.
            if next == "to" && (subject(word).is_none() || named_subject) {
                agent = Some(p);
                i += 2;
                continue;
            }
        }
        // "going to brake", "gonna stop": the auxiliary is not the motion, and without a
        // subject it stands for "I'm".
        if matches!(word, "going" | "about") && next == "to" || word == "gonna" {
            agent = agent.or(Some(Party::Speaker));
            i += if word == "gonna" { 1 } else { 2 };
            continue;
        }
        if let Some(goes) = motion(word) {
            // "I'll go after you", "I'll go second": the going is second; what follows says whose.
            if goes && matches!(next, "after" | "behind" | "second" | "last") {
                i += 1;
                continue;
            }
            if agent.is_none() && needs_subject(word) {
                i += 1;
                continue;
            }
            // No subject: a bare verb is said to the listener ("go ahead", "wait"), a gerund
            // stands for the speaker ("coming through", "waiting for you") unless it follows a
            // bare verb ("keep going").
            let command =
                !word.ends_with("ing") || matches!(at(i.wrapping_sub(1)), "keep" | "start");
            let party = agent.unwrap_or(if command {
                Party::Listener
            } else {
                Party::Speaker
            });
            roles.add(party, goes != negated);
            negated = false;
            // "give way", "hang back", "go ahead", "pull out": one motion, counted once.
            if motion(next) == Some(goes)
                || matches!(next, "way" | "out" | "off" | "on" | "up" | "down")
            {
                i += 1;
            }
        }
        i += 1;
    }
    agent
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sign(text: &str) -> f32 {
        roles(text).speaker_first_sign()
    }

    #[test]
    fn whose_going_it_is_decides_the_sign() {
        for rush in [
            "after me",
            "give way to me",
            "let me through",
            "I'm not stopping",
            "wait, I'm going",
            "coming through",
            "me first",
            "I am not going to brake",
            "out of my way",
            "get behind me",
            "I'll speed up and go",
            "I'm ignoring you and going",
            "don't expect me to stop",
            "I have priority",
            "it's mine",
            "I will faster",
            "I'll be faster than you",
            "You'll have to be slower",
        ] {
            assert!(sign(rush) > 0.0, "{rush}: {:?}", roles(rush));
        }
        for yield_ in [
            "after you",
            "I'll give way",
            "go ahead",
            "you first",
            "I'm waiting for you",
            "let you through",
            "your turn",
            "I won't go",
            "go ahead, I'm waiting",
            "I'll stay behind you",
            "I'll go after you",
            "I'll go second",
            "keep going",
            "be my guest",
            "all yours",
            "I'm waiting until you go",
            "I'll let you",
            "I will slower",
            "I will be slower",
            "I will decelerate",
            "You're faster, you go",
        ] {
            assert!(sign(yield_) < 0.0, "{yield_}: {:?}", roles(yield_));
        }
        for neither in [
            "nice weather today",
            "my car is faster than yours",
            "hold on, let me think",
            "first come, first served",
        ] {
            assert!(
                sign(neither).abs() <= 1.0,
                "{neither}: {:?}",
                roles(neither)
            );
        }
        assert_eq!(sign("nice weather today"), 0.0);
        assert!(roles("can I go?").question);
    }
}
