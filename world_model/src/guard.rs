//! A kinematic guard around an AV's proposed action: around the Actor's retrieved action
//! (opt-in: `eval --guard`), the Reasoner's training actions, and a constant cruise (the `guard`
//! baseline, which shows what the guard alone does).
//!
//! The memory is only as good as the model that trained it: the 135M Reasoner brakes far
//! from the conflict and stops there, so the AV creeps and times out after the human has long
//! gone (docs/RESULTS.md). The guard keeps the memory's choice unless simple kinematics of the
//! conflict zone say otherwise, and counts every time it does:
//!
//! - **yield**: the retrieved action would take the AV into the conflict zone while a human's
//!   occupation window (widened by a margin) overlaps its own, the AV can still stop before the
//!   zone, and this is the last step it could do so comfortably: SLOWER.
//! - **defer braking**: SLOWER while the AV could still stop comfortably one step later for
//!   every conflict ahead: IDLE (keep the speed; the decision to brake is taken again next step).
//! - **go**: the AV stands (or crawls) in front of the zone, the memory says SLOWER, and no
//!   human's window overlaps the AV's if it drives off now: FASTER.
//!
//! Windows assume the AV keeps its speed (or accelerates, for "go") and each human keeps its
//! speed, or its acceleration if it is speeding up: a human's braking is not counted on, since
//! the game-theoretic humans brake and then rush. Only a human standing still stays out.

use crate::kinematics::{CONFLICT_ZONE_HALF_M, VEHICLE_LENGTH_M, time_to_point};
use ipc_schema::{ConflictData, ConflictKind, MetaAction, SceneFrame, TTCP_NEVER_S, VehicleState};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GuardConfig {
    /// Braking the AV plans with (m/s^2, positive); SLOWER brakes twice as hard.
    pub comfortable_braking_mps2: f64,
    /// Extra distance kept before the zone when planning to stop (m).
    pub stop_buffer_m: f64,
    /// Gap kept between the AV's and a human's occupation of the zone (s).
    pub margin_s: f64,
    /// Below this speed the AV counts as waiting (m/s).
    pub waiting_speed_mps: f64,
    pub av_speed_limit_mps: f64,
    pub hv_speed_limit_mps: f64,
    /// The Actor's period (s).
    pub step_s: f64,
}

impl Default for GuardConfig {
    fn default() -> Self {
        Self {
            comfortable_braking_mps2: 2.0,
            // More than a vehicle length: an AV rolling up within one length of the zone as the
            // human leaves it counts as dangerous (the simulator's metrics), so it waits farther back.
            stop_buffer_m: crate::kinematics::VEHICLE_LENGTH_M + 1.0,
            margin_s: crate::kinematics::RISKY_PET_S,
            waiting_speed_mps: 1.0,
            av_speed_limit_mps: 8.0,
            hv_speed_limit_mps: 10.0,
            step_s: 0.1,
        }
    }
}

/// Why the guard changed an action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GuardOverride {
    Yield,
    DeferBraking,
    Go,
}

/// One human's conflict as the guard sees it.
struct Zone {
    /// Distance the AV drives before it enters the zone (m, negative once inside).
    av_gap_m: f64,
    /// Distance the AV needs to drive to have left the zone (m).
    av_clear_m: f64,
    /// The human's occupation of the zone, widened by the margin: [enter, leave] (s).
    hv_window_s: (f64, f64),
}

/// The zone of one human's active conflict; `None` when its data is unusable.
fn zone_of(hv: &VehicleState, c: &ConflictData, config: &GuardConfig) -> Option<Zone> {
    let av_gap_m = c.ego_distance_to_conflict_m - CONFLICT_ZONE_HALF_M;
    let av_clear_m = c.ego_distance_to_conflict_m + CONFLICT_ZONE_HALF_M + VEHICLE_LENGTH_M;
    let hv_in_m = c.other_distance_to_conflict_m - CONFLICT_ZONE_HALF_M;
    let hv_out_m = c.other_distance_to_conflict_m + CONFLICT_ZONE_HALF_M + VEHICLE_LENGTH_M;
    let values = [av_gap_m, hv_in_m, hv.speed_mps, hv.acceleration_mps2];
    if !values.iter().all(|v| v.is_finite()) {
        return None;
    }
    // A human's braking is not counted on: it may change its mind and go.
    let at = |d: f64| {
        time_to_point(
            d,
            hv.speed_mps,
            hv.acceleration_mps2.max(0.0),
            config.hv_speed_limit_mps,
        )
    };
    let enter = at(hv_in_m);
    let leave = at(hv_out_m);
    let window = if enter >= TTCP_NEVER_S {
        (f64::INFINITY, f64::INFINITY)
    } else {
        // A human that would stop inside the zone occupies it indefinitely.
        let leave = if leave >= TTCP_NEVER_S {
            f64::INFINITY
        } else {
            leave
        };
        (enter - config.margin_s, leave + config.margin_s)
    };
    Some(Zone {
        av_gap_m,
        av_clear_m,
        hv_window_s: window,
    })
}

/// Whether the AV driving from speed `v` with acceleration `a` overlaps the human's window.
fn overlaps(zone: &Zone, v: f64, a: f64, config: &GuardConfig) -> bool {
    let enter = time_to_point(zone.av_gap_m, v, a, config.av_speed_limit_mps);
    if enter >= TTCP_NEVER_S {
        return false;
    }
    let leave = time_to_point(zone.av_clear_m, v, a, config.av_speed_limit_mps);
    enter < zone.hv_window_s.1 && zone.hv_window_s.0 < leave
}

/// Whether braking can wait a step: the AV drives (above the waiting speed) and could still
/// stop comfortably before every conflict zone it has not left, one step from now (the guard's
/// "defer braking" test, stricter: a zone the AV is in counts as one it must decide at). The
/// Actor's rule when its memory is silent. `false` when any conflict's data is unusable.
pub fn braking_can_wait(scene: &SceneFrame, config: &GuardConfig) -> bool {
    let v = scene.ego.speed_mps;
    let (Ok(others), Ok(conflicts)) = (scene.others(), scene.conflicts()) else {
        return false;
    };
    if !v.is_finite() || v < config.waiting_speed_mps {
        return false;
    }
    active_zones(others, conflicts, config).all(|z| {
        z.is_some_and(|z| z.av_clear_m <= 0.0 || (z.av_gap_m > 0.0 && !must_decide(&z, v, config)))
    })
}

/// The zone of each human with an active conflict (`None` where its data is unusable).
fn active_zones<'a>(
    others: &'a [VehicleState],
    conflicts: &'a [ConflictData],
    config: &'a GuardConfig,
) -> impl Iterator<Item = Option<Zone>> + 'a {
    others
        .iter()
        .zip(conflicts)
        .filter(|(_, c)| c.kind().is_ok_and(|k| k != ConflictKind::None))
        .map(|(hv, c)| zone_of(hv, c, config))
}

/// The last step at which a comfortable stop before `zone` is still possible, at `speed_mps`.
fn must_decide(zone: &Zone, speed_mps: f64, config: &GuardConfig) -> bool {
    zone.av_gap_m
        <= stopping_distance_m(speed_mps, config.comfortable_braking_mps2)
            + config.stop_buffer_m
            + speed_mps * config.step_s
}

fn stopping_distance_m(speed_mps: f64, braking_mps2: f64) -> f64 {
    speed_mps * speed_mps / (2.0 * braking_mps2)
}

/// The action to send: `action` unless the guard overrides it (and why).
pub fn guard(
    scene: &SceneFrame,
    action: MetaAction,
    config: &GuardConfig,
) -> (MetaAction, Option<GuardOverride>) {
    let v = scene.ego.speed_mps;
    if !v.is_finite() {
        return (action, None);
    }
    let (Ok(others), Ok(conflicts)) = (scene.others(), scene.conflicts()) else {
        return (action, None);
    };
    // Recomputed per use rather than collected: the guard runs on every Actor tick and
    // allocates nothing.
    let zones = || active_zones(others, conflicts, config);
    // Any unusable conflict: leave the action alone rather than reason from half the picture.
    if zones().any(|z| z.is_none()) {
        return (action, None);
    }
    let ahead = || zones().flatten().filter(|z| z.av_gap_m > 0.0);
    let hard_braking = -MetaAction::Slower.acceleration_mps2();
    match action {
        MetaAction::Slower => {
            if v < config.waiting_speed_mps {
                let go = MetaAction::Faster.acceleration_mps2();
                if ahead().all(|z| !overlaps(&z, v, go, config)) {
                    return (MetaAction::Faster, Some(GuardOverride::Go));
                }
                return (action, None);
            }
            if ahead().all(|z| !must_decide(&z, v, config)) {
                return (MetaAction::Idle, Some(GuardOverride::DeferBraking));
            }
            (action, None)
        }
        MetaAction::Idle | MetaAction::Faster => {
            let a = action.acceleration_mps2();
            let next_v = (v + a * config.step_s).min(config.av_speed_limit_mps);
            let yield_to = ahead().any(|z| {
                overlaps(&z, v, a, config)
                    && z.av_gap_m > stopping_distance_m(v, hard_braking)
                    && must_decide(&z, next_v, config)
            });
            if yield_to {
                return (MetaAction::Slower, Some(GuardOverride::Yield));
            }
            (action, None)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::{ConflictData, ScenarioKind, VehicleRole, VehicleState};

    /// The AV at `av_gap` metres from the conflict point at `av_v`; one human likewise.
    fn scene(av_d: f64, av_v: f64, hv_d: f64, hv_v: f64, hv_a: f64) -> SceneFrame {
        let mut ego = VehicleState::new(100, VehicleRole::Av, "n2-straight");
        ego.speed_mps = av_v;
        let mut scene = SceneFrame::new(ScenarioKind::Intersection, ego);
        let mut hv = VehicleState::new(101, VehicleRole::Hv, "e2-straight");
        hv.speed_mps = hv_v;
        hv.acceleration_mps2 = hv_a;
        let mut conflict = ConflictData::none(101);
        conflict.set_kind(ConflictKind::Crossing);
        conflict.ego_distance_to_conflict_m = av_d;
        conflict.other_distance_to_conflict_m = hv_d;
        scene.push_other(hv, conflict).expect("room");
        scene
    }

    fn decide(s: &SceneFrame, a: MetaAction) -> (MetaAction, Option<GuardOverride>) {
        guard(s, a, &GuardConfig::default())
    }

    #[test]
    fn braking_waits_only_while_a_comfortable_stop_stays_possible_outside_the_zone() {
        let config = GuardConfig::default();
        // 40 m away at 8 m/s: a comfortable stop needs 16 m.
        assert!(braking_can_wait(&scene(40.0, 8.0, 30.0, 8.0, 0.0), &config));
        // 20 m away at 8 m/s: this is the step to brake.
        assert!(!braking_can_wait(
            &scene(20.0, 8.0, 18.0, 8.0, 0.0),
            &config
        ));
        // Crawling far away: nothing to defer (keeping a crawl is not driving on).
        assert!(!braking_can_wait(
            &scene(40.0, 0.5, 30.0, 8.0, 0.0),
            &config
        ));
        // Inside the zone (not yet left): a decision, not a deferral.
        assert!(!braking_can_wait(&scene(1.0, 3.0, 10.0, 8.0, 0.0), &config));
        // Past the zone: it no longer counts.
        let past = -(CONFLICT_ZONE_HALF_M + VEHICLE_LENGTH_M + 1.0);
        assert!(braking_can_wait(&scene(past, 3.0, 10.0, 8.0, 0.0), &config));
        // Unusable conflict data: never a reason to keep going.
        assert!(!braking_can_wait(
            &scene(f64::NAN, 8.0, 30.0, 8.0, 0.0),
            &config
        ));
    }

    #[test]
    fn early_braking_is_deferred_and_late_braking_kept() {
        // 40 m away at 8 m/s: a comfortable stop needs 16 m, so braking can wait.
        let far = scene(40.0, 8.0, 30.0, 8.0, 0.0);
        assert_eq!(
            decide(&far, MetaAction::Slower),
            (MetaAction::Idle, Some(GuardOverride::DeferBraking))
        );
        let near = scene(20.0, 8.0, 18.0, 8.0, 0.0);
        assert_eq!(
            decide(&near, MetaAction::Slower),
            (MetaAction::Slower, None)
        );
    }

    #[test]
    fn entering_an_occupied_zone_is_refused_while_a_stop_is_possible() {
        // Both arrive in about 2.5 s: the AV must not go on.
        let clash = scene(21.0, 8.0, 20.0, 8.0, 0.0);
        assert_eq!(
            decide(&clash, MetaAction::Faster),
            (MetaAction::Slower, Some(GuardOverride::Yield))
        );
        // A braking human may still go: its braking is not counted on.
        let braking = scene(21.0, 8.0, 20.0, 6.0, -4.0);
        assert_eq!(
            decide(&braking, MetaAction::Faster),
            (MetaAction::Slower, Some(GuardOverride::Yield))
        );
        // A slow human far from its line: the AV is long through when it arrives.
        let slow = scene(21.0, 8.0, 40.0, 2.0, 0.0);
        assert_eq!(
            decide(&slow, MetaAction::Faster),
            (MetaAction::Faster, None)
        );
        // Too close to stop: braking in the zone is worse than clearing it.
        let committed = scene(6.0, 8.0, 8.0, 8.0, 0.0);
        assert_eq!(
            decide(&committed, MetaAction::Faster),
            (MetaAction::Faster, None)
        );
    }

    #[test]
    fn a_waiting_av_drives_off_when_the_way_is_clear_and_only_then() {
        let human_stopped = scene(4.0, 0.0, 10.0, 0.0, 0.0);
        assert_eq!(
            decide(&human_stopped, MetaAction::Slower),
            (MetaAction::Faster, Some(GuardOverride::Go))
        );
        let human_coming = scene(4.0, 0.0, 10.0, 8.0, 0.0);
        assert_eq!(
            decide(&human_coming, MetaAction::Slower),
            (MetaAction::Slower, None)
        );
    }

    #[test]
    fn corrupt_data_changes_nothing() {
        let mut s = scene(40.0, 8.0, 20.0, f64::NAN, 0.0);
        assert_eq!(decide(&s, MetaAction::Faster), (MetaAction::Faster, None));
        // Not even the deferral of braking: half a picture is no reason to keep the speed.
        assert_eq!(decide(&s, MetaAction::Slower), (MetaAction::Slower, None));
        s.ego.speed_mps = f64::NAN;
        assert_eq!(decide(&s, MetaAction::Slower), (MetaAction::Slower, None));
    }
}
