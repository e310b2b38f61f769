//! The Actor acts every step from the memory; the Reasoner runs beside it (the paper's
//! Algorithm 2). Simulated time stands still while the simulator computes, so the Reasoner's
//! parallelism is modelled: a verdict computed on the scene of step t becomes visible to the
//! Actor only at t + its latency (the measured wall-clock latency of that call, or a fixed one
//! for exact reproducibility), and the Reasoner starts its next verdict only then — it never
//! queues stale work. Until the first verdict the Actor uses the general block.

use crate::{Ears, experience_of};
use actor::{Actor, Belief, NO_CONFLICT_ACTION, initial_experience};
use ipc_schema::{DrivingStyle, HvIntent, MetaAction};
use memory_index::{Memory, RetrievalMode};
use reasoner::{Reasoner, Verdict};
use serde::{Deserialize, Serialize};
use sim::{AvCommand, Policy, World};
use std::time::Instant;

/// Which method drives (the paper's ablations and its LLM-in-the-loop comparison).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// Two-layer retrieval in the inferred style's block, humans speaking.
    Full,
    /// The humans say nothing (set by the caller's speech source); retrieval as in full.
    NoInstructions,
    /// One block for every style.
    NoPartition,
    /// Scenario and experience concatenated, one cosine search.
    NoTwoLayer,
    /// No memory: the Reasoner decides every action itself (training mode, as DiLu-style
    /// drivers do), and the AV holds the last action until the next verdict lands.
    ReasonerOnly,
}

impl Variant {
    pub const ALL: [Variant; 5] = [
        Variant::Full,
        Variant::NoInstructions,
        Variant::NoPartition,
        Variant::NoTwoLayer,
        Variant::ReasonerOnly,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Variant::Full => "actor-reasoner",
            Variant::NoInstructions => "ar-no-instructions",
            Variant::NoPartition => "ar-no-partition",
            Variant::NoTwoLayer => "ar-no-two-layer",
            Variant::ReasonerOnly => "reasoner-only",
        }
    }

    pub fn retrieval_mode(self) -> RetrievalMode {
        match self {
            Variant::NoPartition => RetrievalMode::NoPartition,
            Variant::NoTwoLayer => RetrievalMode::Concatenated,
            _ => RetrievalMode::TwoLayer,
        }
    }
}

/// How late a verdict lands in simulated time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ReasonerLatency {
    /// The wall-clock time the call took on this machine.
    Measured,
    /// A fixed latency, for runs that must reproduce exactly.
    FixedS(f64),
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ActorStats {
    pub steps: u64,
    pub retrievals: u64,
    pub fallbacks: u64,
    pub retrieval_ns: Vec<u64>,
    pub reasoner_calls: u64,
    pub reasoner_latency_s: Vec<f64>,
    /// Wall time of the calls that ran the language model (the others reused a verdict or
    /// read the scene without it).
    #[serde(default)]
    pub model_latency_s: Vec<f64>,
    pub embed_ns: Vec<u64>,
    /// (time since the episode began, verdict style, verdict intent) per landed verdict.
    pub verdicts: Vec<(f64, u32, DrivingStyle, HvIntent)>,
    /// Actions the kinematic guard changed: yield, defer braking, go.
    pub guard_overrides: [u64; 3],
    /// Episodes in which the guard changed at least one action.
    #[serde(default)]
    pub guard_override_episodes: u64,
    /// Every instruction heard, as the Reasoner understood it against what the simulated
    /// human meant: `[meant][read]`, each in rush, yield, unclear order.
    pub words_read: [[u64; 3]; 3],
}

impl ActorStats {
    /// Adds what another run (another worker's episodes, say) counted.
    pub fn merge(&mut self, other: ActorStats) {
        self.steps += other.steps;
        self.retrievals += other.retrievals;
        self.fallbacks += other.fallbacks;
        self.retrieval_ns.extend(other.retrieval_ns);
        self.reasoner_calls += other.reasoner_calls;
        self.reasoner_latency_s.extend(other.reasoner_latency_s);
        self.model_latency_s.extend(other.model_latency_s);
        self.embed_ns.extend(other.embed_ns);
        self.verdicts.extend(other.verdicts);
        self.guard_override_episodes += other.guard_override_episodes;
        for (mine, theirs) in self.guard_overrides.iter_mut().zip(other.guard_overrides) {
            *mine += theirs;
        }
        for (mine, theirs) in self
            .words_read
            .iter_mut()
            .flatten()
            .zip(other.words_read.iter().flatten())
        {
            *mine += theirs;
        }
    }
}

/// One step of an Actor-Reasoner episode as the Actor saw and decided it (`eval --trace`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActorStep {
    pub step: u32,
    pub time_s: f64,
    /// How far the AV has driven along its route, and its speed.
    pub av_s_m: f64,
    pub av_speed_mps: f64,
    /// The human decided against (`None`: no conflict ahead).
    pub opponent_id: Option<u32>,
    /// The belief retrieved with: the landed verdict's, or General / Unknown before one.
    pub style: Option<DrivingStyle>,
    pub intent: Option<HvIntent>,
    /// The experience text layer 2 compared (traced only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub experience: Option<String>,
    /// The query's scenario features and what layer 1 and 2 found.
    pub features: Option<[f32; memory_index::features::SCENARIO_DIM]>,
    pub record_id: Option<u64>,
    pub scenario_distance: Option<f32>,
    pub cosine: Option<f32>,
    pub candidates: Option<u32>,
    /// The action the memory gave, and the one taken (after the guard, if any).
    pub retrieved: Option<MetaAction>,
    pub action: MetaAction,
    pub guard: Option<actor::GuardOverride>,
}

pub struct ActorReasoner<'a> {
    reasoner: &'a mut Reasoner,
    variant: Variant,
    latency: ReasonerLatency,
    ears: Ears,
    /// The verdict the Actor uses (the latest landed).
    current: Option<Verdict>,
    /// A verdict computed but not yet landed: (sim time it lands, verdict).
    in_flight: Option<(f64, Verdict)>,
    actor: Actor<'a>,
    held_action: MetaAction,
    guard: Option<actor::GuardConfig>,
    pub stats: ActorStats,
    /// Every step of the current episode, when tracing (see [`ActorReasoner::with_trace`]).
    pub trace: Option<Vec<ActorStep>>,
}

impl<'a> ActorReasoner<'a> {
    /// Puts the kinematic guard (actor::guard) around the Actor's retrieved actions.
    pub fn with_guard(mut self, config: actor::GuardConfig) -> Self {
        self.guard = Some(config);
        self
    }

    /// Records every step of each episode in [`ActorReasoner::trace`] (cleared at reset).
    pub fn with_trace(mut self) -> Self {
        self.trace = Some(Vec::new());
        self
    }

    pub fn new(
        memory: &'a Memory,
        reasoner: &'a mut Reasoner,
        variant: Variant,
        latency: ReasonerLatency,
    ) -> Self {
        Self {
            reasoner,
            variant,
            latency,
            ears: Ears::default(),
            current: None,
            in_flight: None,
            actor: Actor::new(memory, variant.retrieval_mode()),
            held_action: MetaAction::Idle,
            guard: None,
            stats: ActorStats::default(),
            trace: None,
        }
    }

    /// Lands the verdict in flight when its time has come, and starts the next one when the
    /// Reasoner is free.
    fn run_reasoner(&mut self, world: &World, opponent_id: Option<u32>) {
        let now = world.time_s();
        if let Some((lands_at, _)) = &self.in_flight
            && *lands_at <= now + 1e-9
            && let Some((_, verdict)) = self.in_flight.take()
        {
            self.stats
                .verdicts
                .push((now, verdict.hv_vehicle_id, verdict.style, verdict.intent));
            if self.variant == Variant::ReasonerOnly {
                self.held_action = verdict.action;
            }
            self.current = Some(verdict);
        }
        let Some(id) = opponent_id else {
            return;
        };
        if self.in_flight.is_some() {
            return;
        }
        let said = self.ears.latest(id).map(str::to_string);
        let started = Instant::now();
        let Ok(verdict) = self
            .reasoner
            .reason(id, said.as_deref(), self.current.as_ref())
        else {
            return;
        };
        let wall_s = started.elapsed().as_secs_f64();
        let latency_s = match self.latency {
            ReasonerLatency::Measured => wall_s,
            ReasonerLatency::FixedS(s) => s,
        };
        self.stats.reasoner_calls += 1;
        self.stats.reasoner_latency_s.push(wall_s);
        if verdict.latency.prefill_ns > 0 || verdict.latency.decode_ns > 0 {
            self.stats.model_latency_s.push(wall_s);
        }
        // A verdict lands at the first step at or after its time (the Actor runs at 10 Hz).
        self.in_flight = Some((now + latency_s, verdict));
    }

    fn retrieve(
        &mut self,
        world: &World,
        scene: &ipc_schema::SceneFrame,
        index: usize,
        opponent_id: u32,
    ) -> (actor::Decision, DrivingStyle, HvIntent) {
        let said = self.ears.latest(opponent_id);
        let (experience, style, intent) = match &self.current {
            Some(v) if v.hv_vehicle_id == opponent_id => (experience_of(v), v.style, v.intent),
            _ => {
                // Before any verdict the words are read here (the Reasoner keeps the reading,
                // so they are embedded once).
                let reading = said.and_then(|t| self.reasoner.understand(opponent_id, t));
                (
                    initial_experience(said, reading.as_ref()),
                    DrivingStyle::General,
                    HvIntent::Unknown,
                )
            }
        };
        // In simulation the Actor waits for the embedder: the episode's clock waits with it.
        let embedder = self
            .reasoner
            .understanding()
            .map(|u| &u.embedder as &dyn actor::ExperienceEmbedder);
        let decision = self.actor.decide(
            world.scenario().kind,
            scene,
            index,
            &Belief {
                experience: &experience,
                style,
                intent,
            },
            embedder,
        );
        if let Some(ns) = decision.embed_ns {
            self.stats.embed_ns.push(ns);
        }
        if let Some(ns) = decision.retrieval_ns {
            self.stats.retrieval_ns.push(ns);
            self.stats.retrievals += 1;
            self.stats.fallbacks += u64::from(decision.record_id.is_none());
        }
        (decision, style, intent)
    }
}

impl Policy for ActorReasoner<'_> {
    fn name(&self) -> &'static str {
        self.variant.as_str()
    }

    fn reset(&mut self, _world: &World) {
        self.reasoner.reset();
        self.ears.clear();
        self.current = None;
        self.in_flight = None;
        self.actor.reset();
        self.held_action = MetaAction::Idle;
        if let Some(trace) = &mut self.trace {
            trace.clear();
        }
    }

    fn act(&mut self, world: &World) -> AvCommand {
        self.stats.steps += 1;
        self.ears.listen(world);
        if self.variant != Variant::NoInstructions {
            for event in world.new_instructions() {
                // The reading is kept by the Reasoner, so the words are embedded once.
                let read = self
                    .reasoner
                    .understand(event.vehicle_id, &event.text)
                    .map(|r| r.intent.to_hv_intent());
                let index = |intent: Option<HvIntent>| match intent {
                    Some(HvIntent::Rush) => 0,
                    Some(HvIntent::Yield) => 1,
                    _ => 2,
                };
                self.stats.words_read[index(Some(event.intent))][index(read)] += 1;
            }
        }
        let scene = world.scene_frame(u64::from(world.step_count()));
        let _ = self.reasoner.observe(&scene);
        let opponent = world_model::opponent_of(&scene);
        self.run_reasoner(world, opponent.map(|(_, id)| id));
        let mut step = ActorStep {
            step: world.step_count(),
            time_s: world.time_s(),
            av_s_m: world.av().s_m,
            av_speed_mps: world.av().speed_mps,
            opponent_id: opponent.map(|(_, id)| id),
            style: None,
            intent: None,
            experience: None,
            features: None,
            record_id: None,
            scenario_distance: None,
            cosine: None,
            candidates: None,
            retrieved: None,
            action: NO_CONFLICT_ACTION,
            guard: None,
        };
        step.action = match (self.variant, opponent) {
            (_, None) => NO_CONFLICT_ACTION,
            (Variant::ReasonerOnly, Some(_)) => self.held_action,
            (_, Some((index, id))) => {
                let (decision, style, intent) = self.retrieve(world, &scene, index, id);
                if self.trace.is_some() {
                    step.experience = Some(self.actor.experience_text().to_string());
                }
                step.style = Some(style);
                step.intent = Some(intent);
                step.record_id = decision.record_id;
                step.retrieved = Some(decision.action);
                if let Some((features, r)) = decision.retrieval {
                    step.features = Some(features.0);
                    step.scenario_distance = Some(r.scenario_distance);
                    step.cosine = Some(r.cosine);
                    step.candidates = Some(r.candidates);
                }
                match &self.guard {
                    Some(config) => {
                        let (action, changed) = actor::guard(&scene, decision.action, config);
                        if let Some(why) = changed {
                            self.stats.guard_overrides[why as usize] += 1;
                        }
                        step.guard = changed;
                        action
                    }
                    None => decision.action,
                }
            }
        };
        let action = step.action;
        if let Some(trace) = &mut self.trace {
            trace.push(step);
        }
        AvCommand::Meta(action)
    }
}
