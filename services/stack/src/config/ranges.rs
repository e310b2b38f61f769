//! The range of every numeric key of the stack's configuration.

use super::{ConfigError, StackConfig};

/// `value` within `low..=high`, or an error naming `key`, the value and the range.
fn within(key: &'static str, value: f64, low: f64, high: f64) -> Result<(), ConfigError> {
    if value.is_finite() && (low..=high).contains(&value) {
        Ok(())
    } else {
        Err(ConfigError::Invalid {
            key,
            detail: format!("{value} is outside {low}..={high}"),
        })
    }
}

fn within_ms(key: &'static str, value: u64, low: u64, high: u64) -> Result<(), ConfigError> {
    if (low..=high).contains(&value) {
        Ok(())
    } else {
        Err(ConfigError::Invalid {
            key,
            detail: format!("{value} ms is outside {low}..={high} ms"),
        })
    }
}

/// One hour: no deadline or age of the stack is longer.
const MAX_MS: u64 = 3_600_000;

impl StackConfig {
    /// Every bounded number: rates and times whose extremes would overflow the arithmetic
    /// they reach (a rate of 1e-300 Hz is a period no `Duration` holds), and the vehicle's
    /// safety limits, capped at what a passenger car can do.
    // Kept whole: the table of every numeric key's range.
    pub(super) fn check_ranges(&self) -> Result<(), ConfigError> {
        let (p, r, ac, a, w) = (
            &self.perception,
            &self.reasoner,
            &self.actor,
            &self.actuation,
            &self.world,
        );
        within("perception.scene_rate_hz", p.scene_rate_hz, 1.0, 1_000.0)?;
        within(
            "perception.road_speed_limit_mps",
            p.road_speed_limit_mps,
            0.1,
            70.0,
        )?;
        within(
            "perception.ego_speed_limit_mps",
            p.ego_speed_limit_mps,
            0.1,
            70.0,
        )?;
        if !(64..=65_535).contains(&p.limits.max_datagram_bytes) {
            return Err(ConfigError::Invalid {
                key: "perception.limits.max_datagram_bytes",
                detail: format!(
                    "{} is outside 64..=65535 (under 64 fits no CAM)",
                    p.limits.max_datagram_bytes
                ),
            });
        }
        within_ms(
            "perception.limits.max_cam_age_ms",
            p.limits.max_cam_age_ms,
            1,
            30_000,
        )?;
        within_ms(
            "perception.limits.max_instruction_age_ms",
            p.limits.max_instruction_age_ms,
            1,
            MAX_MS,
        )?;
        within_ms(
            "perception.limits.clock_tolerance_ms",
            p.limits.clock_tolerance_ms,
            0,
            10_000,
        )?;
        for (key, per_s) in [
            (
                "perception.limits.max_datagrams_per_s",
                p.limits.max_datagrams_per_s,
            ),
            (
                "perception.limits.max_cams_per_station_per_s",
                p.limits.max_cams_per_station_per_s,
            ),
            (
                "perception.limits.max_instructions_per_station_per_s",
                p.limits.max_instructions_per_station_per_s,
            ),
            (
                "perception.limits.max_instructions_per_s",
                p.limits.max_instructions_per_s,
            ),
        ] {
            within(key, per_s, 0.01, 1e6)?;
        }
        within_ms("perception.track_timeout_ms", p.track_timeout_ms, 1, 60_000)?;
        within_ms("perception.words_max_age_ms", p.words_max_age_ms, 1, MAX_MS)?;
        within_ms("reasoner.observe_period_ms", r.observe_period_ms, 1, 60_000)?;
        within_ms("actor.max_scene_age_ms", ac.max_scene_age_ms, 1, 10_000)?;
        within_ms(
            "actor.max_opponent_age_ms",
            ac.max_opponent_age_ms,
            1,
            60_000,
        )?;
        within_ms("actor.verdict_timeout_ms", ac.verdict_timeout_ms, 1, MAX_MS)?;
        within_ms("actor.verdict_max_age_ms", ac.verdict_max_age_ms, 1, MAX_MS)?;
        within_ms(
            "actuation.command_deadline_ms",
            a.command_deadline_ms,
            1,
            10_000,
        )?;
        within_ms(
            "actuation.heartbeat_timeout_ms",
            a.heartbeat_timeout_ms,
            1,
            10_000,
        )?;
        within("actuation.rate_hz", a.rate_hz, 10.0, 1_000.0)?;
        within("actuation.max_accel_mps2", a.max_accel_mps2, 0.1, 5.0)?;
        within("actuation.max_decel_mps2", a.max_decel_mps2, 0.1, 10.0)?;
        within("actuation.max_jerk_mps3", a.max_jerk_mps3, 0.1, 1_000.0)?;
        within(
            "actuation.safe_stop_decel_mps2",
            a.safe_stop_decel_mps2,
            0.5,
            10.0,
        )?;
        within("world.speed", w.speed, 0.01, 100.0)?;
        within("world.start_timeout_s", w.start_timeout_s, 0.1, 86_400.0)?;
        within(
            "world.ecu_stop_decel_mps2",
            w.ecu_stop_decel_mps2,
            0.5,
            10.0,
        )?;
        if w.hvs > ipc_schema::MAX_OTHER_VEHICLES {
            return Err(ConfigError::Invalid {
                key: "world.hvs",
                detail: format!(
                    "{} humans do not fit a scene (at most {})",
                    w.hvs,
                    ipc_schema::MAX_OTHER_VEHICLES
                ),
            });
        }
        within("bridge.max_rate_hz", self.bridge.max_rate_hz, 0.1, 1_000.0)
    }
}
