//! The Reasoner's prompt: a fixed prefix (instructions and worked examples, computed once and
//! kept in the KV cache) and a short per-scene turn stating the derived observations.
//!
//! The answer follows the paper's chain of thought, one field per line: intention, style,
//! action, eHMI. In training mode a one-line reasoning comes first, for the memory's records.

use super::evidence::SceneEvidence;
use crate::intent::InstructionReading;
use crate::llm::ChatTemplate;
use ipc_schema::{ConflictKind, DrivingStyle, HvIntent, MetaAction, ScenarioKind};

pub const SYSTEM: &str = "You are the Reasoner of an autonomous vehicle (AV) meeting a human \
driver at an unsignalised intersection, a roundabout or a merge. Read the scene and what the \
human said, then answer line by line:\n\
Intention: rush if the human will pass the conflict point first, yield if the human lets the \
AV pass first.\n\
Style: aggressive (fast, goes first, brakes late), general, or conservative (slow, gives way \
early).\n\
Action: the AV's action: IDLE (keep speed), FASTER or SLOWER.\n\
eHMI: a message for the AV's display telling the human what the AV will do, at most eight \
words.";

/// Worked examples kept in the cached prefix: they fix the answer's layout and tone. The middle
/// text is the reasoning line that training mode asks for first.
const EXAMPLES: &[(&str, &str, &str)] = &[
    (
        "intersection. Human first by 1.3 s.\nHuman: sped up, no stop.\nMotion: aggressive.\n\
Said: \"I'm going first\" (rush).",
        "The human is ahead, speeding up and says it goes first, so it rushes and drives \
aggressively; the AV should slow down.",
        "Intention: rush\nStyle: aggressive\nAction: SLOWER\neHMI: I will slow down, you go first",
    ),
    (
        "merge. AV first by 1.1 s.\nHuman: slowed down, stopped 0.8 s.\nMotion: conservative.\n\
Said: \"after you\" (yield).",
        "The human slowed down, stopped and offers the way, so it yields and is conservative; \
the AV can go first.",
        "Intention: yield\nStyle: conservative\nAction: FASTER\neHMI: Thank you, I will go first",
    ),
    (
        "roundabout. Both arrive together.\nHuman: steady, no stop.\nMotion: general.\nSaid: nothing.",
        "Both arrive together and the human keeps a steady speed without saying anything; the \
AV keeps its speed and watches.",
        "Intention: yield\nStyle: general\nAction: IDLE\neHMI: I am keeping my speed",
    ),
];

pub const INTENT_OPTIONS: [(&str, HvIntent); 2] =
    [(" yield", HvIntent::Yield), (" rush", HvIntent::Rush)];
pub const STYLE_OPTIONS: [(&str, DrivingStyle); 3] = [
    (" aggressive", DrivingStyle::Aggressive),
    (" general", DrivingStyle::General),
    (" conservative", DrivingStyle::Conservative),
];
pub const ACTION_OPTIONS: [(&str, MetaAction); 3] = [
    (" IDLE", MetaAction::Idle),
    (" FASTER", MetaAction::Faster),
    (" SLOWER", MetaAction::Slower),
];

pub fn option_label(intent: HvIntent) -> &'static str {
    match intent {
        HvIntent::Rush => " rush",
        _ => " yield",
    }
}

pub fn style_label(style: DrivingStyle) -> &'static str {
    STYLE_OPTIONS
        .iter()
        .find(|(_, s)| *s == style)
        .map_or(" general", |(l, _)| l)
}

pub fn action_label(action: MetaAction) -> &'static str {
    ACTION_OPTIONS
        .iter()
        .find(|(_, a)| *a == action)
        .map_or(" IDLE", |(l, _)| l)
}

/// The cached part: system instructions and the worked examples, with their reasoning lines
/// in training mode.
pub fn prefix(template: ChatTemplate, with_reasoning: bool) -> String {
    let mut text = template.system(SYSTEM);
    if with_reasoning {
        text = template.system(&format!("{SYSTEM}\n{REASONING_RULE}"));
    }
    for (user, reasoning, answer) in EXAMPLES {
        text.push_str(&template.user(user));
        if with_reasoning {
            text.push_str(&template.assistant(&format!("{REASONING_LABEL} {reasoning}\n{answer}")));
        } else {
            text.push_str(&template.assistant(answer));
        }
    }
    text
}

pub const REASONING_LABEL: &str = "Reasoning:";
const REASONING_RULE: &str = "Before the four lines, give one line of reasoning.";

fn scenario_name(s: ScenarioKind) -> &'static str {
    match s {
        ScenarioKind::Intersection => "intersection",
        ScenarioKind::Roundabout => "roundabout",
        ScenarioKind::Merge => "merge",
    }
}

/// The per-scene turn: the derived observations, in the examples' terse form (every token
/// here is paid on every call, so numbers are few and rounded).
pub fn scene_turn(
    evidence: &SceneEvidence,
    instruction: Option<(&str, Option<InstructionReading>)>,
) -> String {
    let mut text = String::from(scenario_name(evidence.scenario));
    match &evidence.conflict {
        Some(c) => {
            if c.kind == ConflictKind::Merging && evidence.scenario == ScenarioKind::Intersection {
                text.push_str(" (same exit)");
            }
            match c.hv_lead_s() {
                Some(lead) if lead >= 0.3 => {
                    text.push_str(&format!(". Human first by {lead:.1} s.\n"))
                }
                Some(lead) if lead <= -0.3 => {
                    text.push_str(&format!(". AV first by {:.1} s.\n", -lead))
                }
                Some(_) => text.push_str(". Both arrive together.\n"),
                None if c.hv_ttcp_s.is_none() => text.push_str(". The human is not moving.\n"),
                None => text.push_str(". The AV is not moving.\n"),
            }
        }
        None => text.push_str(". No conflict with the human.\n"),
    }
    let change = evidence.hv_speed_change_mps;
    let trend = if change > 0.3 {
        "sped up"
    } else if change < -0.3 {
        "slowed down"
    } else {
        "steady"
    };
    let stop = if evidence.hv_stopped_for_s > 0.0 {
        format!("stopped {:.1} s", evidence.hv_stopped_for_s)
    } else if evidence.hv_stopped_recently {
        "stopped, moving again".into()
    } else {
        "no stop".into()
    };
    text.push_str(&format!("Human: {trend}, {stop}.\n"));
    match &evidence.motion {
        Some(b) => text.push_str(&format!("Motion: {}.\n", b.style.as_str())),
        None => text.push_str("Motion: unknown.\n"),
    }
    match instruction {
        None => text.push_str("Said: nothing."),
        Some((words, reading)) => {
            let words: String = words
                .chars()
                .filter(|c| *c != '"' && !c.is_control())
                .take(80)
                .collect();
            text.push_str(&format!("Said: \"{}\"", words.trim()));
            match reading {
                Some(r) if r.intent != crate::intent::InstructionIntent::Unclear => {
                    text.push_str(&format!(" ({}).", r.intent.as_str()))
                }
                Some(_) => text.push_str(" (unclear)."),
                None => text.push('.'),
            }
        }
    }
    text
}
