//! Calibration of the humans' reward weights and rationality by maximum-entropy inverse
//! reinforcement learning, from recorded trajectories.
//!
//! Model: at each step a human picks game action `g` with probability proportional to
//! `exp(theta . phi_g)`, where `phi_g` are the reward's features one horizon ahead against
//! what the other vehicle actually did (`world_model::game::action_features`) and
//! `theta = beta * [w_dest, w_ttc * ttc_threshold]`. The chosen action is not observed, only the
//! acceleration it realised (braking far from the line is coasting, speed is capped), so the
//! likelihood sums over the actions that realise the observed acceleration. The log-likelihood
//! is concave in `theta` for observed actions and is maximised by gradient ascent (Adam).
//!
//! The speed term is left out: over one horizon a vehicle's speed and its progress towards the
//! destination both grow linearly with its acceleration, so their weights cannot be told apart
//! from choices; the reference's speed weight is zero. What is identified is the ratio
//! `w_ttc * threshold / w_dest` (it sets the braking distance `2 * ratio / horizon`) and the
//! scale `beta * w_dest`; weights are reported scaled so that `w_dest` equals the reference's.

use crate::observer::Observation;
use ipc_schema::DrivingStyle;
use ipc_schema::mirror::VehicleStateJson;
use serde::{Deserialize, Serialize};
use world_model::game::{self, GAME_ACTIONS_MPS2, GameParams, Player};
use world_model::kinematics::{CONFLICT_ZONE_HALF_M, VEHICLE_LENGTH_M};

/// One step of one human, as `eval --trajectories` writes it (JSON lines).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryStep {
    pub time_s: f64,
    /// The simulator's truth, when known.
    pub style: Option<DrivingStyle>,
    pub hv: VehicleStateJson,
    pub opponent: VehicleStateJson,
    pub hv_distance_to_conflict_m: Option<f64>,
    pub opponent_distance_to_conflict_m: Option<f64>,
    pub conflict_point: Option<[f64; 2]>,
    pub front_to_stop_line_m: Option<f64>,
    pub realised_accel_mps2: f64,
    pub opponent_realised_accel_mps2: f64,
    /// The human was following a vehicle in its lane (its acceleration was car following, not
    /// a choice in the game).
    #[serde(default)]
    pub following: bool,
    /// What each of the game's four actions would have realised, when the recording knows
    /// (the simulator's `mixed` humans, each with its own strength and reaction time; then
    /// the state is when the human decided and `realised_accel_mps2` what it did a reaction
    /// time later). Without it the reference's actions are assumed, taking effect at once.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub options_realised_mps2: Option<[f64; 4]>,
}

impl TrajectoryStep {
    pub fn new(
        obs: &Observation,
        time_s: f64,
        style: Option<DrivingStyle>,
        opponent_realised_accel_mps2: f64,
    ) -> Result<Self, ipc_schema::SchemaError> {
        Ok(Self {
            time_s,
            style,
            hv: VehicleStateJson::try_from(&obs.hv)?,
            opponent: VehicleStateJson::try_from(&obs.opponent)?,
            hv_distance_to_conflict_m: obs.hv_distance_to_conflict_m,
            opponent_distance_to_conflict_m: obs.opponent_distance_to_conflict_m,
            conflict_point: obs.conflict_point.map(|p| [p.x, p.y]),
            front_to_stop_line_m: obs.front_to_stop_line_m,
            realised_accel_mps2: obs.realised_accel_mps2,
            opponent_realised_accel_mps2,
            following: obs.leader.is_some(),
            options_realised_mps2: None,
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationSettings {
    pub horizon_s: f64,
    pub dt_s: f64,
    /// Target speed of the humans being fitted (caps the realised acceleration).
    pub target_speed_mps: f64,
    pub max_decel_mps2: f64,
    pub accel_noise_mps2: f64,
    pub iterations: usize,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub steps_used: usize,
    /// `beta * [w_dest, w_ttc * threshold]`.
    pub theta: [f64; 2],
    /// `w_ttc * threshold / w_dest`.
    pub safety_ratio: f64,
    pub braking_distance_m: f64,
    /// Rationality when `w_dest` is the reference's for this style.
    pub beta_at_reference_scale: f64,
    pub mean_log_likelihood: f64,
}

struct Prepared {
    /// Centred features per action.
    features: [[f64; 2]; 4],
    /// Observation kernel of each action's realised acceleration.
    kernel: [f64; 4],
}

fn vehicle(s: &VehicleStateJson, limit: f64) -> Player<'static> {
    crate::observer::heading_player(&ipc_schema::VehicleState::from(s), limit)
}

fn prepare(step: &TrajectoryStep, settings: &CalibrationSettings) -> Option<Prepared> {
    if step.following {
        return None;
    }
    let d = step.hv_distance_to_conflict_m?;
    // Steps where every action realises the same (clearing the zone, free driving) say nothing.
    if d < -CONFLICT_ZONE_HALF_M || d - 0.5 * VEHICLE_LENGTH_M <= CONFLICT_ZONE_HALF_M {
        return None;
    }
    let me = vehicle(&step.hv, settings.target_speed_mps);
    let other = vehicle(&step.opponent, step.opponent.speed_mps.max(8.0));
    let other_action = (0..4)
        .min_by(|&a, &b| {
            (GAME_ACTIONS_MPS2[a] - step.opponent_realised_accel_mps2)
                .abs()
                .total_cmp(&(GAME_ACTIONS_MPS2[b] - step.opponent_realised_accel_mps2).abs())
        })
        .unwrap_or(0);
    let raw = game::action_features(&me, &other, other_action, settings.horizon_s);
    let mut features = raw.map(|f| [f[1], f[2]]);
    for k in 0..2 {
        let mean = features.iter().map(|f| f[k]).sum::<f64>() / 4.0;
        features.iter_mut().for_each(|f| f[k] -= mean);
    }
    let v = step.hv.speed_mps;
    let dt = settings.dt_s;
    let sigma = settings.accel_noise_mps2;
    let options_realised = match step.options_realised_mps2 {
        Some(options) => {
            // A human that would do the same whatever it chose (keeping to an intention,
            // stopping at its line) says nothing about its weights.
            let spread = options.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                - options.iter().copied().fold(f64::INFINITY, f64::min);
            if spread < sigma {
                return None;
            }
            options
        }
        None => GAME_ACTIONS_MPS2.map(|g| {
            let a = match step.front_to_stop_line_m {
                Some(line) => game::approach_rule(g, v, line, settings.max_decel_mps2),
                None => g,
            };
            ((v + a * dt).clamp(0.0, settings.target_speed_mps.max(v)) - v) / dt
        }),
    };
    let kernel = options_realised.map(|realised| {
        let x = step.realised_accel_mps2 - realised;
        (-(x * x) / (2.0 * sigma * sigma)).exp() + 1e-6
    });
    // A step no action explains (car following, say) is not evidence about the game.
    (kernel.iter().copied().fold(0.0, f64::max) > 1e-3).then_some(Prepared { features, kernel })
}

fn log_likelihood_and_gradient(data: &[Prepared], theta: [f64; 2]) -> (f64, [f64; 2]) {
    let mut total = 0.0;
    let mut gradient = [0.0; 2];
    for p in data {
        let scores = p.features.map(|f| theta[0] * f[0] + theta[1] * f[1]);
        let max = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let w = scores.map(|s| (s - max).exp());
        let z: f64 = w.iter().sum();
        let prob = w.map(|x| x / z);
        let joint: [f64; 4] = std::array::from_fn(|g| prob[g] * p.kernel[g]);
        let evidence: f64 = joint.iter().sum();
        total += evidence.ln();
        for (k, slot) in gradient.iter_mut().enumerate() {
            let posterior_mean: f64 = (0..4).map(|g| joint[g] / evidence * p.features[g][k]).sum();
            let prior_mean: f64 = (0..4).map(|g| prob[g] * p.features[g][k]).sum();
            *slot += posterior_mean - prior_mean;
        }
    }
    (total, gradient)
}

/// Fits `theta` to `steps`; `reference_w_dest` sets the reported scale of beta.
pub fn calibrate(
    steps: &[TrajectoryStep],
    settings: &CalibrationSettings,
    reference_w_dest: f64,
) -> Option<Calibration> {
    let data: Vec<Prepared> = steps.iter().filter_map(|s| prepare(s, settings)).collect();
    if data.is_empty() {
        return None;
    }
    let n = data.len() as f64;
    // Adam on the mean log-likelihood.
    let mut theta = [1.0, 1.0];
    let (mut m, mut v) = ([0.0; 2], [0.0; 2]);
    let (lr, b1, b2) = (0.5, 0.9, 0.999);
    for t in 1..=settings.iterations {
        let (_, g) = log_likelihood_and_gradient(&data, theta);
        for k in 0..2 {
            let gk = g[k] / n;
            m[k] = b1 * m[k] + (1.0 - b1) * gk;
            v[k] = b2 * v[k] + (1.0 - b2) * gk * gk;
            let m_hat = m[k] / (1.0 - b1.powi(t as i32));
            let v_hat = v[k] / (1.0 - b2.powi(t as i32));
            theta[k] += lr * m_hat / (v_hat.sqrt() + 1e-9);
        }
    }
    let (ll, _) = log_likelihood_and_gradient(&data, theta);
    let ratio = theta[1] / theta[0];
    Some(Calibration {
        steps_used: data.len(),
        theta,
        safety_ratio: ratio,
        braking_distance_m: 2.0 * ratio / settings.horizon_s,
        beta_at_reference_scale: theta[0] / reference_w_dest,
        mean_log_likelihood: ll / n,
    })
}

/// The reference's values to compare a calibration with.
pub fn reference_ratio(game: &GameParams, style: DrivingStyle) -> f64 {
    let p = game.style(style);
    p.weights.ttc * p.ttc_threshold_s / p.weights.destination_distance
}
