//! `eval --reasoner-styles`: the Reasoner asked beside the motion observer on the baseline runs
//! (the observer, the LLM alone and the fused verdict measured on the same encounters).
//!
//! At 1, 2 and 3 s after each human's interaction with the AV began, the Reasoner (deployment
//! mode, its LLM asked for intent, style and action but given almost no weight, so the verdict
//! is the default fusion) answers on the scene history and the words heard so far; the LLM's
//! own style and the verdict's are scored against the simulator's.

use crate::observer_eval::ObserverRun;
use ipc_schema::DrivingStyle;
use reasoner::Reasoner;
use serde::{Deserialize, Serialize};
use sim::World;

/// Seconds after the interaction began at which the Reasoner is asked.
pub const ASK_AT_S: [f64; 3] = [1.0, 2.0, 3.0];

/// The LLM's weight in these runs: above zero so that its answers are scored (at zero the
/// deployment path skips them), small enough that the fused verdict is the default one.
pub const SCORED_LLM_WEIGHT: f64 = 1e-6;

/// One answer: (checkpoint index, human id, verdict style, the LLM's own style).
pub type Answer = (usize, u32, DrivingStyle, Option<DrivingStyle>);

/// What one episode's Reasoner has heard and been asked.
pub struct Asker<'r> {
    reasoner: &'r mut Reasoner,
    ears: crate::Ears,
    /// Per human, the next checkpoint to ask at.
    next: Vec<(u32, usize)>,
    pub answers: Vec<Answer>,
}

impl<'r> Asker<'r> {
    pub fn new(reasoner: &'r mut Reasoner) -> Self {
        reasoner.reset();
        Self {
            reasoner,
            ears: crate::Ears::default(),
            next: Vec::new(),
            answers: Vec::new(),
        }
    }

    /// Call after the observers at every step.
    pub fn on_step(&mut self, world: &World, observers: &ObserverRun) {
        self.ears.listen(world);
        let scene = world.scene_frame(u64::from(world.step_count()));
        if self.reasoner.observe(&scene).is_err() {
            return;
        }
        for vehicle in world.vehicles().iter().skip(1).filter(|v| v.active) {
            let Some(start) = observers.interaction_started_at(vehicle.id) else {
                continue;
            };
            let elapsed = world.time_s() - start;
            let k = match self.next.iter().position(|(id, _)| *id == vehicle.id) {
                Some(k) => k,
                None => {
                    self.next.push((vehicle.id, 0));
                    self.next.len() - 1
                }
            };
            let checkpoint = self.next[k].1;
            if checkpoint >= ASK_AT_S.len() || elapsed + 1e-9 < ASK_AT_S[checkpoint] {
                continue;
            }
            let said = self.ears.latest(vehicle.id).map(str::to_string);
            if let Ok(verdict) = self.reasoner.reason(vehicle.id, said.as_deref(), None) {
                let llm = verdict.llm.as_ref().map(|l| l.style);
                // Checkpoints passed in one step (a late start) share the answer.
                while self.next[k].1 < ASK_AT_S.len() && elapsed + 1e-9 >= ASK_AT_S[self.next[k].1]
                {
                    self.answers
                        .push((self.next[k].1, vehicle.id, verdict.style, llm));
                    self.next[k].1 += 1;
                }
            } else {
                self.next[k].1 = ASK_AT_S.len();
            }
        }
    }
}

/// Style accuracy of the verdict and of the LLM's own answer at [`ASK_AT_S`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReasonerStyleScore {
    pub at_s: Vec<f64>,
    pub total: Vec<u64>,
    pub verdict_correct: Vec<u64>,
    pub llm_correct: Vec<u64>,
    /// Answers where the LLM gave a style (it does unless the model failed).
    pub llm_answered: Vec<u64>,
}

impl ReasonerStyleScore {
    pub fn new() -> Self {
        let n = ASK_AT_S.len();
        Self {
            at_s: ASK_AT_S.to_vec(),
            total: vec![0; n],
            verdict_correct: vec![0; n],
            llm_correct: vec![0; n],
            llm_answered: vec![0; n],
        }
    }

    /// Scores one episode's answers against its humans' true styles.
    pub fn add(&mut self, answers: &[Answer], hvs: &[(sim::world::VehicleSpec, DrivingStyle)]) {
        for (k, id, verdict, llm) in answers {
            let Some((_, truth)) = (*id as usize).checked_sub(1).and_then(|i| hvs.get(i)) else {
                continue;
            };
            if *k >= self.total.len() {
                continue;
            }
            self.total[*k] += 1;
            self.verdict_correct[*k] += u64::from(verdict == truth);
            if let Some(llm) = llm {
                self.llm_answered[*k] += 1;
                self.llm_correct[*k] += u64::from(llm == truth);
            }
        }
    }

    pub fn merge(&mut self, other: &ReasonerStyleScore) {
        for k in 0..self.total.len().min(other.total.len()) {
            self.total[k] += other.total[k];
            self.verdict_correct[k] += other.verdict_correct[k];
            self.llm_correct[k] += other.llm_correct[k];
            self.llm_answered[k] += other.llm_answered[k];
        }
    }
}

/// The scores of one scenario and baseline policy, as kept in a run file.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ReasonerStyleRow {
    pub scenario: ipc_schema::ScenarioKind,
    pub policy: String,
    pub model_tag: String,
    pub score: ReasonerStyleScore,
}

/// "xx.x% (n)" cells of one row: verdict then LLM, at each checkpoint.
pub fn cells(score: &ReasonerStyleScore) -> (Vec<String>, Vec<String>) {
    let cell = |correct: u64, total: u64| {
        if total == 0 {
            "-".to_string()
        } else {
            format!("{:.1}% ({total})", 100.0 * correct as f64 / total as f64)
        }
    };
    let verdict = (0..score.total.len())
        .map(|k| cell(score.verdict_correct[k], score.total[k]))
        .collect();
    let llm = (0..score.total.len())
        .map(|k| cell(score.llm_correct[k], score.llm_answered[k]))
        .collect();
    (verdict, llm)
}
