//! PPO (proximal policy optimisation, Schulman et al. 2017) for the learned AV baseline.
//!
//! Rollouts run on the simulator in parallel with the plain-Rust network of `sim::learned`;
//! the clipped-surrogate update runs on candle's autograd on the CPU, which the workspace
//! already builds for the Reasoner (no Rust RL crate on crates.io is maintained for
//! discrete-action actor-critic training on CPU with safetensors output; a 23-64-64-3 network
//! needs none). The network, its observation and its actions are described in `sim::learned`;
//! the rewards in [`rollout::Rewards`].

#![forbid(unsafe_code)]

pub mod curve;
pub mod net;
pub mod rollout;

use candle_core::{Device, Tensor};
use candle_nn::Optimizer;
use ipc_schema::HumanPopulation;
use rayon::prelude::*;
use rollout::{Rewards, Trajectory, advantages, sample_episode};
use serde::{Deserialize, Serialize};
use sim::learned::{ActorCritic, OBSERVATION_DIM};
use sim::rng::Rng;
use sim::training_mixture;
use sim::{EpisodeRecord, WorldConfig};

/// Training runs on run seeds below this; evaluation on any other.
pub const TRAINING_SEEDS_BELOW: u64 = 100;

#[derive(Debug, thiserror::Error)]
pub enum PpoError {
    #[error("invalid PPO settings: {0}")]
    Settings(String),
    #[error("network: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("episode: {0}")]
    Episode(#[from] sim::EpisodeError),
    #[error("the loss became {0} at iteration {1}: lower the learning rate")]
    Diverged(f32, usize),
}

/// What `ppo train` does; the defaults are those of the shipped policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoSettings {
    pub iterations: usize,
    pub episodes_per_iteration: usize,
    pub epochs: usize,
    pub minibatch: usize,
    pub learning_rate: f64,
    pub gamma: f32,
    pub gae_lambda: f32,
    pub clip: f32,
    pub entropy_coef: f32,
    pub value_coef: f32,
    pub hidden: usize,
    /// The run seed of every training episode (below [`TRAINING_SEEDS_BELOW`]).
    pub seed: u64,
    pub rewards: Rewards,
}

impl Default for PpoSettings {
    fn default() -> Self {
        Self {
            iterations: 300,
            episodes_per_iteration: 256,
            epochs: 4,
            minibatch: 512,
            learning_rate: 3e-4,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            entropy_coef: 0.01,
            value_coef: 0.5,
            hidden: 64,
            seed: 7,
            rewards: Rewards::default(),
        }
    }
}

impl PpoSettings {
    pub fn check(&self) -> Result<(), PpoError> {
        let bad = |what: String| Err(PpoError::Settings(what));
        if self.seed >= TRAINING_SEEDS_BELOW {
            return bad(format!(
                "seed {}: training uses seeds below {TRAINING_SEEDS_BELOW}, the rest are for evaluation",
                self.seed
            ));
        }
        if self.episodes_per_iteration == 0 || self.epochs == 0 || self.minibatch == 0 {
            return bad("episodes per iteration, epochs and minibatch must be at least 1".into());
        }
        if self.hidden == 0 || self.hidden > 1024 {
            return bad(format!("hidden {}: 1 to 1024 units", self.hidden));
        }
        let unit = |x: f32| (0.0..=1.0).contains(&x);
        let open_unit = |x: f64| x > 0.0 && x < 1.0;
        let valid = open_unit(self.learning_rate)
            && open_unit(self.clip as f64)
            && unit(self.gamma)
            && unit(self.gae_lambda);
        if !valid {
            return bad("learning rate, clip in (0, 1); gamma, lambda in [0, 1]".into());
        }
        Ok(())
    }
}

/// One point of the learning curve: how the episodes sampled in an iteration went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    pub iteration: usize,
    pub episodes: usize,
    pub transitions: usize,
    pub mean_return: f32,
    pub success_rate: f64,
    pub collision_rate: f64,
    pub dangerous_per_episode: f64,
    pub policy_loss: f32,
    pub value_loss: f32,
    pub entropy: f32,
}

/// A trained policy and how it got there.
pub struct Trained {
    pub policy: ActorCritic,
    pub curve: Vec<IterationRecord>,
}

/// The default world with `humans` as its population.
fn world_for(humans: HumanPopulation) -> WorldConfig {
    WorldConfig {
        humans,
        ..WorldConfig::default()
    }
}

/// Trains from scratch, calling `on_iteration` after each iteration.
pub fn train(
    settings: &PpoSettings,
    on_iteration: &mut dyn FnMut(&IterationRecord),
) -> Result<Trained, PpoError> {
    settings.check()?;
    let net = net::TrainedNet::new(settings.hidden)?;
    let mut optimiser = candle_nn::AdamW::new(
        net.trainable(),
        candle_nn::ParamsAdamW {
            lr: settings.learning_rate,
            weight_decay: 0.0,
            ..Default::default()
        },
    )?;
    let mixture = training_mixture();
    let worlds: Vec<WorldConfig> = [HumanPopulation::Reference, HumanPopulation::Mixed]
        .map(world_for)
        .to_vec();
    let mut shuffle = Rng::seed_from_u64(settings.seed ^ 0x9e37_79b9);
    let mut curve = Vec::with_capacity(settings.iterations);
    for iteration in 0..settings.iterations {
        let acting = net.to_plain()?;
        let first = (iteration * settings.episodes_per_iteration) as u64;
        let sampled: Vec<(Trajectory, EpisodeRecord)> = (0..settings.episodes_per_iteration)
            .into_par_iter()
            .map(|j| {
                let (kind, humans) = mixture[j % mixture.len()];
                let world = &worlds[usize::from(humans == HumanPopulation::Mixed)];
                sample_episode(
                    &acting,
                    kind,
                    world,
                    settings.seed,
                    first + j as u64,
                    &settings.rewards,
                )
            })
            .collect::<Result<_, _>>()?;
        let batch = Batch::of(&sampled, settings)?;
        let losses = update(&net, &mut optimiser, &batch, settings, &mut shuffle)?;
        if !losses.0.is_finite() || !losses.1.is_finite() {
            return Err(PpoError::Diverged(losses.0 + losses.1, iteration));
        }
        let record = iteration_record(iteration, &sampled, &batch, losses);
        on_iteration(&record);
        curve.push(record);
    }
    Ok(Trained {
        policy: net.to_plain()?,
        curve,
    })
}

fn iteration_record(
    iteration: usize,
    sampled: &[(Trajectory, EpisodeRecord)],
    batch: &Batch,
    (policy_loss, value_loss, entropy): (f32, f32, f32),
) -> IterationRecord {
    let n = sampled.len().max(1) as f64;
    let count = |f: &dyn Fn(&EpisodeRecord) -> bool| {
        sampled.iter().filter(|(_, r)| f(r)).count() as f64 / n
    };
    let dangerous: usize = sampled
        .iter()
        .map(|(_, r)| {
            r.metrics
                .interactions
                .iter()
                .filter(|i| i.dangerous)
                .count()
        })
        .sum();
    IterationRecord {
        iteration,
        episodes: sampled.len(),
        transitions: batch.len,
        mean_return: sampled
            .iter()
            .map(|(t, _)| t.rewards.iter().sum::<f32>())
            .sum::<f32>()
            / n as f32,
        success_rate: count(&|r| r.metrics.success),
        collision_rate: count(&|r| r.metrics.collision.is_some()),
        dangerous_per_episode: dangerous as f64 / n,
        policy_loss,
        value_loss,
        entropy,
    }
}

/// An iteration's transitions as tensors, advantages normalised.
struct Batch {
    len: usize,
    observations: Tensor,
    actions: Tensor,
    log_probs: Tensor,
    advantages: Tensor,
    returns: Tensor,
}

impl Batch {
    fn of(
        sampled: &[(Trajectory, EpisodeRecord)],
        settings: &PpoSettings,
    ) -> Result<Batch, PpoError> {
        let mut obs: Vec<f32> = Vec::new();
        let mut actions: Vec<u32> = Vec::new();
        let (mut log_probs, mut advs, mut rets): (Vec<f32>, Vec<f32>, Vec<f32>) =
            (Vec::new(), Vec::new(), Vec::new());
        for (trace, _) in sampled {
            let (a, r) = advantages(trace, settings.gamma, settings.gae_lambda);
            obs.extend(trace.observations.iter().flatten());
            actions.extend(&trace.actions);
            log_probs.extend(&trace.log_probs);
            advs.extend(a);
            rets.extend(r);
        }
        let len = actions.len();
        let mean = advs.iter().sum::<f32>() / len.max(1) as f32;
        let var = advs.iter().map(|a| (a - mean).powi(2)).sum::<f32>() / len.max(1) as f32;
        let std = var.sqrt().max(1e-6);
        advs.iter_mut().for_each(|a| *a = (*a - mean) / std);
        let cpu = &Device::Cpu;
        Ok(Batch {
            len,
            observations: Tensor::from_vec(obs, (len, OBSERVATION_DIM), cpu)?,
            actions: Tensor::from_vec(actions, len, cpu)?,
            log_probs: Tensor::from_vec(log_probs, len, cpu)?,
            advantages: Tensor::from_vec(advs, len, cpu)?,
            returns: Tensor::from_vec(rets, len, cpu)?,
        })
    }
}

/// The clipped-surrogate epochs over one batch: mean policy loss, value loss and entropy of
/// the last epoch.
fn update(
    net: &net::TrainedNet,
    optimiser: &mut candle_nn::AdamW,
    batch: &Batch,
    settings: &PpoSettings,
    shuffle: &mut Rng,
) -> Result<(f32, f32, f32), PpoError> {
    let mut last = (0.0, 0.0, 0.0);
    for _ in 0..settings.epochs {
        let mut order: Vec<u32> = (0..batch.len as u32).collect();
        for i in (1..order.len()).rev() {
            order.swap(i, shuffle.below(i + 1));
        }
        let (mut sums, mut chunks) = ((0.0, 0.0, 0.0), 0.0);
        for chunk in order.chunks(settings.minibatch) {
            let index = Tensor::new(chunk, &Device::Cpu)?;
            let pick = |t: &Tensor| t.index_select(&index, 0);
            let (logits, values) = net.forward(&pick(&batch.observations)?)?;
            let log_all = candle_nn::ops::log_softmax(&logits, 1)?;
            let actions = pick(&batch.actions)?.unsqueeze(1)?;
            let log_prob = log_all.gather(&actions, 1)?.squeeze(1)?;
            let ratio = (log_prob - pick(&batch.log_probs)?)?.exp()?;
            let advantage = pick(&batch.advantages)?;
            let clipped = ratio.clamp(1.0 - settings.clip, 1.0 + settings.clip)?;
            let policy_loss = (ratio * &advantage)?
                .minimum(&(clipped * &advantage)?)?
                .mean_all()?
                .neg()?;
            let value_loss = (values - pick(&batch.returns)?)?.sqr()?.mean_all()?;
            let entropy = (log_all.exp()? * &log_all)?.sum(1)?.mean_all()?.neg()?;
            let loss = ((&policy_loss + (&value_loss * settings.value_coef as f64)?)?
                - (&entropy * settings.entropy_coef as f64)?)?;
            optimiser.backward_step(&loss)?;
            sums.0 += policy_loss.to_scalar::<f32>()?;
            sums.1 += value_loss.to_scalar::<f32>()?;
            sums.2 += entropy.to_scalar::<f32>()?;
            chunks += 1.0;
        }
        last = (sums.0 / chunks, sums.1 / chunks, sums.2 / chunks);
    }
    Ok(last)
}

/// Deterministic evaluation of `policy` (its most probable action) on `episodes` episodes of
/// `kind` from run seed `seed`, in parallel; records in episode order.
pub fn evaluate(
    policy: &ActorCritic,
    kind: sim::EpisodeKind,
    config: &WorldConfig,
    seed: u64,
    episodes: u64,
) -> Result<Vec<EpisodeRecord>, sim::EpisodeError> {
    let net = std::sync::Arc::new(policy.clone());
    (0..episodes)
        .into_par_iter()
        .map(|episode| {
            let spec = sim::episode_spec(kind, seed, episode, config)?;
            let mut driver = sim::learned::LearnedPolicy::new(net.clone());
            let run = sim::run_episode(
                &spec,
                episode,
                kind.hv_count,
                &mut driver,
                sim::RunOptions::plain(config),
            )?;
            Ok(run.record)
        })
        .collect()
}
