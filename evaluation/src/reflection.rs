//! Reflection by counterfactual replay: after a training episode that went wrong (a collision,
//! a dangerous interaction, a deadlock or a timeout), the decisions that led there are
//! revisited. The episode is run again from its start with one of those decisions replaced by
//! each other action (the simulator and the Reasoner are deterministic, so every step before
//! it is reproduced exactly, and the Reasoner decides on its own after it); the record keeps
//! the action of the best outcome, safety first and then time, with every outcome beside it.
//!
//! Which decisions led there: those against the human involved (the one collided with, or
//! each human of a dangerous interaction), before the collision; for a deadlock or a timeout
//! those against any human. The last [`ReflectionSettings::max_decisions`] of them, each
//! replaced on its own against the episode as it was.

use crate::reasoner_driver::DecisionLog;
use ipc_schema::MetaAction;
use memory_index::ReplayOutcome;
use serde::{Deserialize, Serialize};
use sim::EpisodeMetrics;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReflectionSettings {
    pub enabled: bool,
    /// Decisions revisited per episode that went wrong, the latest first.
    pub max_decisions: usize,
}

impl Default for ReflectionSettings {
    fn default() -> Self {
        Self {
            enabled: true,
            max_decisions: 6,
        }
    }
}

/// The outcome of an episode whose revisited decision took `action`, the AV having driven
/// `progress_m` along its route.
pub fn outcome_of(action: MetaAction, metrics: &EpisodeMetrics, progress_m: f64) -> ReplayOutcome {
    ReplayOutcome {
        action,
        collision: metrics.collision.is_some(),
        dangerous_interactions: metrics.interactions.iter().filter(|i| i.dangerous).count() as u32,
        stalled: metrics.deadlock || metrics.timeout,
        exit_time_s: metrics.time_to_exit_s,
        progress_m,
    }
}

/// Whether an episode went wrong enough to reflect on.
pub fn went_wrong(metrics: &EpisodeMetrics) -> bool {
    !metrics.success || metrics.interactions.iter().any(|i| i.dangerous)
}

/// The decisions (indexes into `decisions`) to revisit, the latest first; only decisions that
/// made a candidate memory count.
pub fn decisions_to_revisit(
    decisions: &[DecisionLog],
    metrics: &EpisodeMetrics,
    max_decisions: usize,
) -> Vec<usize> {
    let involved: Option<(Vec<u32>, f64)> = match &metrics.collision {
        Some(c) => Some((vec![c.first_id, c.second_id], c.time_s)),
        None => {
            let dangerous: Vec<u32> = metrics
                .interactions
                .iter()
                .filter(|i| i.dangerous)
                .map(|i| i.hv_id)
                .collect();
            (!dangerous.is_empty()).then_some((dangerous, f64::INFINITY))
        }
    };
    decisions
        .iter()
        .enumerate()
        .rev()
        .filter(|(_, d)| d.candidate.is_some())
        .filter(|(_, d)| match (&involved, d.opponent_id) {
            (Some((ids, before_s)), Some(id)) => ids.contains(&id) && d.time_s <= *before_s,
            (Some(_), None) => false,
            (None, _) => true,
        })
        .take(max_decisions)
        .map(|(i, _)| i)
        .collect()
}

/// The best of the outcomes, the first (the original action's) kept on a tie.
pub fn best_outcome(outcomes: &[ReplayOutcome]) -> Option<&ReplayOutcome> {
    let mut best = outcomes.first()?;
    for o in &outcomes[1..] {
        if o.is_better_than(best) {
            best = o;
        }
    }
    Some(best)
}

/// What a decision's replays teach.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lesson<'o> {
    /// The best outcome (the original's on a tie), better than at least one other.
    Best(&'o ReplayOutcome),
    /// Every action ended alike (equally safe, the same exit or none), or equally dangerous
    /// whatever the exit: the decision did not decide the episode, so its record stays an
    /// ordinary one, outranking nothing.
    NoDifference,
    /// Every action collided: the mistake came earlier and nothing taken here is worth
    /// remembering (kept, a FASTER into the collision would be a reflected record).
    NoSafeAction,
}

/// The lesson of `outcomes` (the original action's first); `None` when there are none.
pub fn lesson_of(outcomes: &[ReplayOutcome]) -> Option<Lesson<'_>> {
    let best = best_outcome(outcomes)?;
    if best.collision {
        return Some(Lesson::NoSafeAction);
    }
    if outcomes.iter().all(|o| !best.is_better_than(o)) {
        return Some(Lesson::NoDifference);
    }
    // Equally dangerous whatever was done here: the danger came earlier, and the quickest exit
    // out of it is no lesson for the situation (stored, "FASTER with a rushing human 5 m
    // from the conflict" outranked the records that yielded there).
    let equally_safe = outcomes.iter().all(|o| {
        o.collision == best.collision && o.dangerous_interactions == best.dangerous_interactions
    });
    if equally_safe && best.dangerous_interactions > 0 {
        return Some(Lesson::NoDifference);
    }
    Some(Lesson::Best(best))
}

/// The actions to replay in place of `original`.
pub fn alternatives(original: MetaAction) -> impl Iterator<Item = MetaAction> {
    MetaAction::ALL
        .iter()
        .copied()
        .filter(move |a| *a != original)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(
        action: MetaAction,
        collision: bool,
        dangerous: u32,
        exit: Option<f64>,
    ) -> ReplayOutcome {
        ReplayOutcome {
            action,
            collision,
            dangerous_interactions: dangerous,
            stalled: exit.is_none(),
            exit_time_s: exit,
            progress_m: 100.0,
        }
    }

    #[test]
    fn safety_comes_before_time_and_a_tie_keeps_the_original() {
        let original = outcome(MetaAction::Faster, true, 0, Some(6.0));
        let slower = outcome(MetaAction::Slower, false, 1, Some(9.0));
        let idle = outcome(MetaAction::Idle, false, 0, None);
        assert_eq!(
            best_outcome(&[original, slower, idle]).map(|o| o.action),
            Some(MetaAction::Idle),
            "no collision and no dangerous interaction beat a faster exit"
        );
        let same = outcome(MetaAction::Slower, false, 0, Some(8.0));
        let tie = outcome(MetaAction::Idle, false, 0, Some(8.0));
        assert_eq!(
            best_outcome(&[same, tie]).map(|o| o.action),
            Some(MetaAction::Slower)
        );
        let quicker = outcome(MetaAction::Faster, false, 0, Some(7.5));
        assert_eq!(
            best_outcome(&[same, tie, quicker]).map(|o| o.action),
            Some(MetaAction::Faster)
        );
        // Two stalls: getting farther before stalling is no better, the original stays.
        let short = outcome(MetaAction::Slower, false, 0, None);
        let farther = ReplayOutcome {
            progress_m: 130.0,
            ..outcome(MetaAction::Faster, false, 0, None)
        };
        assert_eq!(
            best_outcome(&[short, farther]).map(|o| o.action),
            Some(MetaAction::Slower)
        );
    }

    #[test]
    fn a_decision_that_changed_nothing_or_could_not_avoid_a_collision_teaches_nothing() {
        let stalled = |a, progress_m| ReplayOutcome {
            progress_m,
            ..outcome(a, false, 0, None)
        };
        let all_stalled = [
            stalled(MetaAction::Slower, 90.0),
            stalled(MetaAction::Idle, 110.0),
            stalled(MetaAction::Faster, 130.0),
        ];
        assert_eq!(lesson_of(&all_stalled), Some(Lesson::NoDifference));
        let all_collided = [
            outcome(MetaAction::Faster, true, 1, None),
            outcome(MetaAction::Idle, true, 2, None),
            outcome(MetaAction::Slower, true, 0, None),
        ];
        assert_eq!(lesson_of(&all_collided), Some(Lesson::NoSafeAction));
        // Equally dangerous whatever was done: the quicker exit teaches nothing.
        let all_dangerous = [
            outcome(MetaAction::Slower, false, 1, Some(16.4)),
            outcome(MetaAction::Idle, false, 1, Some(16.4)),
            outcome(MetaAction::Faster, false, 1, Some(15.9)),
        ];
        assert_eq!(lesson_of(&all_dangerous), Some(Lesson::NoDifference));
        // ... but when one action is safer, it is the lesson.
        let one_safer = [
            outcome(MetaAction::Slower, false, 0, Some(16.4)),
            outcome(MetaAction::Faster, false, 1, Some(15.9)),
        ];
        assert!(
            matches!(lesson_of(&one_safer), Some(Lesson::Best(o)) if o.action == MetaAction::Slower)
        );
        let saved = [
            outcome(MetaAction::Faster, true, 1, None),
            outcome(MetaAction::Slower, false, 0, Some(9.0)),
            outcome(MetaAction::Idle, false, 0, None),
        ];
        assert_eq!(
            lesson_of(&saved).and_then(|l| match l {
                Lesson::Best(o) => Some(o.action),
                _ => None,
            }),
            Some(MetaAction::Slower)
        );
        // The original kept because it is better than an alternative: still a lesson.
        let kept = [
            outcome(MetaAction::Slower, false, 0, Some(9.0)),
            outcome(MetaAction::Faster, true, 1, None),
        ];
        assert!(
            matches!(lesson_of(&kept), Some(Lesson::Best(o)) if o.action == MetaAction::Slower)
        );
        assert_eq!(lesson_of(&[]), None);
    }

    fn log(time_s: f64, opponent: Option<u32>, candidate: bool) -> DecisionLog {
        DecisionLog {
            step: (time_s * 10.0) as u32,
            time_s,
            action: MetaAction::Idle,
            opponent_id: opponent,
            candidate: candidate.then_some(0),
        }
    }

    #[test]
    fn a_collision_revisits_the_decisions_against_that_human_before_it() {
        let decisions = [
            log(0.0, Some(2), true),
            log(0.5, Some(1), true),
            log(1.0, Some(1), false),
            log(1.5, Some(1), true),
            log(2.0, None, false),
            log(2.5, Some(1), true),
        ];
        let metrics = EpisodeMetrics {
            outcome: sim::metrics::Outcome::Collision,
            success: false,
            collision: Some(sim::world::CollisionEvent {
                time_s: 2.2,
                first_id: 0,
                second_id: 1,
            }),
            hv_hv_collisions: 0,
            deadlock: false,
            timeout: false,
            time_to_exit_s: None,
            av_speed_avg_mps: 5.0,
            av_speed_max_mps: 8.0,
            av_speed_min_mps: 1.0,
            min_ttc_s: Some(0.0),
            interactions: Vec::new(),
            steps: 22,
        };
        assert_eq!(decisions_to_revisit(&decisions, &metrics, 6), vec![3, 1]);
        assert_eq!(decisions_to_revisit(&decisions, &metrics, 1), vec![3]);
        let stalled = EpisodeMetrics {
            outcome: sim::metrics::Outcome::Timeout,
            collision: None,
            timeout: true,
            ..metrics
        };
        assert_eq!(decisions_to_revisit(&decisions, &stalled, 3), vec![5, 3, 1]);
        assert!(went_wrong(&stalled));
    }
}
