//! Episodes driven by the policy being trained: actions sampled from its distribution, each
//! step's observation, action, log-probability, value and reward kept for the update.
//!
//! The episodes are the simulator's own (`sim::run_episode`), so a training episode ends,
//! and is measured, exactly as an evaluated one.

use sim::learned::{ACTIONS, ActorCritic, OBSERVATION_DIM, decides_at, observe};
use sim::rng::{Rng, derive_seed};
use sim::world::AvCommand;
use sim::{EpisodeKind, EpisodeRecord, Policy, RunOptions, World, WorldConfig};

/// What the policy is rewarded for, per step and at the end of an episode.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Rewards {
    /// Per metre the AV drives along its route.
    pub progress_per_m: f32,
    /// Per simulator step (0.1 s): time is lost whatever happens.
    pub time_per_step: f32,
    /// Per m/s² of change between two consecutive decisions' accelerations (comfort).
    pub jerk_per_mps2: f32,
    pub success: f32,
    pub collision: f32,
    /// Per interaction whose PET fell below the dangerous threshold.
    pub dangerous: f32,
    /// A deadlock or the step limit.
    pub stalled: f32,
}

impl Default for Rewards {
    fn default() -> Self {
        Self {
            progress_per_m: 0.01,
            time_per_step: 0.005,
            jerk_per_mps2: 0.002,
            success: 1.0,
            collision: -10.0,
            dangerous: -2.0,
            stalled: -2.0,
        }
    }
}

/// One sampled episode, decision by decision.
#[derive(Clone, Debug, Default)]
pub struct Trajectory {
    pub observations: Vec<[f32; OBSERVATION_DIM]>,
    pub actions: Vec<u32>,
    pub log_probs: Vec<f32>,
    pub values: Vec<f32>,
    pub rewards: Vec<f32>,
}

/// Drives by sampling the policy's distribution at each decision and writes down what it did;
/// the rewards of the steps an action is held are that decision's.
struct Sampler<'a> {
    net: &'a ActorCritic,
    rng: Rng,
    rewards: Rewards,
    trace: Trajectory,
    last_s_m: f64,
    held: Option<usize>,
}

impl Policy for Sampler<'_> {
    fn name(&self) -> &'static str {
        "ppo"
    }

    fn act(&mut self, world: &World) -> AvCommand {
        let s_m = world.av().s_m;
        if let Some(last) = self.trace.rewards.last_mut() {
            *last += self.rewards.progress_per_m * (s_m - self.last_s_m) as f32;
        }
        self.last_s_m = s_m;
        let action = match self.held {
            Some(action) if !decides_at(world) => action,
            previous => {
                let action = self.decide(world);
                let jerk = previous.map_or(0.0, |p| {
                    (ACTIONS[action].acceleration_mps2() - ACTIONS[p].acceleration_mps2()).abs()
                }) as f32;
                self.trace.rewards.push(-self.rewards.jerk_per_mps2 * jerk);
                self.held = Some(action);
                action
            }
        };
        if let Some(last) = self.trace.rewards.last_mut() {
            *last -= self.rewards.time_per_step;
        }
        AvCommand::Meta(ACTIONS[action])
    }
}

impl Sampler<'_> {
    /// Samples an action and records the decision (its reward starts at zero).
    fn decide(&mut self, world: &World) -> usize {
        let observation = observe(world);
        let probs = softmax(&self.net.logits(&observation));
        let draw = self.rng.next_f64() as f32;
        let mut action = probs.len() - 1;
        let mut cumulative = 0.0;
        for (k, p) in probs.iter().enumerate() {
            cumulative += p;
            if draw < cumulative {
                action = k;
                break;
            }
        }
        self.trace.observations.push(observation);
        self.trace.actions.push(action as u32);
        self.trace.log_probs.push(probs[action].max(1e-12).ln());
        self.trace.values.push(self.net.value(&observation));
        action
    }
}

pub fn softmax(logits: &[f32; 3]) -> [f32; 3] {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e = logits.map(|l| (l - max).exp());
    let sum: f32 = e.iter().sum();
    e.map(|x| x / sum)
}

/// The reward an episode's end adds to its last step.
pub fn terminal_reward(record: &EpisodeRecord, rewards: &Rewards) -> f32 {
    let m = &record.metrics;
    let dangerous = m.interactions.iter().filter(|i| i.dangerous).count() as f32;
    let end = if m.success {
        rewards.success
    } else if m.collision.is_some() {
        rewards.collision
    } else {
        rewards.stalled
    };
    end + rewards.dangerous * dangerous
}

/// Episode `episode` of run seed `run_seed` of `kind`, driven by sampling `net`.
pub fn sample_episode(
    net: &ActorCritic,
    kind: EpisodeKind,
    config: &WorldConfig,
    run_seed: u64,
    episode: u64,
    rewards: &Rewards,
) -> Result<(Trajectory, EpisodeRecord), sim::EpisodeError> {
    let spec = sim::episode_spec(kind, run_seed, episode, config)?;
    let mut sampler = Sampler {
        net,
        rng: Rng::seed_from_u64(derive_seed(&[run_seed, episode, 0x5050])),
        rewards: *rewards,
        trace: Trajectory::default(),
        last_s_m: spec.av.start_s_m,
        held: None,
    };
    let run = sim::run_episode(
        &spec,
        episode,
        kind.hv_count,
        &mut sampler,
        RunOptions::plain(config),
    )?;
    let mut trace = sampler.trace;
    if let Some(last) = trace.rewards.last_mut() {
        *last += terminal_reward(&run.record, rewards);
    }
    Ok((trace, run.record))
}

/// Generalised advantage estimates and the returns the critic is fitted to, for one episode
/// that ended (no bootstrap after its last step).
pub fn advantages(trace: &Trajectory, gamma: f32, lambda: f32) -> (Vec<f32>, Vec<f32>) {
    let n = trace.rewards.len();
    let mut advantages = vec![0.0f32; n];
    let mut running = 0.0f32;
    for t in (0..n).rev() {
        let next_value = if t + 1 < n { trace.values[t + 1] } else { 0.0 };
        let delta = trace.rewards[t] + gamma * next_value - trace.values[t];
        running = delta + gamma * lambda * running;
        advantages[t] = running;
    }
    let returns = advantages
        .iter()
        .zip(&trace.values)
        .map(|(a, v)| a + v)
        .collect();
    (advantages, returns)
}
