//! How the verdict's style and intent are decided from the three sources of evidence: the
//! observer (the human's motion), the instruction model (its words) and the LLM's answer.
//!
//! Both are log-linear pools (a product of experts): the LLM's distribution enters with a
//! weight `llm_weight`, zero by default for small models (the 135M default answers style at
//! chance: docs/REASONER.md), so the observer and the words decide; a large model given weight 1 may
//! overrule the observer's style, and the Reasoner then asks it for a stated reason (no reason,
//! no overrule). See docs/REASONER.md.

use super::evidence::SceneEvidence;
use intent::InstructionReading;
use ipc_schema::{DrivingStyle, HvIntent, MetaAction};
use serde::{Deserialize, Serialize};
use world_model::kinematics::STOPPED_SPEED_MPS;

/// Where the verdict's style came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StyleSource {
    /// The observer's posterior decided (the LLM agreed or had no weight).
    Observer,
    /// The LLM overruled the observer, with a stated reason.
    Llm,
    /// No motion evidence yet: the previous verdict's style was kept.
    Previous,
    /// No evidence at all: general, the paper's default block.
    Default,
}

/// Where the verdict's intent came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IntentSource {
    Words,
    Motion,
    /// Words and motion pooled, agreeing or not.
    WordsAndMotion,
    /// The LLM's reading decided (only with a non-zero weight).
    Llm,
    /// Nothing informative: the intent is unknown.
    None,
}

/// Where the verdict's action came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionSource {
    Llm,
    /// The LLM's action contradicted a confident intent (FASTER into a rushing human) or there
    /// was no usable LLM answer: the rule's action.
    Rule,
}

/// Probabilities are kept off 0 and 1 so no single source is ever infinitely sure.
const CLAMP: f64 = 0.02;
/// Pooled rush probability within this of 0.5 is an unknown intent.
const UNKNOWN_BAND: f64 = 0.05;
/// A pooled intent at least this sure forbids the contradicting action.
pub const CONFIDENT_INTENT: f64 = 0.7;

fn logit(p: f64) -> f64 {
    let p = p.clamp(CLAMP, 1.0 - CLAMP);
    (p / (1.0 - p)).ln()
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Softmax of log-probabilities.
pub fn normalise(log_probs: &[f64]) -> Vec<f64> {
    let max = log_probs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = log_probs.iter().map(|l| (l - max).exp()).collect();
    let total: f64 = e.iter().sum();
    e.iter().map(|x| x / total).collect()
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FusedIntent {
    pub intent: HvIntent,
    /// Pooled probability that the human goes first.
    pub rush_probability: f64,
    pub source: IntentSource,
}

/// Pools the words, the motion and (weighted) the LLM into one intent.
pub fn fuse_intent(
    evidence: &SceneEvidence,
    words: Option<&InstructionReading>,
    llm_rush_probability: Option<f64>,
    llm_weight: f64,
) -> FusedIntent {
    let words_p = words.and_then(InstructionReading::rush_probability);
    // Motion speaks only while there is a conflict to resolve and once it has evidence.
    let motion_p = evidence
        .motion
        .filter(|_| evidence.conflict.is_some())
        .map(|b| b.rush_probability);
    let mut total = 0.0;
    if let Some(p) = words_p {
        total += logit(p);
    }
    if let Some(p) = motion_p {
        total += logit(p);
    }
    let without_llm = total;
    if let Some(p) = llm_rush_probability.filter(|_| llm_weight > 0.0) {
        total += llm_weight * logit(p);
    }
    let rush_probability = sigmoid(total);
    let intent = if (rush_probability - 0.5).abs() < UNKNOWN_BAND {
        HvIntent::Unknown
    } else if rush_probability > 0.5 {
        HvIntent::Rush
    } else {
        HvIntent::Yield
    };
    let decided_without_llm = (sigmoid(without_llm) - 0.5).abs() >= UNKNOWN_BAND
        && (sigmoid(without_llm) > 0.5) == (rush_probability > 0.5);
    let source = match (words_p.is_some(), motion_p.is_some()) {
        _ if intent == HvIntent::Unknown => IntentSource::None,
        _ if !decided_without_llm => IntentSource::Llm,
        (true, true) => IntentSource::WordsAndMotion,
        (true, false) => IntentSource::Words,
        (false, true) => IntentSource::Motion,
        (false, false) => IntentSource::Llm,
    };
    FusedIntent {
        intent,
        rush_probability,
        source,
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FusedStyle {
    pub style: DrivingStyle,
    /// Pooled distribution in [`DrivingStyle::ALL`] order.
    pub probabilities: [f64; 3],
    pub source: StyleSource,
}

fn argmax(p: &[f64; 3]) -> usize {
    // Ties go to general (index 1), the default block.
    (0..3).fold(1, |best, k| if p[k] > p[best] { k } else { best })
}

/// Pools the observer's posterior and (weighted) the LLM's distribution into one style.
/// `llm_overrule_allowed` is false when the LLM could not state a reason.
pub fn fuse_style(
    evidence: &SceneEvidence,
    llm_probabilities: Option<[f64; 3]>,
    llm_weight: f64,
    previous: Option<DrivingStyle>,
) -> FusedStyle {
    let motion = evidence.motion.map(|b| b.posterior);
    let llm = llm_probabilities.filter(|_| llm_weight > 0.0);
    let Some(observer) = motion else {
        return match (llm, previous) {
            (Some(p), _) => FusedStyle {
                style: DrivingStyle::ALL[argmax(&p)],
                probabilities: p,
                source: StyleSource::Llm,
            },
            (None, Some(style)) => FusedStyle {
                style,
                probabilities: [1.0 / 3.0; 3],
                source: StyleSource::Previous,
            },
            (None, None) => FusedStyle {
                style: DrivingStyle::General,
                probabilities: [1.0 / 3.0; 3],
                source: StyleSource::Default,
            },
        };
    };
    let log_pooled: Vec<f64> = (0..3)
        .map(|k| {
            observer[k].max(1e-9).ln()
                + llm.map_or(0.0, |p| llm_weight * p[k].clamp(CLAMP, 1.0).ln())
        })
        .collect();
    let pooled = normalise(&log_pooled);
    let probabilities = [pooled[0], pooled[1], pooled[2]];
    let k = argmax(&probabilities);
    let source = if k == argmax(&observer) {
        StyleSource::Observer
    } else {
        StyleSource::Llm
    };
    FusedStyle {
        style: DrivingStyle::ALL[k],
        probabilities,
        source,
    }
}

/// The action a rule takes from the intent alone: give way to a human who goes first, go
/// when it gives way, keep the speed when unknown.
pub fn rule_action(intent: HvIntent) -> MetaAction {
    match intent {
        HvIntent::Rush => MetaAction::Slower,
        HvIntent::Yield => MetaAction::Faster,
        HvIntent::Unknown => MetaAction::Idle,
    }
}

/// How long the human must have stood still, with the AV stopped too, before the AV takes
/// the way: a human that merely paused is not yet waiting for it.
pub const STANDOFF_DWELL_S: f64 = 1.0;

/// Whether the AV and the human both stand before their shared conflict point, the human
/// for at least [`STANDOFF_DWELL_S`]: a standoff, which the simulator's humans (as the
/// reference's) leave for the AV to resolve.
pub fn is_standoff(evidence: &SceneEvidence) -> bool {
    let Some(conflict) = &evidence.conflict else {
        return false;
    };
    evidence.av_speed_mps < STOPPED_SPEED_MPS
        && evidence.hv_speed_mps < STOPPED_SPEED_MPS
        && evidence.hv_stopped_for_s >= STANDOFF_DWELL_S
        && conflict.av_distance_m > 0.0
        && conflict.hv_distance_m > 0.0
}

/// The rule's action in the scene: [`rule_action`], except that a standoff is broken by
/// going (keeping a standstill, whatever the intent read, waits for a human who waits for the
/// AV; once the human moves the intent decides again).
pub fn scene_rule_action(intent: HvIntent, evidence: &SceneEvidence) -> MetaAction {
    if is_standoff(evidence) {
        MetaAction::Faster
    } else {
        rule_action(intent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evidence::ConflictView;
    use crate::observer::StyleBelief;
    use intent::InstructionIntent;
    use ipc_schema::{ConflictKind, ScenarioKind};

    fn evidence(motion: Option<(f64, [f64; 3])>) -> SceneEvidence {
        SceneEvidence {
            scenario: ScenarioKind::Intersection,
            scene_sequence: 7,
            hv_vehicle_id: 1,
            av_speed_mps: 7.0,
            hv_speed_mps: 7.0,
            conflict: Some(ConflictView {
                kind: ConflictKind::Crossing,
                av_distance_m: 20.0,
                hv_distance_m: 20.0,
                av_ttcp_s: Some(2.9),
                hv_ttcp_s: Some(2.9),
            }),
            history_s: 2.0,
            hv_speed_change_mps: 0.0,
            hv_stopped_recently: false,
            hv_stopped_for_s: 0.0,
            motion: motion.map(|(rush, posterior)| StyleBelief {
                posterior,
                style: DrivingStyle::General,
                confidence: 0.0,
                intent: HvIntent::Unknown,
                rush_probability: rush,
            }),
            motion_steps: u32::from(motion.is_some()),
        }
    }

    fn words(intent: InstructionIntent, p: f64) -> InstructionReading {
        let rest = (1.0 - p) / 2.0;
        let probabilities = match intent {
            InstructionIntent::Rush => [p, rest, rest],
            InstructionIntent::Yield => [rest, p, rest],
            InstructionIntent::Unclear => [rest, rest, p],
        };
        InstructionReading {
            intent,
            confidence: p,
            probabilities,
        }
    }

    #[test]
    fn words_and_motion_pool() {
        let said_yield = words(InstructionIntent::Yield, 0.9);
        let e = evidence(None);
        let f = fuse_intent(&e, Some(&said_yield), None, 0.0);
        assert_eq!((f.intent, f.source), (HvIntent::Yield, IntentSource::Words));
        // Strong motion evidence of rushing outweighs mild words.
        let mild = words(InstructionIntent::Yield, 0.65);
        let e = evidence(Some((0.97, [0.8, 0.1, 0.1])));
        let f = fuse_intent(&e, Some(&mild), None, 0.0);
        assert_eq!(
            (f.intent, f.source),
            (HvIntent::Rush, IntentSource::WordsAndMotion)
        );
        // Unclear words and no motion: unknown.
        let unclear = words(InstructionIntent::Unclear, 0.9);
        let f = fuse_intent(&evidence(None), Some(&unclear), None, 0.0);
        assert_eq!(
            (f.intent, f.source),
            (HvIntent::Unknown, IntentSource::None)
        );
    }

    #[test]
    fn the_llm_counts_only_with_weight() {
        let e = evidence(None);
        let f = fuse_intent(&e, None, Some(0.95), 0.0);
        assert_eq!(f.intent, HvIntent::Unknown);
        let f = fuse_intent(&e, None, Some(0.95), 1.0);
        assert_eq!((f.intent, f.source), (HvIntent::Rush, IntentSource::Llm));
        let e = evidence(Some((0.5, [0.2, 0.3, 0.5])));
        let s = fuse_style(&e, Some([0.9, 0.05, 0.05]), 0.0, None);
        assert_eq!(
            (s.style, s.source),
            (DrivingStyle::Conservative, StyleSource::Observer)
        );
        let s = fuse_style(&e, Some([0.9, 0.05, 0.05]), 1.0, None);
        assert_eq!(
            (s.style, s.source),
            (DrivingStyle::Aggressive, StyleSource::Llm)
        );
        // Without motion evidence the previous verdict's style stands, else general.
        let e = evidence(None);
        let s = fuse_style(&e, None, 0.0, Some(DrivingStyle::Aggressive));
        assert_eq!(
            (s.style, s.source),
            (DrivingStyle::Aggressive, StyleSource::Previous)
        );
        let s = fuse_style(&e, None, 0.0, None);
        assert_eq!(
            (s.style, s.source),
            (DrivingStyle::General, StyleSource::Default)
        );
    }

    #[test]
    fn rule_actions_give_way_to_rushing_humans() {
        assert_eq!(rule_action(HvIntent::Rush), MetaAction::Slower);
        assert_eq!(rule_action(HvIntent::Yield), MetaAction::Faster);
        assert_eq!(rule_action(HvIntent::Unknown), MetaAction::Idle);
    }

    #[test]
    fn a_standoff_is_broken_by_going_whatever_the_intent() {
        let mut e = evidence(None);
        e.av_speed_mps = 0.0;
        e.hv_speed_mps = 0.0;
        e.hv_stopped_for_s = STANDOFF_DWELL_S;
        for intent in [HvIntent::Rush, HvIntent::Yield, HvIntent::Unknown] {
            assert_eq!(
                scene_rule_action(intent, &e),
                MetaAction::Faster,
                "{intent:?}"
            );
        }
        // A human that only just stopped, a moving AV, or no conflict: the intent decides.
        let paused = SceneEvidence {
            hv_stopped_for_s: 0.5 * STANDOFF_DWELL_S,
            ..e.clone()
        };
        let moving = SceneEvidence {
            av_speed_mps: 1.0,
            ..e.clone()
        };
        let clear = SceneEvidence {
            conflict: None,
            ..e.clone()
        };
        for scene in [paused, moving, clear] {
            assert_eq!(
                scene_rule_action(HvIntent::Rush, &scene),
                MetaAction::Slower
            );
            assert_eq!(
                scene_rule_action(HvIntent::Unknown, &scene),
                MetaAction::Idle
            );
        }
    }
}
