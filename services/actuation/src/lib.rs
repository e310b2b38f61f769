//! `ar-actuation`: commands to bounded, jerk-limited throttle and brake, and the eHMI.
//!
//! - input: `command` (wakes it), `verdict` (the eHMI text), `scene` (the ego speed)
//! - output: `actuation`, on every fresh command and at `actuation.rate_hz` in between
//!
//! Without a fresh command for `actuation.command_deadline_ms` it brakes to a controlled stop
//! (status `stale_command_braking`, then `safe_stop`) and shows that it is stopping.

use ipc_schema::{
    ActorCommand, ActuationState, ActuationStatus, EhmiText, HopStage, MetaAction, ReasonerVerdict,
    SceneFrame, monotonic_ns,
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
}

impl Controller {
    pub fn new(limits: ActuationSection) -> Self {
        Self {
            limits,
            applied_mps2: 0.0,
        }
    }

    /// The acceleration to apply now, `dt_s` after the last output: the target (the command's
    /// acceleration, or the fail-safe deceleration when `command` is `None`), clamped to the
    /// vehicle's limits, approached no faster than the jerk limit.
    pub fn step(
        &mut self,
        command_mps2: Option<f64>,
        ego_speed_mps: f64,
        dt_s: f64,
    ) -> (f64, ActuationStatus) {
        let l = &self.limits;
        let (target, status) = match command_mps2 {
            Some(a) if a.is_finite() => (
                a.clamp(-l.max_decel_mps2, l.max_accel_mps2),
                ActuationStatus::Nominal,
            ),
            // A non-finite command is no command.
            Some(_) | None if ego_speed_mps <= STOPPED_MPS => (0.0, ActuationStatus::SafeStop),
            Some(_) | None => (
                -l.safe_stop_decel_mps2,
                ActuationStatus::StaleCommandBraking,
            ),
        };
        let max_change = l.max_jerk_mps3 * dt_s.clamp(0.0, 0.1);
        self.applied_mps2 += (target - self.applied_mps2).clamp(-max_change, max_change);
        if status == ActuationStatus::SafeStop {
            // Standing: hold the brake rather than creep.
            self.applied_mps2 = self.applied_mps2.min(0.0);
        }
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

// Kept whole: the service's event loop: its inputs, state and outputs are named in one place.
pub fn run(config: &StackConfig) -> Result<(), ServiceError> {
    stack::service::set_realtime("actuation", config.scheduling.actuation);
    let ipc = Ipc::open("ar-actuation", &config.ipc_settings())?;
    let commands = ipc.subscriber::<ActorCommand>()?;
    let verdicts = ipc.reader::<ReasonerVerdict>()?;
    let scenes = ipc.reader::<SceneFrame>()?;
    let mut outputs = ipc.publisher::<ActuationState>()?;
    let limits = config.actuation.clone();
    let deadline = Duration::from_millis(limits.command_deadline_ms);
    let period = Duration::from_secs_f64(1.0 / limits.rate_hz);
    let mut controller = Controller::new(limits);
    let mut supervision = Supervision::new("actuation");
    supervision.ready(&format!("deadline {} ms", deadline.as_millis()));
    let mut last_command: Option<(ActorCommand, Instant)> = None;
    let mut verdict: Option<ReasonerVerdict> = None;
    let mut ego_speed_mps = 0.0;
    let mut last_output = Instant::now();
    let mut stale_since: Option<Instant> = None;
    let (mut published, mut stale_episodes) = (0u64, 0u64);
    let mut status = ActuationStatus::SafeStop;
    while !ipc.termination_requested() {
        let remaining = period.saturating_sub(last_output.elapsed());
        let woken = commands.wait(remaining)?;
        if let Some(v) = verdicts.latest()? {
            verdict = Some(v);
        }
        if let Some(s) = scenes.latest()? {
            ego_speed_mps = s.ego.speed_mps;
        }
        let received_ns = monotonic_ns();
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
        let (applied, new_status) =
            controller.step(current.map(|c| c.acceleration_mps2), ego_speed_mps, dt_s);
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
        outputs.send(out)?;
        published += 1;
        last_output = Instant::now();
        if supervision.tick() {
            let why = stale_since.map_or_else(String::new, |t| {
                format!(", commands stale for {:.1} s", t.elapsed().as_secs_f64())
            });
            supervision.status(&format!(
                "{status}, {applied:+.2} m/s2, eHMI \"{}\"{why}; {published} outputs, {stale_episodes} fail-safe stops",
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
        let (a, s) = c.step(Some(50.0), 5.0, 0.01);
        assert_eq!(s, ActuationStatus::Nominal);
        assert!((a - 0.4).abs() < 1e-9, "40 m/s3 over 10 ms: {a}");
        for _ in 0..100 {
            c.step(Some(50.0), 5.0, 0.01);
        }
        let (a, _) = c.step(Some(50.0), 5.0, 0.01);
        assert!(
            (a - 2.0).abs() < 1e-9,
            "clamped to the max acceleration: {a}"
        );
    }

    #[test]
    fn without_commands_it_brakes_then_holds() {
        let mut c = Controller::new(ActuationSection::default());
        let (_, s) = c.step(None, 5.0, 0.01);
        assert_eq!(s, ActuationStatus::StaleCommandBraking);
        let mut a = 0.0;
        for _ in 0..20 {
            a = c.step(None, 5.0, 0.01).0;
        }
        assert!((a + 3.0).abs() < 1e-9, "controlled stop at 3 m/s2: {a}");
        let (a, s) = c.step(None, 0.0, 0.01);
        assert_eq!(s, ActuationStatus::SafeStop);
        assert!(a <= 0.0);
        let (_, s) = c.step(Some(f64::NAN), 5.0, 0.01);
        assert_eq!(s, ActuationStatus::StaleCommandBraking, "NaN is no command");
    }
}
