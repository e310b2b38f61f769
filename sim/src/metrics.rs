//! What the paper measures, per episode and aggregated.
//!
//! Definitions (all documented in `docs/SIMULATION.md`):
//! - **Conflict zone**: the stretch of each route within [`CONFLICT_ZONE_HALF_M`] of a
//!   conflict point. A vehicle *enters* when its centre reaches the zone's start and *leaves*
//!   when its centre passes the zone's end (its rear is then clear of a crossing vehicle).
//! - **PET** (post-encroachment time): time from the first vehicle leaving the zone to the
//!   second entering it; negative when both were in the zone at once.
//! - **Dangerous interaction** (the paper's definition, made precise): when the first vehicle
//!   leaves the zone, the second is already inside it, or is less than one vehicle length
//!   from it and still moving towards it (a vehicle standing at its line is waiting, not
//!   encroaching).
//! - **Deadlock**: the AV and a human stand still (< 0.2 m/s) with their conflict unresolved
//!   for `deadlock_standstill_s` (5 s by default).
//! - **Timeout**: the step limit is reached before the AV reaches its exit.
//! - **Success**: the AV reaches its exit with no collision and no deadlock.
//! - **Minimum TTC**: at each step, for each human with an unresolved conflict, the time until
//!   both vehicles would be in the conflict zone together at constant speeds (and for a
//!   vehicle followed in the same lane, gap over closing speed); the minimum over the episode.

use crate::stats::wilson_interval;
use crate::world::{CollisionEvent, InstructionEvent, World};
use ipc_schema::{ConflictKind, DrivingStyle, ScenarioKind};
use serde::{Deserialize, Serialize};
use world_model::kinematics::{CONFLICT_ZONE_HALF_M, STOPPED_SPEED_MPS, VEHICLE_LENGTH_M};

use world_model::kinematics::RISKY_PET_S;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Success,
    Collision,
    Deadlock,
    Timeout,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FirstThrough {
    Av,
    Hv,
    /// Neither left the zone before the episode ended.
    Neither,
}

/// One AV-human encounter at one conflict point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Interaction {
    pub hv_id: u32,
    pub hv_style: DrivingStyle,
    pub kind: ConflictKind,
    pub first_through: FirstThrough,
    /// `None` while the second vehicle had not entered the zone when the episode ended.
    pub pet_s: Option<f64>,
    pub dangerous: bool,
}

/// Everything measured in one episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    pub outcome: Outcome,
    pub success: bool,
    pub collision: Option<CollisionEvent>,
    /// Collisions between two humans (the humans are removed; the episode goes on).
    pub hv_hv_collisions: u32,
    pub deadlock: bool,
    pub timeout: bool,
    pub time_to_exit_s: Option<f64>,
    pub av_speed_avg_mps: f64,
    pub av_speed_max_mps: f64,
    pub av_speed_min_mps: f64,
    pub min_ttc_s: Option<f64>,
    pub interactions: Vec<Interaction>,
    pub steps: u32,
}

#[derive(Clone, Debug)]
struct ZoneTrack {
    hv: usize,
    kind: ConflictKind,
    s_av: f64,
    s_hv: f64,
    av_enter: Option<f64>,
    av_leave: Option<f64>,
    hv_enter: Option<f64>,
    hv_leave: Option<f64>,
    dangerous: Option<bool>,
}

/// Time at which `s` crossed `threshold` during the last step, by linear interpolation.
fn crossing_time(t_prev: f64, dt: f64, s_prev: f64, s_now: f64, threshold: f64) -> Option<f64> {
    (s_prev < threshold && s_now >= threshold).then(|| {
        let f = if s_now > s_prev {
            (threshold - s_prev) / (s_now - s_prev)
        } else {
            1.0
        };
        t_prev + f * dt
    })
}

/// Watches a world step by step and computes [`EpisodeMetrics`].
#[derive(Clone, Debug)]
pub struct EpisodeMonitor {
    zones: Vec<ZoneTrack>,
    prev_s: Vec<f64>,
    speed_sum: f64,
    speed_samples: u32,
    speed_max: f64,
    speed_min: f64,
    min_ttc: f64,
    standstill_s: Vec<f64>,
    collision: Option<CollisionEvent>,
    hv_hv_collisions: u32,
    deadlock: bool,
    exit_time: Option<f64>,
}

impl EpisodeMonitor {
    pub fn new(world: &World) -> Self {
        let v0 = world.av().speed_mps;
        let mut monitor = Self {
            zones: Vec::new(),
            prev_s: vec![world.av().s_m],
            speed_sum: v0,
            speed_samples: 1,
            speed_max: v0,
            speed_min: v0,
            min_ttc: f64::INFINITY,
            standstill_s: vec![0.0],
            collision: None,
            hv_hv_collisions: 0,
            deadlock: false,
            exit_time: None,
        };
        monitor.admit_new_vehicles(world);
        monitor
    }

    /// Starts watching the humans the monitor has not seen: all of them at the start, and
    /// those a co-simulation adds later. One spawned inside a zone counts as having entered
    /// it now.
    fn admit_new_vehicles(&mut self, world: &World) {
        let vehicles = world.vehicles();
        let av = &vehicles[0];
        let seen = self.prev_s.len();
        for (hv, human) in vehicles.iter().enumerate().skip(seen) {
            for cp in &world.scenario().pair(av.route, human.route).conflicts {
                // Joining later, a conflict one of the two has already cleared is no encounter.
                let cleared = av.s_m > cp.s_first + CONFLICT_ZONE_HALF_M
                    || human.s_m > cp.s_second + CONFLICT_ZONE_HALF_M;
                if world.step_count() > 0 && cleared {
                    continue;
                }
                let entered = |s: f64, s_cp: f64| {
                    (s >= s_cp - CONFLICT_ZONE_HALF_M).then_some(world.time_s())
                };
                self.zones.push(ZoneTrack {
                    hv,
                    kind: cp.kind,
                    s_av: cp.s_first,
                    s_hv: cp.s_second,
                    av_enter: entered(av.s_m, cp.s_first),
                    av_leave: None,
                    hv_enter: entered(human.s_m, cp.s_second),
                    hv_leave: None,
                    dangerous: None,
                });
            }
            self.prev_s.push(human.s_m);
            self.standstill_s.push(0.0);
        }
    }

    /// True once the episode has been decided (collision involving the AV or deadlock).
    pub fn terminal(&self) -> bool {
        self.collision.is_some() || self.deadlock
    }

    pub fn exited(&self) -> bool {
        self.exit_time.is_some()
    }

    /// True while an encounter's PET or danger flag still depends on what happens next.
    pub fn pending_interactions(&self, world: &World) -> bool {
        let horizon = RISKY_PET_S;
        self.zones.iter().any(|z| {
            let first_leave = match (z.av_leave, z.hv_leave) {
                (Some(a), Some(h)) => Some(a.min(h)),
                (Some(a), None) => Some(a),
                (None, Some(h)) => Some(h),
                (None, None) => None,
            };
            let second_entered = z.av_enter.is_some() && z.hv_enter.is_some();
            matches!(first_leave, Some(t) if !second_entered && world.time_s() - t < horizon)
                && world.vehicles()[z.hv].active
        })
    }

    /// True while an encounter has its first vehicle out of the zone and its second, still
    /// on the map, not yet in it: its PET is still unknown, whatever the horizon.
    pub fn encounters_without_pet(&self, world: &World) -> bool {
        self.zones.iter().any(|z| {
            let one_left = z.av_leave.is_some() != z.hv_leave.is_some();
            let second_entered = z.av_enter.is_some() && z.hv_enter.is_some();
            one_left && !second_entered && world.vehicles()[z.hv].active
        })
    }

    /// Call after every `World::step`.
    pub fn observe(&mut self, world: &World) {
        self.admit_new_vehicles(world);
        let t = world.time_s();
        let dt = world.config().dt_s;
        let t_prev = t - dt;
        let vehicles = world.vehicles();
        let av = &vehicles[0];
        if self.exit_time.is_none() {
            self.speed_sum += av.speed_mps;
            self.speed_samples += 1;
            self.speed_max = self.speed_max.max(av.speed_mps);
            self.speed_min = self.speed_min.min(av.speed_mps);
            if av.s_m >= world.route_of(0).exit_s {
                self.exit_time = Some(t);
            }
        }
        for c in world.new_collisions() {
            if c.first_id == 0 {
                self.collision.get_or_insert(*c);
            } else {
                self.hv_hv_collisions += 1;
            }
        }
        self.observe_zones(world, t_prev, dt);
        self.observe_conflicts(world, dt);
        if let Some((gap, v_leader)) = world.leader_of(0) {
            let closing = av.speed_mps - v_leader;
            if closing > 1e-6 {
                self.min_ttc = self.min_ttc.min(gap.max(0.0) / closing);
            }
        }
        for (i, v) in vehicles.iter().enumerate() {
            self.prev_s[i] = v.s_m;
        }
    }

    /// Entry and exit of each conflict zone, and whether its second vehicle came dangerously
    /// close when the first left.
    fn observe_zones(&mut self, world: &World, t_prev: f64, dt: f64) {
        let vehicles = world.vehicles();
        let av = &vehicles[0];
        for z in &mut self.zones {
            let (sa0, sa1) = (self.prev_s[0], av.s_m);
            let (sh0, sh1) = (self.prev_s[z.hv], vehicles[z.hv].s_m);
            let hv_moving = vehicles[z.hv].active;
            z.av_enter = z.av_enter.or(crossing_time(
                t_prev,
                dt,
                sa0,
                sa1,
                z.s_av - CONFLICT_ZONE_HALF_M,
            ));
            z.av_leave = z.av_leave.or(crossing_time(
                t_prev,
                dt,
                sa0,
                sa1,
                z.s_av + CONFLICT_ZONE_HALF_M,
            ));
            if hv_moving {
                z.hv_enter = z.hv_enter.or(crossing_time(
                    t_prev,
                    dt,
                    sh0,
                    sh1,
                    z.s_hv - CONFLICT_ZONE_HALF_M,
                ));
                z.hv_leave = z.hv_leave.or(crossing_time(
                    t_prev,
                    dt,
                    sh0,
                    sh1,
                    z.s_hv + CONFLICT_ZONE_HALF_M,
                ));
            }
            if z.dangerous.is_none() {
                // Judged when the first vehicle leaves: how far is the second from the zone?
                // (gap of the second to the zone, its speed)
                let second = if z.av_leave.is_some() && z.hv_leave.is_none() {
                    Some((
                        z.s_hv - CONFLICT_ZONE_HALF_M - sh1,
                        vehicles[z.hv].speed_mps,
                    ))
                } else if z.hv_leave.is_some() && z.av_leave.is_none() {
                    Some((z.s_av - CONFLICT_ZONE_HALF_M - sa1, av.speed_mps))
                } else if z.hv_leave.is_some() && z.av_leave.is_some() {
                    Some((-1.0, 0.0)) // both left within one step: they shared the zone
                } else {
                    None
                };
                if let Some((gap, speed)) = second {
                    // Inside the zone is always dangerous; close to it only when still moving
                    // towards it (a vehicle standing at its line is waiting, not encroaching).
                    z.dangerous =
                        Some(gap < 0.0 || (gap < VEHICLE_LENGTH_M && speed >= STOPPED_SPEED_MPS));
                }
            }
        }
    }

    /// Standstill (deadlock) and the minimum TTC over the conflicts still unresolved.
    fn observe_conflicts(&mut self, world: &World, dt: f64) {
        let vehicles = world.vehicles();
        let av = &vehicles[0];
        for (hv, h) in vehicles.iter().enumerate().skip(1) {
            let Some(conflict) = world.active_conflict(0, hv) else {
                self.standstill_s[hv] = 0.0;
                continue;
            };
            if av.speed_mps < STOPPED_SPEED_MPS && h.speed_mps < STOPPED_SPEED_MPS {
                self.standstill_s[hv] += dt;
                if self.standstill_s[hv] >= world.config().deadlock_standstill_s - 1e-9 {
                    self.deadlock = true;
                }
            } else {
                self.standstill_s[hv] = 0.0;
            }
            let window = |s: f64, v: f64, s_cp: f64| -> Option<(f64, f64)> {
                let (start, end) = (s_cp - CONFLICT_ZONE_HALF_M, s_cp + CONFLICT_ZONE_HALF_M);
                if s >= start {
                    return Some((
                        0.0,
                        if v > 1e-6 {
                            (end - s) / v
                        } else {
                            f64::INFINITY
                        },
                    ));
                }
                (v > 1e-6).then(|| ((start - s) / v, (end - s) / v))
            };
            let cp = conflict.point;
            if let (Some((ain, aout)), Some((hin, hout))) = (
                window(av.s_m, av.speed_mps, cp.s_first),
                window(h.s_m, h.speed_mps, cp.s_second),
            ) && ain < hout
                && hin < aout
            {
                self.min_ttc = self.min_ttc.min(ain.max(hin));
            }
        }
    }

    pub fn finish(self, world: &World) -> EpisodeMetrics {
        let vehicles = world.vehicles();
        let interactions = self
            .zones
            .iter()
            // An encounter counts once either vehicle reached the zone.
            .filter(|z| z.av_enter.is_some() || z.hv_enter.is_some())
            .map(|z| {
                let first_through = match (z.av_leave, z.hv_leave) {
                    (Some(a), Some(h)) if a <= h => FirstThrough::Av,
                    (Some(_), Some(_)) => FirstThrough::Hv,
                    (Some(_), None) => FirstThrough::Av,
                    (None, Some(_)) => FirstThrough::Hv,
                    (None, None) => FirstThrough::Neither,
                };
                let pet_s = match first_through {
                    FirstThrough::Av => z.hv_enter.zip(z.av_leave).map(|(e, l)| e - l),
                    FirstThrough::Hv => z.av_enter.zip(z.hv_leave).map(|(e, l)| e - l),
                    FirstThrough::Neither => None,
                };
                Interaction {
                    hv_id: vehicles[z.hv].id,
                    hv_style: vehicles[z.hv].style.unwrap_or(DrivingStyle::General),
                    kind: z.kind,
                    first_through,
                    pet_s,
                    dangerous: z.dangerous.unwrap_or(false)
                        || self
                            .collision
                            .is_some_and(|c| c.second_id == vehicles[z.hv].id),
                }
            })
            .collect();
        let collided = self.collision.is_some();
        let exited = self.exit_time.is_some();
        let timeout = !exited && !collided && !self.deadlock;
        let outcome = if collided {
            Outcome::Collision
        } else if self.deadlock {
            Outcome::Deadlock
        } else if exited {
            Outcome::Success
        } else {
            Outcome::Timeout
        };
        EpisodeMetrics {
            outcome,
            success: outcome == Outcome::Success,
            collision: self.collision,
            hv_hv_collisions: self.hv_hv_collisions,
            deadlock: self.deadlock,
            timeout,
            time_to_exit_s: self.exit_time,
            av_speed_avg_mps: self.speed_sum / self.speed_samples.max(1) as f64,
            av_speed_max_mps: self.speed_max,
            av_speed_min_mps: self.speed_min,
            min_ttc_s: self.min_ttc.is_finite().then_some(self.min_ttc),
            interactions,
            steps: world.step_count(),
        }
    }
}

/// One finished episode with what identifies it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    pub scenario: ScenarioKind,
    pub hv_count: usize,
    pub policy: String,
    pub episode: u64,
    pub seed: u64,
    pub spec: crate::world::EpisodeSpec,
    pub metrics: EpisodeMetrics,
    pub instructions: Vec<InstructionEvent>,
}

/// Aggregate over many episodes of one (scenario, HV count, policy).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: ScenarioKind,
    pub hv_count: usize,
    pub policy: String,
    pub episodes: usize,
    pub successes: usize,
    pub collisions: usize,
    pub deadlocks: usize,
    pub timeouts: usize,
    pub interactions: usize,
    pub dangerous: usize,
    pub risky_pet: usize,
    /// PET quantiles 5 %, 25 %, 50 %, 75 %, 95 % over measured PETs.
    pub pet_quantiles_s: Option<[f64; 5]>,
    pub pets_s: Vec<f64>,
    /// Means over episodes of each episode's average / maximum / minimum AV speed.
    pub speed_avg_mps: f64,
    pub speed_max_mps: f64,
    pub speed_min_mps: f64,
    pub min_ttc_median_s: Option<f64>,
    pub time_to_exit_mean_s: Option<f64>,
    /// 95 % Wilson intervals of the success rate (over episodes), the collision rate (over
    /// episodes) and the dangerous-interaction rate (over interactions); absent from older
    /// run files.
    #[serde(default)]
    pub success_ci95: Option<[f64; 2]>,
    #[serde(default)]
    pub collision_ci95: Option<[f64; 2]>,
    #[serde(default)]
    pub dangerous_ci95: Option<[f64; 2]>,
    /// (episode seed, success) of every episode in episode order: what a paired test of two
    /// policies on the same episodes reads.
    #[serde(default)]
    pub episode_successes: Vec<(u64, bool)>,
    /// Per episode, in the same order: its time to exit (s; `None` when the AV did not leave)
    /// and whether any of its interactions was dangerous, for paired comparisons of speed and
    /// safety (absent from older run files).
    #[serde(default)]
    pub episode_exits_s: Vec<Option<f64>>,
    #[serde(default)]
    pub episode_dangerous: Vec<bool>,
}

impl Summary {
    pub fn collision_rate(&self) -> f64 {
        ratio(self.collisions, self.episodes)
    }
    pub fn success_rate(&self) -> f64 {
        ratio(self.successes, self.episodes)
    }
    pub fn dangerous_rate(&self) -> f64 {
        ratio(self.dangerous, self.interactions)
    }
    pub fn risky_pet_rate(&self) -> f64 {
        ratio(self.risky_pet, self.interactions)
    }

    pub fn of(records: &[&EpisodeRecord]) -> Option<Summary> {
        let first = records.first()?;
        let n = records.len();
        let mut pets: Vec<f64> = Vec::new();
        let (mut interactions, mut dangerous, mut risky) = (0, 0, 0);
        for r in records {
            for i in &r.metrics.interactions {
                interactions += 1;
                dangerous += usize::from(i.dangerous);
                if let Some(p) = i.pet_s {
                    pets.push(p);
                    risky += usize::from(p < RISKY_PET_S);
                }
            }
        }
        pets.sort_by(f64::total_cmp);
        let mut ttcs: Vec<f64> = records.iter().filter_map(|r| r.metrics.min_ttc_s).collect();
        ttcs.sort_by(f64::total_cmp);
        let exits: Vec<f64> = records
            .iter()
            .filter_map(|r| r.metrics.time_to_exit_s)
            .collect();
        let mean = |f: &dyn Fn(&EpisodeRecord) -> f64| {
            records.iter().map(|r| f(r)).sum::<f64>() / n as f64
        };
        let count = |f: &dyn Fn(&EpisodeRecord) -> bool| records.iter().filter(|r| f(r)).count();
        let successes = count(&|r| r.metrics.success);
        let collisions = count(&|r| r.metrics.collision.is_some());
        let mut in_order: Vec<&EpisodeRecord> = records.to_vec();
        in_order.sort_by_key(|r| (r.episode, r.seed));
        Some(Summary {
            scenario: first.scenario,
            hv_count: first.hv_count,
            policy: first.policy.clone(),
            episodes: n,
            successes,
            collisions,
            deadlocks: count(&|r| r.metrics.deadlock),
            timeouts: count(&|r| r.metrics.timeout),
            interactions,
            dangerous,
            risky_pet: risky,
            pet_quantiles_s: (!pets.is_empty())
                .then(|| [0.05, 0.25, 0.5, 0.75, 0.95].map(|q| quantile(&pets, q))),
            pets_s: pets,
            speed_avg_mps: mean(&|r| r.metrics.av_speed_avg_mps),
            speed_max_mps: mean(&|r| r.metrics.av_speed_max_mps),
            speed_min_mps: mean(&|r| r.metrics.av_speed_min_mps),
            min_ttc_median_s: (!ttcs.is_empty()).then(|| quantile(&ttcs, 0.5)),
            time_to_exit_mean_s: (!exits.is_empty())
                .then(|| exits.iter().sum::<f64>() / exits.len() as f64),
            success_ci95: wilson_interval(successes, n),
            collision_ci95: wilson_interval(collisions, n),
            dangerous_ci95: wilson_interval(dangerous, interactions),
            episode_successes: in_order
                .iter()
                .map(|r| (r.seed, r.metrics.success))
                .collect(),
            episode_exits_s: in_order.iter().map(|r| r.metrics.time_to_exit_s).collect(),
            episode_dangerous: in_order
                .iter()
                .map(|r| r.metrics.interactions.iter().any(|i| i.dangerous))
                .collect(),
        })
    }
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

/// Linear-interpolated quantile of sorted data.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles() {
        let data = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile(&data, 0.5), 3.0);
        assert_eq!(quantile(&data, 0.0), 1.0);
        assert_eq!(quantile(&data, 0.875), 4.5);
    }

    #[test]
    fn crossing_interpolates() {
        assert_eq!(crossing_time(1.0, 0.1, 0.0, 1.0, 0.5), Some(1.05));
        assert_eq!(crossing_time(1.0, 0.1, 0.6, 1.0, 0.5), None);
    }
}
