//! `ar-actuation`: commands to bounded, jerk-limited throttle and brake, and the eHMI.
//!
//! - input: `command` (wakes it), `verdict` (the eHMI text), `scene` (the ego speed)
//! - output: `actuation`, on every fresh command and at `actuation.rate_hz` in between;
//!   `actuation_heartbeat` with every output, from the same loop (a hung loop stops beating)
//!
//! Without a fresh command for `actuation.command_deadline_ms` it brakes to a controlled stop
//! (status `stale_command_braking`, then `safe_stop`) and shows that it is stopping: never
//! less braking than the last command asked for, and the brake held once the car stands. A
//! failed send is logged and counted, never the end of the controller.

use ipc_schema::{
    ActorCommand, ActuationHeartbeat, ActuationState, ActuationStatus, EhmiText, HopStage,
    MetaAction, ReasonerVerdict, SceneFrame, monotonic_ns,
};
use stack::config::{ActuationSection, StackConfig};
use stack::ipc::Ipc;
use stack::service::{ServiceError, Supervision};
use std::time::{Duration, Instant};

/// Ego speed below which a fail-safe stop is complete.
const STOPPED_MPS: f64 = 0.05;
/// What the display says during a fail-safe stop.
pub const STOPPING_MESSAGE: &str = "Stopping";

/// What the display shows while following `action`: the Reasoner's message when its verdict
/// recommends the very action the car is executing, else the plain message for that action.
/// The display must never announce "I will go first" while the car slows down (the Actor
/// and the Reasoner can disagree: the Actor acts on memory, the Reasoner is seconds late).
pub fn display_for(verdict: Option<&ReasonerVerdict>, action: Option<MetaAction>) -> EhmiText {
    match (verdict, action) {
        (Some(v), Some(a)) if v.av_action().ok() == Some(a) => v.ehmi,
        (_, Some(a)) => EhmiText::new(a.rule_message()),
        (Some(v), None) => v.ehmi,
        (None, None) => EhmiText::empty(),
    }
}

/// The controller, free of I/O so it can be tested on its own.
#[derive(Clone, Debug)]
pub struct Controller {
    limits: ActuationSection,
    applied_mps2: f64,
    /// The last fresh command's target: a fail-safe stop never brakes less than it.
    last_commanded_mps2: f64,
    /// The ego speed: the scene's when one is fresh, else dead-reckoned from the last one
    /// under what is applied (a dead perception's speed would stay frozen).
    ego_speed_mps: f64,
}

impl Controller {
    pub fn new(limits: ActuationSection) -> Self {
        Self {
            limits,
            applied_mps2: 0.0,
            last_commanded_mps2: 0.0,
            ego_speed_mps: 0.0,
        }
    }

    /// The acceleration to apply now, `dt_s` after the last output. With a fresh command:
    /// its acceleration clamped to the vehicle's limits, approached no faster than the jerk
    /// limit. Without one (`None`, or a non-finite value): the throttle is released at once
    /// and the brake applied, at the jerk limit, to the harder of the fail-safe deceleration
    /// and the last command's; braking is never reduced, so the vehicle stays held once it
    /// stands. `scene_speed_mps` is the ego speed of a fresh scene, `None` without one.
    pub fn step(
        &mut self,
        command_mps2: Option<f64>,
        scene_speed_mps: Option<f64>,
        dt_s: f64,
    ) -> (f64, ActuationStatus) {
        let dt_s = dt_s.clamp(0.0, 0.1);
        self.ego_speed_mps = match scene_speed_mps {
            Some(v) if v.is_finite() => v.max(0.0),
            _ => (self.ego_speed_mps + self.applied_mps2 * dt_s).max(0.0),
        };
        let l = &self.limits;
        let max_change = l.max_jerk_mps3 * dt_s;
        let status = match command_mps2 {
            Some(a) if a.is_finite() => {
                let target = a.clamp(-l.max_decel_mps2, l.max_accel_mps2);
                self.last_commanded_mps2 = target;
                self.applied_mps2 += (target - self.applied_mps2).clamp(-max_change, max_change);
                ActuationStatus::Nominal
            }
            // A non-finite command is no command.
            Some(_) | None => {
                let target = (-l.safe_stop_decel_mps2).min(self.last_commanded_mps2);
                let released = self.applied_mps2.min(0.0);
                self.applied_mps2 = released.min((released - max_change).max(target));
                if self.ego_speed_mps <= STOPPED_MPS {
                    ActuationStatus::SafeStop
                } else {
                    ActuationStatus::StaleCommandBraking
                }
            }
        };
        (self.applied_mps2, status)
    }

    /// Throttle and brake fractions of an acceleration.
    pub fn pedals(&self, applied_mps2: f64) -> (f64, f64) {
        (
            (applied_mps2.max(0.0) / self.limits.max_accel_mps2).min(1.0),
            ((-applied_mps2).max(0.0) / self.limits.max_decel_mps2).min(1.0),
        )
    }
}

/// Sends `value`, or logs (once a second at most) and counts why it could not: a full or
/// broken topic must not stop the controller, which keeps braking the vehicle.
fn send_or_count<T: stack::ipc::Topic>(
    outbox: &mut stack::ipc::Outbox<T>,
    value: T,
    failed: &mut u64,
    last_logged: &mut Option<Instant>,
) {
    if let Err(e) = outbox.send(value) {
        *failed += 1;
        if last_logged.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
            tracing::error!("{e} ({failed} sends failed so far)");
            *last_logged = Some(Instant::now());
        }
    }
}

/// The ego speed of a scene whose ego measurement is at most `max_age` old.
fn fresh_ego_speed(scene: &SceneFrame, now_ns: u64, max_age: Duration) -> Option<f64> {
    let age_ns = scene.ego.data_age_ns(now_ns).unwrap_or(0);
    (age_ns <= max_age.as_nanos() as u64).then_some(scene.ego.speed_mps)
}

// Kept whole: the service's event loop: its inputs, state and outputs are named in one place.
pub fn run(config: &StackConfig) -> Result<(), ServiceError> {
    stack::service::set_realtime("actuation", config.scheduling.actuation);
    let ipc = Ipc::open("ar-actuation", &config.ipc_settings())?;
    let commands = ipc.subscriber::<ActorCommand>()?;
    let verdicts = ipc.reader::<ReasonerVerdict>()?;
    let scenes = ipc.reader::<SceneFrame>()?;
    let mut outputs = ipc.publisher::<ActuationState>()?;
    let mut heartbeats = ipc.publisher::<ActuationHeartbeat>()?;
    let limits = config.actuation.clone();
    let deadline = Duration::from_millis(limits.command_deadline_ms);
    let period = config.actuation.period();
    let mut controller = Controller::new(limits);
    let mut supervision = Supervision::new("actuation");
    supervision.ready(&format!("deadline {} ms", deadline.as_millis()));
    let mut last_command: Option<(ActorCommand, Instant)> = None;
    let mut verdict: Option<ReasonerVerdict> = None;
    let mut scene_speed_mps: Option<f64> = None;
    let mut last_output = Instant::now();
    let mut stale_since: Option<Instant> = None;
    let (mut published, mut stale_episodes, mut failed_sends) = (0u64, 0u64, 0u64);
    let mut last_send_error_log = None;
    let mut status = ActuationStatus::SafeStop;
    while !ipc.termination_requested() {
        let remaining = period.saturating_sub(last_output.elapsed());
        let woken = commands.wait(remaining)?;
        if let Some(v) = verdicts.latest()? {
            verdict = Some(v);
        }
        let received_ns = monotonic_ns();
        if let Some(s) = scenes.latest()? {
            scene_speed_mps = fresh_ego_speed(&s, received_ns, deadline);
        }
        let fresh = if woken { commands.latest()? } else { None };
        let new_command = fresh.is_some();
        if let Some(c) = fresh {
            last_command = Some((c, Instant::now()));
        }
        if !new_command && last_output.elapsed() < period {
            continue;
        }
        let current = last_command
            .as_ref()
            .filter(|(_, at)| at.elapsed() <= deadline)
            .map(|(c, _)| c);
        let dt_s = last_output.elapsed().as_secs_f64();
        let (applied, new_status) = controller.step(
            current.map(|c| c.acceleration_mps2),
            scene_speed_mps.take(),
            dt_s,
        );
        if new_status != ActuationStatus::Nominal && status == ActuationStatus::Nominal {
            stale_episodes += 1;
            stale_since = Some(Instant::now());
            tracing::warn!(
                "no fresh command for {} ms: braking to a controlled stop",
                deadline.as_millis()
            );
        } else if new_status == ActuationStatus::Nominal && status != ActuationStatus::Nominal {
            stale_since = None;
        }
        status = new_status;
        let mut out = ActuationState::new(current.map_or(0, |c| c.header.sequence), status);
        out.applied_acceleration_mps2 = applied;
        (out.throttle_fraction, out.brake_fraction) = controller.pedals(applied);
        out.ehmi = if status == ActuationStatus::Nominal {
            display_for(verdict.as_ref(), current.and_then(|c| c.meta_action().ok()))
        } else {
            EhmiText::new(STOPPING_MESSAGE)
        };
        if new_command && let Some(c) = current {
            out.header.continue_from(
                &c.header,
                (HopStage::ActuationReceived, received_ns),
                HopStage::ActuationPublished,
            );
        } else {
            out.header.stamp_ns = received_ns;
        }
        send_or_count(
            &mut outputs,
            out,
            &mut failed_sends,
            &mut last_send_error_log,
        );
        let mut beat = ActuationHeartbeat::new(status, period.as_nanos() as u64);
        beat.header.stamp_ns = monotonic_ns();
        send_or_count(
            &mut heartbeats,
            beat,
            &mut failed_sends,
            &mut last_send_error_log,
        );
        published += 1;
        last_output = Instant::now();
        if supervision.tick() {
            let why = stale_since.map_or_else(String::new, |t| {
                format!(", commands stale for {:.1} s", t.elapsed().as_secs_f64())
            });
            supervision.status(&format!(
                "{status}, {applied:+.2} m/s2, eHMI \"{}\"{why}; {published} outputs, {stale_episodes} fail-safe stops, {failed_sends} failed sends",
                out.ehmi.as_str().unwrap_or("?")
            ));
        }
    }
    supervision.stopping();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::{DrivingStyle, HvIntent};

    #[test]
    fn the_display_never_contradicts_the_action() {
        let go_first = ReasonerVerdict::new(
            1,
            101,
            HvIntent::Yield,
            DrivingStyle::Conservative,
            MetaAction::Faster,
            "Thank you, I will go first",
        );
        let shown = |action| display_for(Some(&go_first), Some(action));
        assert_eq!(
            shown(MetaAction::Faster).as_str(),
            Ok("Thank you, I will go first")
        );
        assert_eq!(
            shown(MetaAction::Slower).as_str(),
            Ok("I am slowing down, you go first")
        );
        assert_eq!(
            display_for(None, Some(MetaAction::Idle)).as_str(),
            Ok("I am keeping my speed")
        );
    }

    #[test]
    fn commands_are_clamped_and_jerk_limited() {
        let mut c = Controller::new(ActuationSection::default());
        let (a, s) = c.step(Some(50.0), Some(5.0), 0.01);
        assert_eq!(s, ActuationStatus::Nominal);
        assert!((a - 0.4).abs() < 1e-9, "40 m/s3 over 10 ms: {a}");
        for _ in 0..100 {
            c.step(Some(50.0), Some(5.0), 0.01);
        }
        let (a, _) = c.step(Some(50.0), Some(5.0), 0.01);
        assert!(
            (a - 2.0).abs() < 1e-9,
            "clamped to the max acceleration: {a}"
        );
    }

    #[test]
    fn without_commands_it_cuts_the_throttle_brakes_then_holds() {
        let mut c = Controller::new(ActuationSection::default());
        for _ in 0..50 {
            c.step(Some(2.0), Some(5.0), 0.01);
        }
        let (a, s) = c.step(None, Some(5.0), 0.01);
        assert_eq!(s, ActuationStatus::StaleCommandBraking);
        assert!(a <= 0.0, "no throttle once commands stop: {a}");
        let mut a = 0.0;
        for _ in 0..20 {
            a = c.step(None, Some(5.0), 0.01).0;
        }
        assert!((a + 3.0).abs() < 1e-9, "controlled stop at 3 m/s2: {a}");
        let (held, s) = c.step(None, Some(0.0), 0.01);
        assert_eq!(s, ActuationStatus::SafeStop);
        assert!(
            (held + 3.0).abs() < 1e-9,
            "the brake stays on at standstill: {held}"
        );
        let (_, s) = c.step(Some(f64::NAN), Some(5.0), 0.01);
        assert_eq!(s, ActuationStatus::StaleCommandBraking, "NaN is no command");
    }

    #[test]
    fn a_frozen_scene_speed_does_not_keep_it_from_standing() {
        let mut c = Controller::new(ActuationSection::default());
        c.step(Some(0.0), Some(3.0), 0.01);
        // Perception died: no fresh speed; 3 m/s under 3 m/s2 stands within about a second.
        let standing = (0..200)
            .map(|_| c.step(None, None, 0.01).1)
            .position(|s| s == ActuationStatus::SafeStop);
        assert!(
            standing.is_some_and(|step| (100..=115).contains(&step)),
            "dead-reckoned to a stop at step {standing:?}"
        );
    }

    use proptest::prelude::*;

    proptest! {
        /// After commands stop: never less braking than the last command or the fail-safe
        /// asked for (once the jerk limit allows), never any throttle, braking never
        /// reduced, and the brake still on once the car stands.
        #[test]
        fn after_commands_stop_it_never_brakes_less_and_holds(
            commands in proptest::collection::vec(-8.0f64..4.0, 1..40),
            dts in proptest::collection::vec(0.001f64..0.05, 1..300),
            speed_mps in 0.0f64..15.0,
            perception_alive in any::<bool>(),
        ) {
            let limits = ActuationSection::default();
            let mut c = Controller::new(limits.clone());
            for a in &commands {
                c.step(Some(*a), Some(speed_mps), 0.01);
            }
            let last = commands[commands.len() - 1].clamp(-limits.max_decel_mps2, limits.max_accel_mps2);
            let wanted = (-limits.safe_stop_decel_mps2).min(last);
            let mut previous = f64::INFINITY;
            let mut elapsed_s = 0.0;
            let mut speed = speed_mps;
            for dt in &dts {
                speed = (speed - 3.0 * dt).max(0.0);
                let seen = perception_alive.then_some(speed);
                let (applied, status) = c.step(None, seen, *dt);
                elapsed_s += dt;
                prop_assert!(status != ActuationStatus::Nominal);
                prop_assert!(applied <= 0.0, "throttle {applied} after commands stopped");
                prop_assert!(applied <= previous + 1e-12, "braking reduced: {previous} -> {applied}");
                // The jerk limit reaches any braking from 0 within max_decel / max_jerk.
                if elapsed_s > limits.max_decel_mps2 / limits.max_jerk_mps3 + 0.1 {
                    prop_assert!(applied <= wanted + 1e-9, "{applied} brakes less than {wanted}");
                }
                if status == ActuationStatus::SafeStop {
                    prop_assert!(applied < 0.0, "released at standstill");
                }
                previous = applied;
            }
        }
    }
}
