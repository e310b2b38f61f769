//! `eval`'s engine: the baselines (observed by the style observer, with its ceiling, and
//! optionally by the Reasoner) and the Actor-Reasoner variants over the same seeded episodes,
//! their summaries, and what goes into a run file.
//!
//! Episode `i` of seed `S` is the same episode for every policy. Baseline episodes run in
//! parallel across cores; the Actor-Reasoner's one after another (the Reasoner is one model
//! on this machine's cores).

use crate::Variant;
use crate::agent_runs::{AgentOptions, AgentReport, AgentSetup};
use crate::error::{EvalError, Result};
use crate::observer_eval::{ObserverScore, run_observed_episode_with};
use crate::reasoner_styles::{Asker, ReasonerStyleRow, ReasonerStyleScore};
use crate::run_file::{MemoryInfo, ObserverRow};
use crate::trajectory_recording::TrajectoryRecording;
use ipc_schema::{DrivingStyle, ScenarioKind};
use rayon::prelude::*;
use reasoner::ObserverConfig;
use reasoner::calibration::TrajectoryStep;
use sim::{BaselineKind, EpisodeKind, EpisodeRecord, Summary, WorldConfig};

/// Times after the interaction began at which the style observer is scored: 1, 2 and 3 s,
/// and 20 s (an episode's length: "by the end", for the ceiling).
pub const OBSERVER_AT_S: [f64; 4] = [1.0, 2.0, 3.0, 20.0];

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct EvalPlan {
    pub scenarios: Vec<ScenarioKind>,
    pub hv_count: usize,
    pub baselines: Vec<BaselineKind>,
    pub variants: Vec<Variant>,
    pub episodes: u64,
    pub seed: u64,
    /// The world the baselines and the variants drive in (humans, phrasings).
    pub world: WorldConfig,
    pub agent: AgentOptions,
    /// Keep every human's per-step state and acceleration (the input of calibration).
    pub record_trajectories: bool,
    /// Also ask the Reasoner at 1, 2 and 3 s into each baseline encounter.
    pub reasoner_styles: bool,
    /// Style observers (and the ceiling beside them) ride along this many of each baseline's
    /// episodes, the first ones; the rest run alone (with a mixed population the ceiling and
    /// the sampling observer cost about 70 ms an episode, the episode itself well under 1 ms).
    pub observed_episodes: u64,
}

/// Where an evaluation's output goes while it runs.
pub trait EvalSink {
    /// A group of episodes (one scenario under one policy) begins.
    fn group(&mut self, scenario: ScenarioKind, policy: &str);
    /// The episodes of a finished group, in episode order.
    fn records(&mut self, records: &[EpisodeRecord]) -> Result<()>;
    /// Trajectory steps of a finished group (only with `record_trajectories`).
    fn trajectory(&mut self, steps: &[TrajectoryStep]) -> Result<()>;
}

/// What an evaluation measured.
#[derive(Clone, Debug, Default)]
pub struct EvalOutcome {
    pub records: Vec<EpisodeRecord>,
    /// One per (scenario, policy) in the order they ran.
    pub summaries: Vec<Summary>,
    pub observer: Vec<ObserverRow>,
    pub reasoner_styles: Vec<ReasonerStyleRow>,
    pub agent: Vec<AgentReport>,
    /// The Actor-Reasoner's model and memory, when a variant ran.
    pub agent_model_tag: Option<String>,
    pub agent_memory: Option<MemoryInfo>,
}

impl EvalPlan {
    /// Refuses a plan that cannot run, before any episode does.
    pub fn check(&self) -> Result<()> {
        if self.hv_count == 0 || self.hv_count > sim::episode::MAX_HUMANS {
            return Err(EvalError::invalid(format!(
                "--hvs {}: 1 to {} human drivers",
                self.hv_count,
                sim::episode::MAX_HUMANS
            )));
        }
        Ok(())
    }

    /// Episodes the plan runs in all.
    pub fn total_episodes(&self) -> u64 {
        (self.baselines.len() + self.variants.len()) as u64
            * self.scenarios.len() as u64
            * self.episodes
    }

    fn kind(&self, scenario: ScenarioKind) -> EpisodeKind {
        EpisodeKind {
            scenario,
            hv_count: self.hv_count,
            style: None,
        }
    }
}

/// A plan with what it needs loaded: the Actor-Reasoner's memory and Reasoners, the model tag
/// of the Reasoner the baselines are asked beside. Loading comes first so that a missing
/// memory or model fails before any output is written or episode run.
pub struct Prepared<'p> {
    plan: &'p EvalPlan,
    agent: Option<AgentSetup>,
    styles_model_tag: String,
}

impl<'p> Prepared<'p> {
    pub fn load(plan: &'p EvalPlan) -> Result<Self> {
        plan.check()?;
        let agent = if plan.variants.is_empty() {
            None
        } else {
            Some(AgentSetup::load(
                &plan.agent,
                &plan.variants,
                plan.hv_count,
            )?)
        };
        let styles_model_tag = if plan.reasoner_styles && !plan.baselines.is_empty() {
            styles_reasoner(&plan.agent)?.model_tag()
        } else {
            String::new()
        };
        Ok(Self {
            plan,
            agent,
            styles_model_tag,
        })
    }

    /// Runs the plan, handing each finished group to `sink` and calling `on_episode` after
    /// every episode (from any thread).
    pub fn run(
        self,
        sink: &mut dyn EvalSink,
        on_episode: &(dyn Fn() + Sync),
    ) -> Result<EvalOutcome> {
        let plan = self.plan;
        let mut outcome = EvalOutcome::default();
        for &scenario in &plan.scenarios {
            for &policy in &plan.baselines {
                sink.group(scenario, policy.as_str());
                let group = BaselineGroup {
                    plan,
                    scenario,
                    policy,
                    styles_model_tag: &self.styles_model_tag,
                };
                group.run(sink, on_episode, &mut outcome)?;
            }
        }
        if let Some(mut setup) = self.agent {
            outcome.agent_model_tag = setup.model_tag();
            let blocks = setup.memory_blocks();
            outcome.agent_memory = match plan.agent.memory.as_deref() {
                Some(path) => Some(memory_info(path, blocks)),
                None if !blocks.is_empty() => Some(shipped_memory_info(blocks)),
                None => None,
            };
            for &scenario in &plan.scenarios {
                for &variant in &plan.variants {
                    sink.group(scenario, variant.as_str());
                    let (records, report) = setup.run(
                        scenario,
                        variant,
                        plan.episodes,
                        plan.seed,
                        &plan.world,
                        on_episode,
                    )?;
                    sink.records(&records)?;
                    outcome.records.extend(records);
                    outcome.agent.push(report);
                }
            }
        }
        outcome.summaries = summaries(plan, &outcome.records);
        Ok(outcome)
    }
}

/// One summary per (scenario, policy) in the order they ran: every baseline group, then every
/// variant group, scenario by scenario.
fn summaries(plan: &EvalPlan, records: &[EpisodeRecord]) -> Vec<Summary> {
    let baseline_groups = plan
        .scenarios
        .iter()
        .flat_map(|s| plan.baselines.iter().map(move |p| (*s, p.as_str())));
    let variant_groups = plan
        .scenarios
        .iter()
        .flat_map(|s| plan.variants.iter().map(move |v| (*s, v.as_str())));
    baseline_groups
        .chain(variant_groups)
        .filter_map(|(scenario, name)| {
            let group: Vec<&EpisodeRecord> = records
                .iter()
                .filter(|r| r.scenario == scenario && r.policy == name)
                .collect();
            Summary::of(&group)
        })
        .collect()
}

/// One episode with style observers watching every human: scores per true style and
/// overall, and the Reasoner's beside them when it was asked.
type Observed = (
    EpisodeRecord,
    Vec<ObserverScore>,
    Vec<TrajectoryStep>,
    ReasonerStyleScore,
);

/// The episodes of one baseline in one scenario, observed; their records and scores added to
/// `outcome`.
struct BaselineGroup<'a> {
    plan: &'a EvalPlan,
    scenario: ScenarioKind,
    policy: BaselineKind,
    styles_model_tag: &'a str,
}

impl BaselineGroup<'_> {
    fn run(
        &self,
        sink: &mut dyn EvalSink,
        on_episode: &(dyn Fn() + Sync),
        outcome: &mut EvalOutcome,
    ) -> Result<()> {
        let (plan, scenario, policy) = (self.plan, self.scenario, self.policy);
        // The observed baseline runs also replay every step under each style, for the ceiling
        // printed beside the observer; the Actor-Reasoner runs have no use for it.
        let observed_world = WorldConfig {
            keep_counterfactuals: true,
            ..plan.world.clone()
        };
        let kind = plan.kind(scenario);
        let one = |episode: u64, reasoner: Option<&mut reasoner::Reasoner>| {
            let run = if episode < plan.observed_episodes || plan.record_trajectories {
                run_observed(plan, kind, policy, episode, &observed_world, reasoner)
            } else {
                run_alone(plan, kind, policy, episode)
            };
            on_episode();
            run
        };
        let observed: Vec<Observed> = if plan.reasoner_styles {
            observed_with_reasoners(plan, &one)?
        } else {
            (0..plan.episodes)
                .into_par_iter()
                .map(|episode| one(episode, None))
                .collect::<Result<_>>()?
        };
        let mut scores: Vec<ObserverScore> =
            (0..4).map(|_| ObserverScore::new(&OBSERVER_AT_S)).collect();
        let mut records = Vec::with_capacity(observed.len());
        let mut reasoner_score = ReasonerStyleScore::new();
        for (record, episode_scores, steps, episode_reasoner) in observed {
            reasoner_score.merge(&episode_reasoner);
            sink.trajectory(&steps)?;
            for (total, s) in scores.iter_mut().zip(&episode_scores) {
                total.merge(s);
            }
            records.push(record);
        }
        // Rows of nobody (no episode observed, or no human of that style) are left out.
        outcome.observer.extend(
            scores
                .into_iter()
                .enumerate()
                .filter(|(_, score)| score.style_total.iter().any(|n| *n > 0))
                .map(|(k, score)| ObserverRow {
                    scenario,
                    policy: policy.as_str().to_string(),
                    true_style: k.checked_sub(1).map(|i| DrivingStyle::ALL[i]),
                    score,
                }),
        );
        if plan.reasoner_styles {
            outcome.reasoner_styles.push(ReasonerStyleRow {
                scenario,
                policy: policy.as_str().to_string(),
                model_tag: self.styles_model_tag.to_string(),
                score: reasoner_score,
            });
        }
        sink.records(&records)?;
        outcome.records.extend(records);
        Ok(())
    }
}

/// The episodes with one Reasoner per worker, each taking every n-th episode, in episode
/// order.
fn observed_with_reasoners(
    plan: &EvalPlan,
    one: &(dyn Fn(u64, Option<&mut reasoner::Reasoner>) -> Result<Observed> + Sync),
) -> Result<Vec<Observed>> {
    let workers = (rayon::current_num_threads() as u64).clamp(1, plan.episodes);
    let mut numbered: Vec<(u64, Observed)> = (0..workers)
        .into_par_iter()
        .map(|worker| -> Result<Vec<(u64, Observed)>> {
            let mut reasoner = styles_reasoner(&plan.agent)?;
            (worker..plan.episodes)
                .step_by(workers as usize)
                .map(|episode| one(episode, Some(&mut reasoner)).map(|r| (episode, r)))
                .collect()
        })
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .flatten()
        .collect();
    numbered.sort_by_key(|(episode, _)| *episode);
    Ok(numbered.into_iter().map(|(_, o)| o).collect())
}

/// A baseline episode without observers: its record, nothing scored.
fn run_alone(
    plan: &EvalPlan,
    kind: EpisodeKind,
    policy: BaselineKind,
    episode: u64,
) -> Result<Observed> {
    let run =
        sim::run_baseline_episode(kind, policy, plan.seed, episode, &plan.world, false, false)?;
    let scores = (0..4).map(|_| ObserverScore::new(&OBSERVER_AT_S)).collect();
    Ok((run.record, scores, Vec::new(), ReasonerStyleScore::new()))
}

fn run_observed(
    plan: &EvalPlan,
    kind: EpisodeKind,
    policy: BaselineKind,
    episode: u64,
    world: &WorldConfig,
    reasoner: Option<&mut reasoner::Reasoner>,
) -> Result<Observed> {
    let mut asker = reasoner.map(Asker::new);
    let (mut tracker, run) = run_observed_episode_with(
        kind,
        policy,
        plan.seed,
        episode,
        world,
        &ObserverConfig::for_humans(world.humans),
        plan.record_trajectories,
        &mut |world, observers| {
            if let Some(asker) = asker.as_mut() {
                asker.on_step(world, observers);
            }
        },
    )?;
    let mut reasoner_score = ReasonerStyleScore::new();
    if let Some(asker) = &asker {
        reasoner_score.add(&asker.answers, &run.record.spec.hvs);
    }
    let steps = tracker
        .recorded
        .take()
        .map(TrajectoryRecording::into_steps)
        .unwrap_or_default();
    let scores = std::iter::once(None)
        .chain(DrivingStyle::ALL.iter().map(|s| Some(*s)))
        .map(|only| {
            let mut score = ObserverScore::new(&OBSERVER_AT_S);
            score.add_only(&tracker, &run.record, only);
            score
        })
        .collect();
    Ok((run.record, scores, steps, reasoner_score))
}

/// The Reasoner that `reasoner_styles` asks (one per worker thread): deployment mode, its
/// LLM's answers scored but given the weight the scoring calls for.
fn styles_reasoner(agent: &AgentOptions) -> Result<reasoner::Reasoner> {
    let mut reasoner = reasoner::loader::load_reasoner(&reasoner::loader::ReasonerSpec {
        model: agent.model.clone(),
        llm_weight: Some(crate::reasoner_styles::SCORED_LLM_WEIGHT),
        weights: agent.weights,
        humans: agent.humans,
        ..reasoner::loader::ReasonerSpec::deployment()
    })?;
    reasoner.reset();
    Ok(reasoner)
}

/// The shipped memory, named by its checksum and recipe (it has no trainer's progress file).
fn shipped_memory_info(blocks: Vec<(ScenarioKind, DrivingStyle, usize)>) -> MemoryInfo {
    use memory_index::shipped::{SHIPPED_RECIPE, SHIPPED_SHA256};
    MemoryInfo {
        trained: Some(serde_json::json!({
            "shipped": {"sha256": SHIPPED_SHA256, "recipe": SHIPPED_RECIPE}
        })),
        ..memory_info(&crate::shipped_memory::shipped_memory_path(), blocks)
    }
}

fn memory_info(
    path: &std::path::Path,
    blocks: Vec<(ScenarioKind, DrivingStyle, usize)>,
) -> MemoryInfo {
    let trained = std::fs::read_to_string(crate::train::progress_path(path))
        .ok()
        .and_then(|text| serde_json::from_str(&text).ok());
    MemoryInfo {
        path: path.display().to_string(),
        records: blocks.iter().map(|(_, _, n)| n).sum(),
        blocks,
        trained,
    }
}
