//! Longitudinal motion along a route, time to conflict point, car following.

use ipc_schema::TTCP_NEVER_S;

pub const VEHICLE_LENGTH_M: f64 = 4.0;
pub const VEHICLE_WIDTH_M: f64 = 2.0;
/// Half-length of the conflict zone around a conflict point, along each route: a vehicle
/// occupies the zone while its footprint can overlap a vehicle crossing at the point
/// (half its length plus half the other's width).
pub const CONFLICT_ZONE_HALF_M: f64 = 0.5 * VEHICLE_LENGTH_M + 0.5 * VEHICLE_WIDTH_M;
/// Below this speed a vehicle counts as stopped (the reference's "speed <= 0.2 m/s").
pub const STOPPED_SPEED_MPS: f64 = 0.2;

/// PETs below this count as risky (reported next to the paper's dangerous rate).
pub const RISKY_PET_S: f64 = 1.5;

/// One explicit Euler step of the longitudinal state, speed kept in [0, v_max].
/// Returns the acceleration actually realised.
pub fn advance(s: &mut f64, v: &mut f64, accel_mps2: f64, v_max_mps: f64, dt_s: f64) -> f64 {
    let v0 = *v;
    let v1 = (v0 + accel_mps2 * dt_s).clamp(0.0, v_max_mps.max(v0));
    // Trapezoid: exact for constant acceleration, and for a stop within the step it never
    // drives backwards.
    *s += 0.5 * (v0 + v1) * dt_s;
    *v = v1;
    (v1 - v0) / dt_s
}

/// The acceleration a vehicle at `speed_mps` realises over one step when told `accel_mps2`
/// (what [`advance`] returns, without moving anything).
pub fn realised_accel_mps2(speed_mps: f64, accel_mps2: f64, v_max_mps: f64, dt_s: f64) -> f64 {
    let (mut s_m, mut v) = (0.0, speed_mps);
    advance(&mut s_m, &mut v, accel_mps2, v_max_mps, dt_s)
}

/// Time to drive `distance_m` from speed `v` with constant acceleration `a`, saturating at
/// `v_max`. A vehicle that stops short never arrives: [`TTCP_NEVER_S`].
pub fn time_to_point(distance_m: f64, v: f64, a: f64, v_max: f64) -> f64 {
    if distance_m <= 0.0 {
        return 0.0;
    }
    let v = v.max(0.0);
    let t = if a > 1e-9 {
        let v_max = v_max.max(v);
        let t_sat = (v_max - v) / a;
        let d_sat = v * t_sat + 0.5 * a * t_sat * t_sat;
        if d_sat >= distance_m {
            (-v + (v * v + 2.0 * a * distance_m).sqrt()) / a
        } else if v_max > 0.0 {
            t_sat + (distance_m - d_sat) / v_max
        } else {
            TTCP_NEVER_S
        }
    } else if a < -1e-9 {
        let stopping = v * v / (-2.0 * a);
        if stopping < distance_m {
            TTCP_NEVER_S
        } else {
            (-v + (v * v + 2.0 * a * distance_m).max(0.0).sqrt()) / a
        }
    } else if v > 1e-9 {
        distance_m / v
    } else {
        TTCP_NEVER_S
    };
    t.min(TTCP_NEVER_S)
}

/// Intelligent Driver Model parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IdmParams {
    pub desired_speed_mps: f64,
    pub time_headway_s: f64,
    pub min_gap_m: f64,
    pub max_accel_mps2: f64,
    pub comfortable_decel_mps2: f64,
    pub max_decel_mps2: f64,
}

impl IdmParams {
    /// The reference AV controller's parameters (s0 = 2 m, T = 2 s, a = 2, b = 2, a_min = -4),
    /// with the AV's 8 m/s speed limit as the desired speed.
    pub const REFERENCE_AV: IdmParams = IdmParams {
        desired_speed_mps: 8.0,
        time_headway_s: 2.0,
        min_gap_m: 2.0,
        max_accel_mps2: 2.0,
        comfortable_decel_mps2: 2.0,
        max_decel_mps2: 4.0,
    };

    /// How the simulator's humans follow a vehicle ahead in their lane (each with its own
    /// desired speed, and a mixed human with its own acceleration).
    pub const HUMAN_FOLLOWING: IdmParams = IdmParams {
        desired_speed_mps: 10.0,
        time_headway_s: 1.5,
        min_gap_m: 2.0,
        max_accel_mps2: 2.0,
        comfortable_decel_mps2: 2.0,
        max_decel_mps2: 4.0,
    };

    /// IDM acceleration; `leader` is (bumper-to-bumper gap, leader speed).
    pub fn accel(&self, v: f64, leader: Option<(f64, f64)>) -> f64 {
        let free = 1.0 - (v / self.desired_speed_mps.max(0.1)).powi(4);
        let interaction = match leader {
            Some((gap, v_leader)) => {
                let dv = v - v_leader;
                let desired_gap = self.min_gap_m
                    + (v * self.time_headway_s
                        + v * dv
                            / (2.0 * (self.max_accel_mps2 * self.comfortable_decel_mps2).sqrt()))
                    .max(0.0);
                (desired_gap / gap.max(0.1)).powi(2)
            }
            None => 0.0,
        };
        (self.max_accel_mps2 * (free - interaction))
            .clamp(-self.max_decel_mps2, self.max_accel_mps2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ttcp_cases() {
        // Constant speed.
        assert!((time_to_point(20.0, 5.0, 0.0, 8.0) - 4.0).abs() < 1e-12);
        // Accelerating from 4 m/s at 2 m/s^2 saturating at 8: 2 s and 12 m to saturate, then
        // 8 m at 8 m/s.
        assert!((time_to_point(20.0, 4.0, 2.0, 8.0) - 3.0).abs() < 1e-12);
        // Braking that stops short never arrives; braking that does not stop short arrives.
        assert_eq!(time_to_point(20.0, 8.0, -4.0, 8.0), TTCP_NEVER_S);
        let t = time_to_point(6.0, 8.0, -4.0, 8.0);
        assert!((8.0 * t - 2.0 * t * t - 6.0).abs() < 1e-9);
        // Standing still never arrives; already there is zero.
        assert_eq!(time_to_point(10.0, 0.0, 0.0, 8.0), TTCP_NEVER_S);
        assert_eq!(time_to_point(-1.0, 3.0, 0.0, 8.0), 0.0);
    }

    #[test]
    fn advance_clamps_speed() {
        let (mut s, mut v) = (0.0, 0.2);
        let a = advance(&mut s, &mut v, -4.0, 8.0, 0.1);
        assert_eq!(v, 0.0);
        assert!((a + 2.0).abs() < 1e-12);
        assert!((s - 0.01).abs() < 1e-12);
        let (mut s, mut v) = (0.0, 7.9);
        advance(&mut s, &mut v, 2.0, 8.0, 0.1);
        assert_eq!(v, 8.0);
    }

    #[test]
    fn idm_brakes_for_close_leader() {
        let idm = IdmParams::REFERENCE_AV;
        assert!(idm.accel(5.0, None) > 0.0);
        assert!(idm.accel(5.0, Some((3.0, 0.0))) <= -3.9);
        assert!(idm.accel(0.0, Some((50.0, 8.0))) > 1.9);
    }
}
