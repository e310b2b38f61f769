//! One training episode: which episode it is (scenario, human count, population, the humans'
//! style, balanced in turn), the Reasoner driving it, and reflection on it when it went wrong.

use crate::actor_reasoner::{ActorReasoner, ReasonerLatency, Variant};
use crate::reasoner_driver::{DecisionCandidate, DecisionLog, DriverStats, ReasonerDriver};
use crate::reflection::{self, Lesson, ReflectionSettings};
use ipc_schema::{DrivingStyle, HumanPopulation, MetaAction, ScenarioKind};
use memory_index::{Memory, Reflection, ReplayOutcome};
use reasoner::Reasoner;
use sim::{
    AvCommand, EpisodeKind, EpisodeMetrics, EpisodeSpec, Policy, RunOptions, World, WorldConfig,
    episode_seed,
};

/// The kinds of episode a scenario is trained on, in the order its episodes take them: the
/// humans' style turns fastest, so every prefix of a run is balanced by style.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingCells {
    cells: Vec<(EpisodeKind, HumanPopulation)>,
}

impl TrainingCells {
    /// `scenario`'s share of the training mixture, restricted to `hv_counts` (every count
    /// the scenario supports when `None`) and `populations`.
    pub fn new(
        scenario: ScenarioKind,
        hv_counts: Option<&[usize]>,
        populations: &[HumanPopulation],
    ) -> Self {
        let mixture: Vec<(EpisodeKind, HumanPopulation)> = sim::training_mixture()
            .into_iter()
            .filter(|(kind, humans)| {
                kind.scenario == scenario
                    && hv_counts.is_none_or(|c| c.contains(&kind.hv_count))
                    && populations.contains(humans)
            })
            .collect();
        let mut cells = Vec::with_capacity(mixture.len() * DrivingStyle::ALL.len());
        for (kind, humans) in mixture {
            for style in DrivingStyle::ALL {
                cells.push((
                    EpisodeKind {
                        style: Some(*style),
                        ..kind
                    },
                    humans,
                ));
            }
        }
        // Style fastest: [A, G, C] of the first kind, then of the next.
        Self { cells }
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// The kind of episode `episode` of this scenario.
    pub fn of(&self, episode: u64) -> (EpisodeKind, HumanPopulation) {
        self.cells[(episode % self.cells.len() as u64) as usize]
    }
}

/// What one training episode produced.
#[derive(Clone, Debug)]
pub struct EpisodeTraining {
    pub kind: EpisodeKind,
    pub humans: HumanPopulation,
    pub metrics: EpisodeMetrics,
    /// Its decisions as candidate memories, the reflected ones with their best action.
    pub candidates: Vec<DecisionCandidate>,
    /// Every decision taken, in order.
    pub decisions: Vec<DecisionLog>,
    pub stats: DriverStats,
    /// Decisions replayed, and how many of them a replayed action beat.
    pub reflected: u32,
    pub corrected: u32,
    /// Episodes run for reflection.
    pub replays: u32,
    /// Decisions dropped because every action replayed in their place collided.
    pub dropped: u32,
}

impl EpisodeTraining {
    /// Removes the candidates at `indexes` (decisions keep pointing at the ones left).
    fn drop_candidates(&mut self, indexes: &[usize]) {
        if indexes.is_empty() {
            return;
        }
        let mut new_index = Vec::with_capacity(self.candidates.len());
        let mut kept = 0;
        for i in 0..self.candidates.len() {
            new_index.push((!indexes.contains(&i)).then(|| {
                kept += 1;
                kept - 1
            }));
        }
        let mut i = 0;
        self.candidates.retain(|_| {
            i += 1;
            new_index[i - 1].is_some()
        });
        for d in &mut self.decisions {
            d.candidate = d
                .candidate
                .and_then(|c| new_index.get(c).copied().flatten());
        }
        self.dropped += indexes.len() as u32;
    }
}

/// Everything an episode needs besides the Reasoner.
pub struct EpisodePlan<'a> {
    pub scenario: ScenarioKind,
    pub episode: u64,
    pub run_seed: u64,
    pub cells: &'a TrainingCells,
    pub world: &'a WorldConfig,
    pub reason_every_steps: u32,
    pub reflection: ReflectionSettings,
    /// Decisions whose action is imposed instead of the Reasoner's (a constructed mistake to
    /// study what reflection makes of it; empty in training).
    pub imposed: Vec<(usize, MetaAction)>,
    /// The kinematic envelope around the Reasoner's actions (`None`: its actions as they are).
    pub envelope: Option<actor::GuardConfig>,
}

/// Who drives a training episode.
pub enum Driving<'m, 'r> {
    /// The Reasoner, whose decisions are the memories.
    Reasoner,
    /// The Actor from this memory (with a Reasoner of its own for its verdicts), while the
    /// Reasoner labels every state the Actor reaches with the decision it would take there: the
    /// memory learns the situations its own Actor gets into (DAgger, Ross et al. 2011).
    Actor {
        memory: &'m Memory,
        reasoner: &'r mut Reasoner,
    },
}

/// The Actor drives, the Reasoner labels; an imposed decision of the Reasoner's is driven for
/// its hold (what reflection replays).
struct Labelled<'d, 'a, 'b> {
    teacher: &'d mut ReasonerDriver<'a>,
    actor: ActorReasoner<'b>,
}

impl Policy for Labelled<'_, '_, '_> {
    fn name(&self) -> &'static str {
        "actor-labelled"
    }

    fn reset(&mut self, world: &World) {
        self.teacher.reset(world);
        self.actor.reset(world);
    }

    fn act(&mut self, world: &World) -> AvCommand {
        let taught = self.teacher.act(world);
        let driven = self.actor.act(world);
        if self.teacher.holds_imposed_action() {
            taught
        } else {
            driven
        }
    }
}

/// How late the Actor's verdicts land while it drives in training (fixed, so that training
/// reproduces exactly).
pub const TRAINING_VERDICT_LATENCY_S: f64 = 0.3;

impl EpisodePlan<'_> {
    fn run(
        &self,
        spec: &EpisodeSpec,
        driver: &mut ReasonerDriver<'_>,
        driving: &mut Driving<'_, '_>,
    ) -> Result<EpisodeMetrics, sim::world::SimError> {
        let hv_count = spec.hvs.len();
        let options = RunOptions::plain(self.world);
        let run = match driving {
            Driving::Reasoner => sim::run_episode(spec, self.episode, hv_count, driver, options)?,
            Driving::Actor { memory, reasoner } => {
                let mut policy = Labelled {
                    teacher: driver,
                    actor: ActorReasoner::new(
                        memory,
                        reasoner,
                        Variant::Full,
                        ReasonerLatency::FixedS(TRAINING_VERDICT_LATENCY_S),
                    ),
                };
                sim::run_episode(spec, self.episode, hv_count, &mut policy, options)?
            }
        };
        Ok(run.record.metrics)
    }

    /// Drives the episode, then reflects on it if it went wrong.
    pub fn train(
        &self,
        reasoner: &mut Reasoner,
        mut driving: Driving<'_, '_>,
    ) -> Result<EpisodeTraining, crate::train::TrainError> {
        let (kind, humans) = self.cells.of(self.episode);
        let seed = episode_seed(self.run_seed, self.episode);
        let spec = EpisodeSpec::draw(kind, seed).map_err(sim::EpisodeError::from)?;
        // The observers that know this episode's population (kept by the resets of replays).
        let observer = reasoner::ObserverConfig::for_humans(humans);
        reasoner.reset_with(observer.clone());
        if let Driving::Actor { reasoner, .. } = &mut driving {
            reasoner.reset_with(observer);
        }
        let mut driver = ReasonerDriver::recording(reasoner, self.reason_every_steps, seed);
        for (decision, action) in &self.imposed {
            driver = driver.replacing(*decision, *action);
        }
        if let Some(config) = self.envelope {
            driver = driver.with_envelope(config);
        }
        let metrics = self.run(&spec, &mut driver, &mut driving)?;
        let mut out = EpisodeTraining {
            kind,
            humans,
            metrics,
            candidates: std::mem::take(&mut driver.candidates),
            decisions: std::mem::take(&mut driver.decisions),
            stats: driver.stats.clone(),
            reflected: 0,
            corrected: 0,
            replays: 0,
            dropped: 0,
        };
        let progress_m = driver.av_progress_m;
        drop(driver);
        if self.reflection.enabled && reflection::went_wrong(&out.metrics) {
            self.reflect(reasoner, &mut driving, &spec, &mut out, progress_m)?;
        }
        Ok(out)
    }

    /// Replays each decision that led to what went wrong under the other actions (under every
    /// action when the Actor drove: what happened was the Actor's doing, not the label's) and
    /// keeps the best in its record.
    fn reflect(
        &self,
        reasoner: &mut Reasoner,
        driving: &mut Driving<'_, '_>,
        spec: &EpisodeSpec,
        out: &mut EpisodeTraining,
        progress_m: f64,
    ) -> Result<(), crate::train::TrainError> {
        let actor_drove = matches!(driving, Driving::Actor { .. });
        let revisit = reflection::decisions_to_revisit(
            &out.decisions,
            &out.metrics,
            self.reflection.max_decisions,
        );
        let mut unsalvageable = Vec::new();
        for index in revisit {
            let original = out.decisions[index].action;
            let mut outcomes = Vec::new();
            if actor_drove {
                outcomes.push(self.replay(reasoner, driving, spec, index, original)?);
                out.replays += 1;
            } else {
                outcomes.push(reflection::outcome_of(original, &out.metrics, progress_m));
            }
            for action in reflection::alternatives(original) {
                outcomes.push(self.replay(reasoner, driving, spec, index, action)?);
                out.replays += 1;
            }
            let Some(lesson) = reflection::lesson_of(&outcomes) else {
                continue;
            };
            let Some(c) = out.decisions[index].candidate else {
                continue;
            };
            out.reflected += 1;
            match lesson {
                Lesson::Best(best) => {
                    let best = *best;
                    out.corrected += u32::from(best.action != original);
                    if let Some(candidate) = out.candidates.get_mut(c) {
                        candidate.record.action = best.action;
                        candidate.record.provenance.reflection =
                            Some(Reflection { original, outcomes });
                    }
                }
                Lesson::NoDifference => {}
                Lesson::NoSafeAction => unsalvageable.push(c),
            }
        }
        out.drop_candidates(&unsalvageable);
        Ok(())
    }

    /// The outcome of the episode with `action` imposed at decision `decision`.
    pub fn replay(
        &self,
        reasoner: &mut Reasoner,
        driving: &mut Driving<'_, '_>,
        spec: &EpisodeSpec,
        decision: usize,
        action: MetaAction,
    ) -> Result<ReplayOutcome, crate::train::TrainError> {
        let mut driver = ReasonerDriver::replaying(reasoner, self.reason_every_steps);
        for (imposed, imposed_action) in &self.imposed {
            driver = driver.replacing(*imposed, *imposed_action);
        }
        if let Some(config) = self.envelope {
            driver = driver.with_envelope(config);
        }
        let mut driver = driver.replacing(decision, action);
        let metrics = self.run(spec, &mut driver, driving)?;
        Ok(reflection::outcome_of(
            action,
            &metrics,
            driver.av_progress_m,
        ))
    }
}
