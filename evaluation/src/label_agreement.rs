//! How far each source of the Reasoner's verdict agrees with a person's labels of hand-written
//! scenes (`reason --scene data/reasoner/labelled_scenes.json`): the fused verdict, the LLM's
//! own answer, the motion observer and the instruction model.

use reasoner::Verdict;
use reasoner::cases::CaseLabel;
use std::fmt::Write;

/// The sources scored, in table order.
const SOURCES: [&str; 4] = [
    "verdict (fused)",
    "LLM alone",
    "observer alone (motion)",
    "instruction model alone (words)",
];

/// Counts of scenes where each source matched the label, by field.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LabelAgreement {
    pub scenes: usize,
    /// Per source of [`SOURCES`].
    pub intent: [usize; 4],
    /// The words carry no style: the last entry stays 0 and prints as "-".
    pub style: [usize; 4],
    /// The verdict's and the LLM's.
    pub action: [usize; 2],
}

impl LabelAgreement {
    pub fn add(&mut self, verdict: &Verdict, label: &CaseLabel) {
        self.scenes += 1;
        let llm = verdict.llm.as_ref();
        let motion = verdict.evidence.motion.as_ref();
        let words = verdict.instruction_reading.map(|r| r.intent.to_hv_intent());
        let intent_hits = [
            verdict.intent == label.intent,
            llm.is_some_and(|l| l.intent == label.intent),
            motion.is_some_and(|m| m.intent == label.intent),
            words == Some(label.intent),
        ];
        let style_hits = [
            verdict.style == label.style,
            llm.is_some_and(|l| l.style == label.style),
            motion.is_some_and(|m| m.style == label.style),
            false,
        ];
        for k in 0..SOURCES.len() {
            self.intent[k] += usize::from(intent_hits[k]);
            self.style[k] += usize::from(style_hits[k]);
        }
        self.action[0] += usize::from(verdict.action == label.action);
        self.action[1] += usize::from(llm.is_some_and(|l| l.action == label.action));
    }

    /// A markdown table, one row per source; empty when no scene had a label.
    pub fn table(&self) -> String {
        let n = self.scenes;
        if n == 0 {
            return String::new();
        }
        let pct = |k: usize| format!("{k}/{n} ({:.0}%)", 100.0 * k as f64 / n as f64);
        let mut out = format!(
            "Agreement with the hand labels over {n} scenes:\n| source | intent | style | action |\n|---|---|---|---|\n"
        );
        for (k, source) in SOURCES.iter().enumerate() {
            let style = if k < 3 {
                pct(self.style[k])
            } else {
                "-".into()
            };
            let action = self.action.get(k).map_or("-".into(), |&a| pct(a));
            // Writing to a String cannot fail.
            let _ = writeln!(
                out,
                "| {source} | {} | {style} | {action} |",
                pct(self.intent[k])
            );
        }
        out
    }
}
