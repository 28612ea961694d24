//! Error controller (paper eq. 13–15): along-track acceleration from the position error to the
//! virtual point, expressed in the vehicle frame.
//!
//! Sign convention (docs/decisions.md §1 leaves the paper's sign open): the error is e = T_trans·(P_u − P_v)
//! with x along the ground velocity, so dx > 0 means the vehicle is AHEAD of its virtual point.
//! The stabilising law is therefore a_h = −γ·dx/L: a vehicle behind (dx < 0) accelerates, one
//! ahead slows. A proportional law alone makes the along-track error an undamped oscillator
//! (d²dx/dt² = −(γ/L)·dx), so a relative-speed term with damping ratio ζ is added:
//! a_h = −(γ/L)·dx − 2ζ·√(γ/L)·(v − v_vp,x). ζ = 0 is the paper's pure law.
use crate::core::config::Problems;
use crate::core::geometry::Vec2;
use serde::{Deserialize, Serialize};

/// `[error_feedback]`: the along-track error controller (eq. 13–15) and its speed envelope.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ErrorFeedbackParams {
    /// γ of eq. 15 (dimensionless, scales dx/L into m/s²). 0 switches the error controller off.
    pub gamma: f64,
    /// ζ of the relative-speed term; 0 is the paper's pure proportional law.
    pub damping_ratio: f64,
    /// Gain (1/s) that returns the airspeed to cruise while no moving virtual point is tracked.
    pub speed_hold_gain_per_s: f64,
    /// Commanded along-track acceleration is clamped to ±this.
    pub max_accel_mps2: f64,
    /// Lowest speed the controller commands (the speed envelope's lower edge), m/s.
    pub min_speed_mps: f64,
    /// Highest speed the controller commands (the envelope's upper edge), m/s.
    pub max_speed_mps: f64,
}

impl Default for ErrorFeedbackParams {
    fn default() -> Self {
        ErrorFeedbackParams {
            gamma: 1.0,
            damping_ratio: 0.7,
            speed_hold_gain_per_s: 0.2,
            max_accel_mps2: 2.0,
            min_speed_mps: 22.0,
            max_speed_mps: 40.0,
        }
    }
}

impl ErrorFeedbackParams {
    pub fn check(&self, key: &str, problems: &mut Problems) {
        problems.non_negative(&format!("{key}.gamma"), self.gamma);
        problems.non_negative(&format!("{key}.damping_ratio"), self.damping_ratio);
        problems.non_negative(
            &format!("{key}.speed_hold_gain_per_s"),
            self.speed_hold_gain_per_s,
        );
        use crate::core::config::limits::{ACCELERATION, SPEED};
        problems.positive(&format!("{key}.max_accel_mps2"), self.max_accel_mps2);
        problems.at_most(
            &format!("{key}.max_accel_mps2"),
            self.max_accel_mps2,
            ACCELERATION,
        );
        problems.positive(&format!("{key}.min_speed_mps"), self.min_speed_mps);
        problems.positive(&format!("{key}.max_speed_mps"), self.max_speed_mps);
        problems.at_most(&format!("{key}.max_speed_mps"), self.max_speed_mps, SPEED);
        if self.min_speed_mps.is_finite()
            && self.max_speed_mps.is_finite()
            && self.min_speed_mps > self.max_speed_mps
        {
            problems.push(crate::core::config::Problem::error(
                format!("{key}.min_speed_mps"),
                self.min_speed_mps,
                format!(
                    "must not exceed {key}.max_speed_mps = {}",
                    self.max_speed_mps
                ),
            ));
        }
    }
}

/// A position and a ground velocity (of the vehicle, or of its virtual point).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    pub position: Vec2,
    pub velocity: Vec2,
}

/// Position error to the virtual point in the vehicle frame (eq. 13–14): (dx along the ground
/// velocity, dy to the left). dz = 0 at constant altitude.
pub fn vehicle_frame_error(
    position: &Vec2,
    ground_velocity: &Vec2,
    virtual_point: &Vec2,
) -> (f64, f64) {
    let speed = ground_velocity.norm();
    let x_axis = if speed > 0.0 {
        ground_velocity / speed
    } else {
        Vec2::new(1.0, 0.0)
    };
    let y_axis = Vec2::new(-x_axis.y, x_axis.x);
    let e = position - virtual_point;
    (e.dot(&x_axis), e.dot(&y_axis))
}

/// Along-track acceleration while tracking a moving virtual point (eq. 15 with damping).
pub fn track_accel(
    params: &ErrorFeedbackParams,
    lookahead_m: f64,
    vehicle: &Motion,
    airspeed_mps: f64,
    virtual_point: &Motion,
    dt_s: f64,
) -> f64 {
    let (position, ground_velocity) = (&vehicle.position, &vehicle.velocity);
    let (virtual_point, virtual_point_velocity) =
        (&virtual_point.position, &virtual_point.velocity);
    let (dx, _) = vehicle_frame_error(position, ground_velocity, virtual_point);
    let speed = ground_velocity.norm();
    let x_axis = if speed > 0.0 {
        ground_velocity / speed
    } else {
        Vec2::new(1.0, 0.0)
    };
    let stiffness = params.gamma / lookahead_m;
    let relative_speed = speed - virtual_point_velocity.dot(&x_axis);
    let raw = -stiffness * dx - 2.0 * params.damping_ratio * stiffness.sqrt() * relative_speed;
    // The error is closed in ground speed, but the envelope is the airframe's: airspeed (in a
    // tailwind the ground speed can sit above max_speed while the aircraft can still speed up).
    within_envelope(params, raw, airspeed_mps, dt_s)
}

/// Along-track acceleration that returns the speed to `cruise_mps` (no moving virtual point).
pub fn hold_speed_accel(
    params: &ErrorFeedbackParams,
    speed_mps: f64,
    cruise_mps: f64,
    dt_s: f64,
) -> f64 {
    within_envelope(
        params,
        -params.speed_hold_gain_per_s * (speed_mps - cruise_mps),
        speed_mps,
        dt_s,
    )
}

/// Clamps to ±max_accel and so that one step does not leave [min_speed, max_speed]; a vehicle
/// already outside the envelope is steered back into it as fast as the accel limit allows.
fn within_envelope(params: &ErrorFeedbackParams, accel: f64, speed_mps: f64, dt_s: f64) -> f64 {
    let limit = params.max_accel_mps2;
    let mut a = accel.clamp(-limit, limit);
    if speed_mps + a * dt_s > params.max_speed_mps {
        a = ((params.max_speed_mps - speed_mps) / dt_s).max(-limit);
    }
    if speed_mps + a * dt_s < params.min_speed_mps {
        a = ((params.min_speed_mps - speed_mps) / dt_s).min(limit);
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::{vec2, Vec2};

    /// Undamped demand of a vehicle at `vehicle_x` on the x axis whose virtual point is at
    /// `point_x`, both moving at `velocity` (L = 60 m, airspeed 30 m/s, ΔT = 1 s).
    fn undamped_on_x_axis(
        vehicle_x: f64,
        point_x: f64,
        velocity: Vec2,
    ) -> (f64, ErrorFeedbackParams) {
        let p = ErrorFeedbackParams {
            damping_ratio: 0.0,
            ..Default::default()
        };
        let at = |x: f64| Motion {
            position: vec2(x, 0.0),
            velocity,
        };
        let a = track_accel(&p, 60.0, &at(vehicle_x), 30.0, &at(point_x), 1.0);
        (a, p)
    }

    #[test]
    fn behind_accelerates_and_ahead_slows() {
        let v = vec2(30.0, 0.0);
        let (behind, _) = undamped_on_x_axis(0.0, 30.0, v);
        let (ahead, _) = undamped_on_x_axis(60.0, 30.0, v);
        assert!((behind - 0.5).abs() < 1e-12, "−γ·dx/L = 30/60");
        assert!((ahead + 0.5).abs() < 1e-12);
    }

    #[test]
    fn envelope_uses_airspeed_not_ground_speed() {
        // 40 m/s over the ground in a 10 m/s tailwind, 300 m behind: still room to speed up.
        let (a, p) = undamped_on_x_axis(0.0, 300.0, vec2(40.0, 0.0));
        assert_eq!(a, p.max_accel_mps2);
    }

    #[test]
    fn vehicle_frame_error_rotates_with_velocity() {
        let (dx, dy) = vehicle_frame_error(&vec2(0.0, 10.0), &vec2(0.0, 5.0), &vec2(3.0, 0.0));
        assert!((dx - 10.0).abs() < 1e-12 && (dy - 3.0).abs() < 1e-12);
    }

    #[test]
    fn envelope_clamps_speed_and_accel() {
        let p = ErrorFeedbackParams::default();
        assert_eq!(hold_speed_accel(&p, 10.0, 30.0, 1.0), 2.0);
        assert!((hold_speed_accel(&p, 39.5, 60.0, 1.0) - 0.5).abs() < 1e-12);
        assert!((hold_speed_accel(&p, 22.5, 0.0, 1.0) + 0.5).abs() < 1e-12);
    }
}
