//! Style evidence from the human's own motion: an online posterior over {aggressive, general,
//! conservative} from the accelerations the human chose.
//!
//! The paper calibrated its simulated humans by maximum-entropy inverse reinforcement
//! learning; read backwards, the same model says how likely each style is to have produced an
//! observed acceleration. Each step, for each style, the human's expected reward for each game
//! action is computed from the scene (the Bayesian game of `world_model::game`), turned into choice
//! probabilities (a noisy best response by default, or the Boltzmann / maximum-entropy policy
//! the calibration fits; see [`ChoiceModel`]), passed through
//! what the vehicle can realise (the approach rule before the stop line, the style's target
//! speed, committing once in the conflict zone), and compared with the acceleration actually
//! realised. Log-evidence is accumulated with a forgetting factor so that a human who changes
//! behaviour is followed. Everything comes from scene frames (positions, headings, speeds,
//! conflict data): no map or simulator state is needed, so the same code runs in the Reasoner
//! process.

use ipc_schema::{DrivingStyle, HumanPopulation, HvIntent, SceneFrame, SchemaError, VehicleState};
use serde::{Deserialize, Serialize};
use world_model::game::{self, GAME_ACTIONS_MPS2, GameParams, Player, SMOOTH_STOP_RANGE_M, Track};
use world_model::geometry::Vec2;
use world_model::kinematics::{
    self, CONFLICT_ZONE_HALF_M, IdmParams, STOPPED_SPEED_MPS, VEHICLE_LENGTH_M, time_to_point,
};
use world_model::population::{HumanTraits, MixedPopulation};
use world_model::style_filter::{Choices, FilterSettings, StyleFilter};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObserverConfig {
    /// The reward model of the three styles (the simulator's by default).
    pub game: GameParams,
    /// How a human's choice depends on its expected rewards.
    pub choice: ChoiceModel,
    /// Per-step factor on the accumulated log-evidence (0.95: about 2 s of memory at 10 Hz).
    pub forgetting: f64,
    /// Standard deviation of the observed acceleration around what a choice realises (m/s^2).
    pub accel_noise_mps2: f64,
    /// Probability that a step is explained by nothing in the model (keeps the posterior alive
    /// when a human does something no style predicts).
    pub outlier_probability: f64,
    pub max_decel_mps2: f64,
    pub dt_s: f64,
    /// The population the humans come from, when it is known: the observer then samples it
    /// (humans drawn per style replay what it sees, see `world_model::style_filter`) instead of
    /// assuming every human of a style is the reference's.
    #[serde(default)]
    pub population: Option<MixedPopulation>,
    /// How a human follows a vehicle ahead in its lane, when a map tells the observer of one
    /// ([`Observation::leader`]): the simulator's humans' car following.
    #[serde(default = "human_following")]
    pub following: IdmParams,
}

fn human_following() -> IdmParams {
    IdmParams::HUMAN_FOLLOWING
}

impl ObserverConfig {
    /// The observer for humans of `humans`: the reference's game, or the mixed population
    /// sampled (around the reference's game parameters).
    pub fn for_humans(humans: HumanPopulation) -> ObserverConfig {
        ObserverConfig {
            population: (humans == HumanPopulation::Mixed).then(MixedPopulation::standard),
            ..ObserverConfig::default()
        }
    }
}

impl Default for ObserverConfig {
    fn default() -> Self {
        Self {
            game: GameParams::reference(world_model::game::DEFAULT_GAME_HORIZON_S),
            choice: ChoiceModel::NoisyBest {
                best_probability: 0.9,
            },
            forgetting: 0.95,
            accel_noise_mps2: 0.3,
            outlier_probability: 0.02,
            max_decel_mps2: 4.0,
            dt_s: 0.1,
            population: None,
            following: IdmParams::HUMAN_FOLLOWING,
        }
    }
}

/// A game player seen from outside: predicted straight ahead along its heading.
pub fn heading_player(s: &VehicleState, speed_limit_mps: f64) -> Player<'static> {
    Player {
        track: Track::Heading {
            position: Vec2::new(s.position_x_m, s.position_y_m),
            heading_rad: s.heading_rad,
        },
        speed_mps: s.speed_mps,
        speed_limit_mps,
        distance_to_destination_m: s.distance_to_destination_m,
    }
}

/// How likely a human is to take each action given its expected rewards.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChoiceModel {
    /// Maximum-entropy (Boltzmann) policy: P(a) proportional to exp(beta * R(a)). With humans
    /// that re-decide every step, per-step evidence compounds: an aggressive and a general human
    /// both accelerating 40 m from the AV give a small likelihood ratio at every step, and 30
    /// steps of it make the observer certain of a difference their behaviour never showed.
    Boltzmann { beta: f64 },
    /// The best action with this probability, the others share the rest: only choices that
    /// differ between styles move the posterior. The default.
    NoisyBest { best_probability: f64 },
}

impl ChoiceModel {
    pub fn probabilities(&self, rewards: &[f64; 4]) -> [f64; 4] {
        let best = rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        match *self {
            ChoiceModel::Boltzmann { beta } => {
                let weights = game::boltzmann_weights(rewards, beta);
                let total: f64 = weights.iter().sum();
                weights.map(|w| w / total)
            }
            ChoiceModel::NoisyBest { best_probability } => {
                // Ties share the best mass (e.g. braking and idling for a standing human).
                let n_best = rewards.iter().filter(|&&r| r >= best - 1e-9).count() as f64;
                let rest = (1.0 - best_probability) / (4.0 - n_best).max(1.0);
                rewards.map(|r| {
                    if r >= best - 1e-9 {
                        best_probability / n_best
                    } else {
                        rest
                    }
                })
            }
        }
    }
}

/// What the observer sees of one human at one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    pub hv: VehicleState,
    /// The vehicle the human is interacting with (the AV).
    pub opponent: VehicleState,
    /// The human's distance to the conflict point it shares with the opponent, if any.
    pub hv_distance_to_conflict_m: Option<f64>,
    /// The opponent's distance to that point.
    pub opponent_distance_to_conflict_m: Option<f64>,
    /// Where the conflict point is.
    pub conflict_point: Option<Vec2>,
    /// Distance from the human's front to its stop line, when a map tells it.
    pub front_to_stop_line_m: Option<f64>,
    /// The vehicle ahead in the human's lane, when a map tells it: (gap from the human's front
    /// to its rear in m, its speed in m/s). A human following it accelerates no harder than
    /// car following allows, whatever it means to do about the conflict.
    pub leader: Option<(f64, f64)>,
    /// The acceleration the human realised over the following step.
    pub realised_accel_mps2: f64,
}

impl Observation {
    /// The human `hv_index` of `scene` against the AV, with the acceleration it then realised.
    pub fn from_scene(
        scene: &SceneFrame,
        hv_index: usize,
        realised_accel_mps2: f64,
        front_to_stop_line_m: Option<f64>,
        leader: Option<(f64, f64)>,
    ) -> Result<Option<Observation>, SchemaError> {
        let others = scene.others()?;
        let Some(hv) = others.get(hv_index) else {
            return Ok(None);
        };
        let conflict = scene.conflicts()?[hv_index];
        let has_conflict = conflict.kind()? != ipc_schema::ConflictKind::None;
        Ok(Some(Observation {
            hv: *hv,
            opponent: scene.ego,
            hv_distance_to_conflict_m: has_conflict
                .then_some(conflict.other_distance_to_conflict_m),
            opponent_distance_to_conflict_m: has_conflict
                .then_some(conflict.ego_distance_to_conflict_m),
            conflict_point: has_conflict
                .then(|| Vec2::new(conflict.conflict_x_m, conflict.conflict_y_m)),
            front_to_stop_line_m,
            leader,
            realised_accel_mps2,
        }))
    }
}

/// The current belief about one human.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StyleBelief {
    /// In [`DrivingStyle::ALL`] order.
    pub posterior: [f64; 3],
    pub style: DrivingStyle,
    pub confidence: f64,
    pub intent: HvIntent,
    /// Probability that the human goes first.
    pub rush_probability: f64,
}

#[derive(Clone, Debug)]
pub struct StyleObserver {
    config: ObserverConfig,
    log_evidence: [f64; 3],
    rush_probability: f64,
    steps: u32,
    /// The sampled population, each human with the intention it has formed, when the config
    /// knows one.
    population: Option<StyleFilter<Option<HvIntent>>>,
}

/// Seed of the humans a population observer samples (the same for every observer, so an
/// evaluation is reproducible).
const POPULATION_SEED: u64 = 0x0B5E_47E5;

fn gaussian(x: f64, sigma: f64) -> f64 {
    (-(x * x) / (2.0 * sigma * sigma)).exp() / (sigma * (2.0 * std::f64::consts::PI).sqrt())
}

impl StyleObserver {
    pub fn new(config: ObserverConfig) -> Self {
        let population = config.population.as_ref().map(|population| {
            let base = [0, 1, 2].map(|k| config.game.style(DrivingStyle::ALL[k]));
            let settings = FilterSettings {
                dt_s: config.dt_s,
                outlier_probability: config.outlier_probability,
                ..FilterSettings::default()
            };
            StyleFilter::new(population, base, settings, POPULATION_SEED, |_| None)
        });
        Self {
            config,
            log_evidence: [0.0; 3],
            rush_probability: 0.5,
            steps: 0,
            population,
        }
    }

    pub fn config(&self) -> &ObserverConfig {
        &self.config
    }

    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Choice probabilities of each game action and the acceleration each would realise, for
    /// a human of `style` in the situation of `obs` (the model the likelihood is built on).
    pub fn choice_model(&self, obs: &Observation, style: DrivingStyle) -> ([f64; 4], [f64; 4]) {
        let params = self.config.game.style(style);
        let hv = &obs.hv;
        let v = hv.speed_mps;
        let target = params.target_speed_mps;
        let dt = self.config.dt_s;
        let cap = self.following_cap_mps2(obs, target, self.config.following.max_accel_mps2);
        let realise = |a: f64| kinematics::realised_accel_mps2(v, a.min(cap), target, dt);
        let free = [realise(game::GAME_ACTIONS_MPS2[1]); 4];
        let certain = [1.0, 0.0, 0.0, 0.0];
        let Some(d_conflict) = obs.hv_distance_to_conflict_m else {
            return (certain, free);
        };
        // Past the point, or with its front in the zone: it clears the conflict.
        let committed = d_conflict - 0.5 * VEHICLE_LENGTH_M <= CONFLICT_ZONE_HALF_M;
        if d_conflict < -CONFLICT_ZONE_HALF_M || committed {
            return (certain, free);
        }
        let me = heading_player(hv, target);
        let other = heading_player(&obs.opponent, obs.opponent.speed_mps.max(8.0));
        let (rewards, _) = game::expected_rewards(&me, params, &other, &self.config.game);
        let probabilities = self.config.choice.probabilities(&rewards);
        let realised = GAME_ACTIONS_MPS2.map(|a| {
            let a = match obs.front_to_stop_line_m {
                Some(d) => game::approach_rule(a, v, d, self.config.max_decel_mps2),
                // Without a map: braking far from the conflict is taken as coasting.
                None if a < 0.0 && d_conflict > SMOOTH_STOP_RANGE_M + 15.0 => 0.0,
                None => a,
            };
            realise(a)
        });
        (probabilities, realised)
    }

    /// The hardest a human with desired speed `desired_mps` and acceleration `accel_mps2` may
    /// accelerate behind its leader (as the simulator's humans follow, an IDM); unbounded
    /// without one.
    fn following_cap_mps2(&self, obs: &Observation, desired_mps: f64, accel_mps2: f64) -> f64 {
        obs.leader.map_or(f64::INFINITY, |leader| {
            let idm = IdmParams {
                desired_speed_mps: desired_mps,
                max_accel_mps2: accel_mps2,
                ..self.config.following
            };
            idm.accel(obs.hv.speed_mps, Some(leader))
        })
    }

    /// Braking distance of a style under the game: a human brakes while the other vehicle is
    /// closer than this (see `world_model::game`).
    pub fn braking_distance_m(&self, style: DrivingStyle) -> f64 {
        let p = self.config.game.style(style);
        2.0 * p.ttc_threshold_s * p.weights.ttc
            / (p.weights.destination_distance * self.config.game.horizon_s)
    }

    /// Whether a human of `style` would get through the conflict before the opponent, rolling
    /// both forward: the opponent at constant speed, the human by its style's rule (brake while
    /// the opponent is within its braking distance, commit once its front is in the zone).
    pub fn predict_goes_first(&self, obs: &Observation, style: DrivingStyle) -> bool {
        let (Some(d_hv), Some(d_av), Some(cp)) = (
            obs.hv_distance_to_conflict_m,
            obs.opponent_distance_to_conflict_m,
            obs.conflict_point,
        ) else {
            return false;
        };
        let unit = |x: f64, y: f64| {
            let d = Vec2::new(cp.x - x, cp.y - y);
            let n = d.norm();
            if n > 1e-6 {
                d.scale(1.0 / n)
            } else {
                Vec2::new(1.0, 0.0)
            }
        };
        let u_hv = unit(obs.hv.position_x_m, obs.hv.position_y_m);
        let u_av = unit(obs.opponent.position_x_m, obs.opponent.position_y_m);
        let braking = self.braking_distance_m(style);
        let target = self.config.game.style(style).target_speed_mps;
        let dt = self.config.dt_s;
        let (mut d_hv, mut d_av, mut v) = (d_hv, d_av, obs.hv.speed_mps);
        let mut to_line = obs.front_to_stop_line_m;
        let v_av = obs.opponent.speed_mps;
        for _ in 0..150 {
            if d_hv - 0.5 * VEHICLE_LENGTH_M <= CONFLICT_ZONE_HALF_M {
                return true;
            }
            if d_av < -CONFLICT_ZONE_HALF_M || v < STOPPED_SPEED_MPS && d_av < d_hv {
                return false;
            }
            let gap = u_hv.scale(-d_hv).minus(u_av.scale(-d_av)).norm();
            let wanted = if gap > braking {
                2.0
            } else {
                -self.config.max_decel_mps2
            };
            let a = match to_line {
                Some(line) => game::approach_rule(wanted, v, line, self.config.max_decel_mps2),
                None => wanted,
            };
            let v1 = (v + a * dt).clamp(0.0, target.max(v));
            let travelled = 0.5 * (v + v1) * dt;
            v = v1;
            d_hv -= travelled;
            d_av -= v_av * dt;
            to_line = to_line.map(|l| l - travelled);
        }
        false
    }

    /// What a human with `traits` and `intention` may decide in the situation of `obs`: its own
    /// acceleration while no conflict holds it, else the game with its own parameters and
    /// rationality, its four actions carried out with its own strength and bent to its
    /// intention (as a mixed human of the simulator decides: no standoff or change of mind is
    /// modelled), no harder than car following allows behind a leader the map shows. Forms the
    /// intention once the human is its intention lead from the conflict point.
    fn sampled_choices(
        &self,
        obs: &Observation,
        t: &HumanTraits,
        intention: &mut Option<HvIntent>,
    ) -> Choices {
        let cap = self.following_cap_mps2(obs, t.params.target_speed_mps, t.accel_mps2);
        self.sampled_game_choices(obs, t, intention)
            .map(|a| a.min(cap))
    }

    fn sampled_game_choices(
        &self,
        obs: &Observation,
        t: &HumanTraits,
        intention: &mut Option<HvIntent>,
    ) -> Choices {
        let Some(d_conflict) = obs.hv_distance_to_conflict_m else {
            return Choices::certain(t.accel_mps2);
        };
        let committed = d_conflict - 0.5 * VEHICLE_LENGTH_M <= CONFLICT_ZONE_HALF_M;
        if d_conflict < -CONFLICT_ZONE_HALF_M || committed {
            return Choices::certain(t.accel_mps2);
        }
        let v = obs.hv.speed_mps;
        if intention.is_none()
            && time_to_point(
                d_conflict,
                v,
                obs.hv.acceleration_mps2,
                t.params.target_speed_mps,
            ) <= t.intention_lead_s
        {
            *intention = Some(if Self::sampled_goes_first(obs, t) {
                HvIntent::Rush
            } else {
                HvIntent::Yield
            });
        }
        let opponent_committed = obs
            .opponent_distance_to_conflict_m
            .is_some_and(|d| d - 0.5 * VEHICLE_LENGTH_M <= CONFLICT_ZONE_HALF_M);
        let me = heading_player(&obs.hv, t.params.target_speed_mps);
        let other = heading_player(&obs.opponent, obs.opponent.speed_mps.max(8.0));
        let (rewards, _) = game::expected_rewards(&me, &t.params, &other, &self.config.game);
        let weights = game::boltzmann_weights(&rewards, t.rationality);
        let accels_mps2 = GAME_ACTIONS_MPS2.map(|choice| {
            let chosen = match (*intention, obs.front_to_stop_line_m) {
                (Some(HvIntent::Rush), _) if !opponent_committed => t.accel_mps2,
                (Some(HvIntent::Yield), Some(line)) if line >= 0.0 => -t.max_brake_mps2,
                _ => t.own_strength_mps2(choice),
            };
            match obs.front_to_stop_line_m {
                Some(d) => game::approach_rule(chosen, v, d, t.max_brake_mps2),
                None if chosen < 0.0 && d_conflict > SMOOTH_STOP_RANGE_M + 15.0 => 0.0,
                None => chosen,
            }
        });
        Choices {
            weights,
            accels_mps2,
        }
    }

    /// Whether a human with `traits` means to go first in the situation of `obs`: it could
    /// reach the conflict point (speeding up) at least its accepted gap before the opponent
    /// would at the opponent's speed (the mixed humans' rule).
    fn sampled_goes_first(obs: &Observation, t: &HumanTraits) -> bool {
        let (Some(d_hv), Some(d_av)) = (
            obs.hv_distance_to_conflict_m,
            obs.opponent_distance_to_conflict_m,
        ) else {
            return false;
        };
        let own_s = time_to_point(
            d_hv,
            obs.hv.speed_mps,
            t.accel_mps2,
            t.params.target_speed_mps,
        );
        let opponent_s = time_to_point(d_av, obs.opponent.speed_mps, 0.0, obs.opponent.speed_mps);
        opponent_s - own_s >= t.accepted_gap_s
    }

    /// One step of evidence for an observer that samples a known population.
    fn update_sampled(&mut self, obs: &Observation) -> StyleBelief {
        let Some(mut filter) = self.population.take() else {
            return self.belief();
        };
        let (v, dt_s) = (obs.hv.speed_mps, self.config.dt_s);
        filter.predict(
            |traits, intention| self.sampled_choices(obs, traits, intention),
            |traits, accel_mps2| {
                kinematics::realised_accel_mps2(v, accel_mps2, traits.params.target_speed_mps, dt_s)
            },
        );
        filter.weigh(obs.realised_accel_mps2);
        let posterior = filter.posterior();
        self.log_evidence = posterior.map(|p| p.max(1e-300).ln());
        if obs.hv_distance_to_conflict_m.is_some() {
            self.rush_probability =
                filter.weighted_share(|p| Self::sampled_goes_first(obs, &p.traits));
        }
        self.population = Some(filter);
        self.steps += 1;
        self.belief()
    }

    /// Adds one step of evidence.
    pub fn update(&mut self, obs: &Observation) -> StyleBelief {
        if self.population.is_some() {
            return self.update_sampled(obs);
        }
        let sigma = self.config.accel_noise_mps2;
        let floor = self.config.outlier_probability * gaussian(0.0, 4.0 * sigma);
        let log_likelihood: [f64; 3] = std::array::from_fn(|k| {
            let (p, realised) = self.choice_model(obs, DrivingStyle::ALL[k]);
            let likelihood: f64 = (0..4)
                .map(|i| p[i] * gaussian(obs.realised_accel_mps2 - realised[i], sigma))
                .sum::<f64>()
                * (1.0 - self.config.outlier_probability)
                + floor;
            likelihood.ln()
        });
        let spread = log_likelihood
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
            - log_likelihood.iter().copied().fold(f64::INFINITY, f64::min);
        // A step every style explains equally (free driving, say) teaches nothing and must not
        // make the observer forget what it learnt.
        if spread > 1e-9 {
            for (evidence, step) in self.log_evidence.iter_mut().zip(log_likelihood) {
                *evidence = self.config.forgetting * *evidence + step;
            }
            let max = self
                .log_evidence
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
            self.log_evidence.iter_mut().for_each(|l| *l -= max);
        }
        let posterior = self.posterior();
        // Once the conflict is resolved there is nothing left to predict: keep the last answer.
        if obs.hv_distance_to_conflict_m.is_some() {
            self.rush_probability = DrivingStyle::ALL
                .iter()
                .zip(posterior)
                .map(|(style, p)| {
                    if self.predict_goes_first(obs, *style) {
                        p
                    } else {
                        0.0
                    }
                })
                .sum();
        }
        self.steps += 1;
        self.belief()
    }

    pub fn posterior(&self) -> [f64; 3] {
        let w = self.log_evidence.map(f64::exp);
        let total: f64 = w.iter().sum();
        w.map(|x| x / total)
    }

    pub fn belief(&self) -> StyleBelief {
        let posterior = self.posterior();
        // Ties (e.g. before any evidence) go to general, the paper's default block.
        let (k, confidence) =
            posterior
                .iter()
                .enumerate()
                .fold((1usize, posterior[1]), |best, (k, &p)| {
                    if p > best.1 { (k, p) } else { best }
                });
        StyleBelief {
            posterior,
            style: DrivingStyle::ALL[k],
            confidence,
            intent: if self.rush_probability >= 0.5 {
                HvIntent::Rush
            } else {
                HvIntent::Yield
            },
            rush_probability: self.rush_probability,
        }
    }
}
