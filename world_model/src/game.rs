//! Heterogeneous human drivers: a one-shot Bayesian non-cooperative game every step.
//!
//! Each player chooses an acceleration from [`GAME_ACTIONS_MPS2`]. A player's reward for a
//! pair of actions is evaluated one horizon ahead (one simulation step by default, as in the
//! reference) with four weighted terms: lateral deviation from the reference path, own speed,
//! minus the distance to the destination, and minus `TTC_threshold / TTC` with
//! `TTC = distance between the vehicles / own speed`. Vehicles here follow their paths
//! exactly, so the lateral term is zero whatever the action and drops out of every
//! comparison. For each possible type of the other player the driver finds the pure Nash
//! equilibrium of the 4x4 game and then picks the action with the highest expected reward
//! against the equilibrium actions, weighted by its prior over the other's type.
//!
//! With the reference's weights and a 0.1 s horizon each player's best response hardly
//! depends on the other's action (the game is nearly dominance-solvable): an HV accelerates
//! while the other vehicle is farther than about `2 * threshold * w_ttc / (w_dest * horizon)`
//! (17.7 m aggressive, 83 m general, 152 m conservative) and brakes otherwise. The
//! equilibrium machinery matters near those distances and for other horizons.

use crate::geometry::{Path, Vec2};
use ipc_schema::DrivingStyle;
use serde::{Deserialize, Serialize};

/// Accelerations each player of the game chooses from (m/s^2).
pub const GAME_ACTIONS_MPS2: [f64; 4] = [0.0, 2.0, -2.0, -4.0];

/// How far ahead the humans' game evaluates rewards. The reference evaluates one step ahead;
/// at 10 Hz that is 0.1 s, which puts the braking distances of general and conservative
/// humans at 83 m and 152 m: both then yield to every approaching AV and the two styles cannot
/// be told apart. Three steps keep the reference's weights and the ratio of the styles'
/// braking distances (1 : 4.7 : 8.6) and place them where interactions are decided
/// (6 m, 28 m, 51 m). See docs/SIMULATION.md.
pub const DEFAULT_GAME_HORIZON_S: f64 = 0.3;

/// The reference's prior over the other vehicle's type, in [`DrivingStyle::ALL`] order
/// (aggressive, general, conservative).
pub const REFERENCE_TYPE_PRIOR: [f64; 3] = [0.14, 0.41, 0.45];

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardWeights {
    pub lateral_deviation: f64,
    pub speed: f64,
    pub destination_distance: f64,
    pub ttc: f64,
}

/// Everything that makes one driving style.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StyleParams {
    pub weights: RewardWeights,
    pub ttc_threshold_s: f64,
    pub target_speed_mps: f64,
}

impl StyleParams {
    /// Parameters the reference calibrated by maximum-entropy IRL.
    pub const fn reference(style: DrivingStyle) -> StyleParams {
        match style {
            DrivingStyle::Aggressive => StyleParams {
                weights: RewardWeights {
                    lateral_deviation: 1.56,
                    speed: 0.0,
                    destination_distance: 8.33,
                    ttc: 3.69,
                },
                ttc_threshold_s: 2.0,
                target_speed_mps: 10.0,
            },
            DrivingStyle::General => StyleParams {
                weights: RewardWeights {
                    lateral_deviation: 1.72,
                    speed: 0.0,
                    destination_distance: 8.2,
                    ttc: 5.7,
                },
                ttc_threshold_s: 6.0,
                target_speed_mps: 10.0,
            },
            DrivingStyle::Conservative => StyleParams {
                weights: RewardWeights {
                    lateral_deviation: 2.1,
                    speed: 0.0,
                    destination_distance: 7.79,
                    ttc: 8.44,
                },
                ttc_threshold_s: 7.0,
                target_speed_mps: 8.0,
            },
        }
    }
}

/// Parameters of the game every player solves.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GameParams {
    /// How far ahead rewards are evaluated; the reference uses one simulation step.
    pub horizon_s: f64,
    /// Prior over the other's type, in [`DrivingStyle::ALL`] order.
    pub type_prior: [f64; 3],
    /// Reward parameters per type, in [`DrivingStyle::ALL`] order.
    pub styles: [StyleParams; 3],
}

impl GameParams {
    pub fn reference(horizon_s: f64) -> GameParams {
        GameParams {
            horizon_s,
            type_prior: REFERENCE_TYPE_PRIOR,
            styles: [
                StyleParams::reference(DrivingStyle::Aggressive),
                StyleParams::reference(DrivingStyle::General),
                StyleParams::reference(DrivingStyle::Conservative),
            ],
        }
    }

    pub fn style(&self, style: DrivingStyle) -> &StyleParams {
        &self.styles[style.code() as usize]
    }
}

/// Where a player will be after driving a given distance.
#[derive(Clone, Copy, Debug)]
pub enum Track<'a> {
    /// Along its route, as the simulator knows it.
    Route { path: &'a Path, s_m: f64 },
    /// Straight ahead from where it is, as an observer that sees only poses predicts it
    /// (over a game horizon of a few tenths of a second the difference is centimetres).
    Heading { position: Vec2, heading_rad: f64 },
}

impl Track<'_> {
    pub fn position_after(&self, distance_m: f64) -> Vec2 {
        match *self {
            Track::Route { path, s_m } => path.pose_at(s_m + distance_m).position,
            Track::Heading {
                position,
                heading_rad,
            } => position.plus(Vec2::from_angle(heading_rad).scale(distance_m)),
        }
    }
}

/// One player's kinematic state as the game sees it.
#[derive(Clone, Copy, Debug)]
pub struct Player<'a> {
    pub track: Track<'a>,
    pub speed_mps: f64,
    pub speed_limit_mps: f64,
    pub distance_to_destination_m: f64,
}

/// A player's state one horizon ahead under each of the game's actions.
struct Prediction {
    position: [Vec2; 4],
    speed_mps: [f64; 4],
    distance_to_destination_m: [f64; 4],
}

fn predict(player: &Player, horizon_s: f64) -> Prediction {
    let mut out = Prediction {
        position: [Vec2::default(); 4],
        speed_mps: [0.0; 4],
        distance_to_destination_m: [0.0; 4],
    };
    for (k, &a) in GAME_ACTIONS_MPS2.iter().enumerate() {
        let v0 = player.speed_mps;
        let v1 = (v0 + a * horizon_s).clamp(0.0, player.speed_limit_mps.max(v0));
        let travelled = 0.5 * (v0 + v1) * horizon_s;
        out.position[k] = player.track.position_after(travelled);
        out.speed_mps[k] = v1;
        out.distance_to_destination_m[k] = player.distance_to_destination_m - travelled;
    }
    out
}

fn reward(
    style: &StyleParams,
    own: &Prediction,
    own_action: usize,
    other: &Prediction,
    other_action: usize,
) -> f64 {
    let v = own.speed_mps[own_action];
    let gap = own.position[own_action]
        .distance(other.position[other_action])
        .max(0.1);
    // -threshold / TTC with TTC = gap / v; a standing vehicle has infinite TTC.
    let ttc_term = style.ttc_threshold_s * v / gap;
    style.weights.speed * v
        - style.weights.destination_distance * own.distance_to_destination_m[own_action]
        - style.weights.ttc * ttc_term
}

/// The equilibrium action of the other player when it is of type `other_style`.
fn equilibrium_other_action(own_rewards: &[[f64; 4]; 4], other_rewards: &[[f64; 4]; 4]) -> usize {
    let mut best: Option<(usize, f64)> = None;
    for i in 0..4 {
        for j in 0..4 {
            let own_best = (0..4).all(|k| own_rewards[i][j] >= own_rewards[k][j]);
            let other_best = (0..4).all(|k| other_rewards[i][j] >= other_rewards[i][k]);
            if own_best && other_best {
                // Several equilibria: the payoff-dominant one (highest joint reward).
                let joint = own_rewards[i][j] + other_rewards[i][j];
                if best.is_none_or(|(_, b)| joint > b) {
                    best = Some((j, joint));
                }
            }
        }
    }
    match best {
        Some((j, _)) => j,
        // No pure equilibrium: the other plays its security (max-min) action.
        None => (0..4)
            .max_by(|&a, &b| {
                let worst = |j: usize| {
                    (0..4)
                        .map(|i| other_rewards[i][j])
                        .fold(f64::INFINITY, f64::min)
                };
                worst(a).total_cmp(&worst(b)).then(b.cmp(&a))
            })
            .unwrap_or(0),
    }
}

/// Result of one game.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GameDecision {
    pub accel_mps2: f64,
    /// Equilibrium action expected of the other player under each type.
    pub expected_other_accel_mps2: [f64; 3],
}

/// The reward's features for each of `me`'s actions against one action of the other:
/// `[own speed, minus distance to destination, minus own speed / distance between them]`, so
/// that `reward = w_speed * f0 + w_dest * f1 + (w_ttc * ttc_threshold) * f2` (the lateral term
/// is zero on a followed path). For calibration by inverse reinforcement learning.
pub fn action_features(
    me: &Player,
    other: &Player,
    other_action: usize,
    horizon_s: f64,
) -> [[f64; 3]; 4] {
    let own = predict(me, horizon_s);
    let theirs = predict(other, horizon_s);
    std::array::from_fn(|i| {
        let v = own.speed_mps[i];
        let gap = own.position[i]
            .distance(theirs.position[other_action])
            .max(0.1);
        [v, -own.distance_to_destination_m[i], -v / gap]
    })
}

/// Expected reward of each of `me`'s actions ([`GAME_ACTIONS_MPS2`] order) against the
/// other's equilibrium action under each of its types, weighted by the prior; also the
/// equilibrium actions themselves.
pub fn expected_rewards(
    me: &Player,
    me_style: &StyleParams,
    other: &Player,
    params: &GameParams,
) -> ([f64; 4], [usize; 3]) {
    let own = predict(me, params.horizon_s);
    let theirs = predict(other, params.horizon_s);
    let mut own_rewards = [[0.0; 4]; 4];
    for (i, row) in own_rewards.iter_mut().enumerate() {
        for (j, cell) in row.iter_mut().enumerate() {
            *cell = reward(me_style, &own, i, &theirs, j);
        }
    }
    let mut other_action = [0usize; 3];
    for (t, style) in params.styles.iter().enumerate() {
        let mut other_rewards = [[0.0; 4]; 4];
        for (i, row) in other_rewards.iter_mut().enumerate() {
            for (j, cell) in row.iter_mut().enumerate() {
                *cell = reward(style, &theirs, j, &own, i);
            }
        }
        other_action[t] = equilibrium_other_action(&own_rewards, &other_rewards);
    }
    let expected = std::array::from_fn(|i| {
        (0..3)
            .map(|t| params.type_prior[t] * own_rewards[i][other_action[t]])
            .sum()
    });
    (expected, other_action)
}

/// Solves the Bayesian game for player `me` with style `me_style` against `other`.
pub fn play(
    me: &Player,
    me_style: &StyleParams,
    other: &Player,
    params: &GameParams,
) -> GameDecision {
    let (expected, other_action) = expected_rewards(me, me_style, other, params);
    let mut best = (0usize, f64::NEG_INFINITY);
    for (i, &value) in expected.iter().enumerate() {
        // Strictly greater: ties go to the earlier action in GAME_ACTIONS_MPS2.
        if value > best.1 {
            best = (i, value);
        }
    }
    GameDecision {
        accel_mps2: GAME_ACTIONS_MPS2[best.0],
        expected_other_accel_mps2: other_action.map(|j| GAME_ACTIONS_MPS2[j]),
    }
}

/// Distance to the stop line within which braking becomes a smooth stop at the line;
/// farther out, braking becomes coasting (the reference's approach rule).
pub const SMOOTH_STOP_RANGE_M: f64 = 25.0;

/// The reference's approach behaviour for a braking decision before the stop line.
/// `front_to_line_m` is the distance from the vehicle's front to the line (negative past it).
pub fn approach_rule(
    game_accel_mps2: f64,
    speed_mps: f64,
    front_to_line_m: f64,
    max_decel_mps2: f64,
) -> f64 {
    if game_accel_mps2 >= 0.0 || front_to_line_m < 0.0 {
        return game_accel_mps2;
    }
    if front_to_line_m > SMOOTH_STOP_RANGE_M {
        return 0.0;
    }
    let needed = speed_mps * speed_mps / (2.0 * front_to_line_m.max(0.05));
    -needed.min(max_decel_mps2)
}

/// Unnormalised Boltzmann (maximum-entropy) weights exp(beta * (R - best)) of the four actions'
/// expected rewards: what a boundedly rational human samples its choice from.
pub fn boltzmann_weights(rewards: &[f64; 4], beta: f64) -> [f64; 4] {
    let best = rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    rewards.map(|r| (beta * (r - best)).exp())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight(from: Vec2, to: Vec2) -> Path {
        Path::new(vec![from, to])
    }

    fn decide(style: DrivingStyle, gap_m: f64) -> f64 {
        // Two vehicles on perpendicular roads heading to a crossing at the origin, each
        // gap/sqrt(2) away, so their distance is `gap_m`.
        let d = gap_m / 2f64.sqrt();
        let hv_path = straight(Vec2::new(0.0, -200.0), Vec2::new(0.0, 200.0));
        let av_path = straight(Vec2::new(-200.0, 0.0), Vec2::new(200.0, 0.0));
        let hv = Player {
            track: Track::Route {
                path: &hv_path,
                s_m: 200.0 - d,
            },
            speed_mps: 6.0,
            speed_limit_mps: 10.0,
            distance_to_destination_m: 200.0 + d,
        };
        let av = Player {
            track: Track::Route {
                path: &av_path,
                s_m: 200.0 - d,
            },
            speed_mps: 6.0,
            speed_limit_mps: 8.0,
            distance_to_destination_m: 200.0 + d,
        };
        let params = GameParams::reference(0.1);
        play(&hv, params.style(style), &av, &params).accel_mps2
    }

    #[test]
    fn styles_brake_at_their_own_distances() {
        // Thresholds 2 * thr * w_ttc / (w_dest * h): 17.7 m, 83 m, 152 m.
        assert_eq!(decide(DrivingStyle::Aggressive, 25.0), 2.0);
        assert!(decide(DrivingStyle::Aggressive, 12.0) < 0.0);
        assert_eq!(decide(DrivingStyle::General, 100.0), 2.0);
        assert!(decide(DrivingStyle::General, 60.0) < 0.0);
        assert_eq!(decide(DrivingStyle::Conservative, 170.0), 2.0);
        assert!(decide(DrivingStyle::Conservative, 120.0) < 0.0);
    }

    #[test]
    fn approach_rule_coasts_far_and_stops_near() {
        assert_eq!(approach_rule(-4.0, 8.0, 40.0, 4.0), 0.0);
        let a = approach_rule(-4.0, 8.0, 20.0, 4.0);
        assert!((a + 1.6).abs() < 1e-12);
        assert_eq!(approach_rule(2.0, 8.0, 10.0, 4.0), 2.0);
        // Past the line, braking is braking.
        assert_eq!(approach_rule(-4.0, 8.0, -1.0, 4.0), -4.0);
    }

    #[test]
    fn no_pure_equilibrium_falls_back_to_security_action() {
        // Matching pennies has no pure equilibrium.
        let own = [
            [1.0, -1.0, 0.0, 0.0],
            [-1.0, 1.0, 0.0, 0.0],
            [-9.0; 4],
            [-9.0; 4],
        ];
        let other = [
            [-1.0, 1.0, -5.0, -5.0],
            [1.0, -1.0, -5.0, -5.0],
            [0.0; 4],
            [0.0; 4],
        ];
        // Security levels: -1, -1, -5, -5; the tie goes to the first action.
        assert_eq!(equilibrium_other_action(&own, &other), 0);
    }
}
