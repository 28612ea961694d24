//! Direction controller (paper eq. 11–12): Park–Deyst–How nonlinear guidance.
//!
//! The vehicle steers toward a reference point on the desired path at distance L ahead of it.
//! With η the signed angle from the ground velocity to the line of sight, the commanded lateral
//! acceleration is a = 2V²/L₁·sin η, where L₁ is the distance to the reference point (L whenever
//! the path is within reach). Positive a turns left (counter-clockwise).
use crate::core::geometry::{signed_angle, Vec2};
use crate::core::path::{Path, Reference};

/// What one guidance step computed, kept for telemetry and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidanceOutput {
    pub lat_accel_mps2: f64,
    pub eta_rad: f64,
    pub reference: Reference,
}

/// Lateral acceleration from eq. 11. When the reference lies behind (|η| > 90°) sin η would
/// shrink and the vehicle would ease off exactly when it most needs to turn, so the demand is held
/// at its maximum 2V²/L₁ in the direction of η.
pub fn lateral_accel(
    ground_velocity: &Vec2,
    position: &Vec2,
    reference_point: &Vec2,
) -> (f64, f64) {
    let line_of_sight = reference_point - position;
    let l1 = line_of_sight.norm();
    let speed_sq = ground_velocity.norm_squared();
    if l1 == 0.0 || speed_sq == 0.0 {
        return (0.0, 0.0);
    }
    let eta = signed_angle(ground_velocity, &line_of_sight);
    let sin_eta = if eta.abs() > std::f64::consts::FRAC_PI_2 {
        eta.signum()
    } else {
        eta.sin()
    };
    (2.0 * speed_sq / l1 * sin_eta, eta)
}

/// One guidance step against a path. `hint_s_m` is the previous reference's closest-point arc
/// length (keeps polyline searches local).
pub fn guide(
    path: &Path,
    position: &Vec2,
    ground_velocity: &Vec2,
    lookahead_m: f64,
    hint_s_m: Option<f64>,
) -> GuidanceOutput {
    let reference = path.reference(position, lookahead_m, hint_s_m);
    let (lat_accel_mps2, eta_rad) = lateral_accel(ground_velocity, position, &reference.point);
    GuidanceOutput {
        lat_accel_mps2,
        eta_rad,
        reference,
    }
}

/// Heading change over one control period ΔT (eq. 12): φ = atan(ΔT·a / V).
pub fn heading_increment(dt_s: f64, lat_accel_mps2: f64, speed_mps: f64) -> f64 {
    (dt_s * lat_accel_mps2 / speed_mps).atan()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::{vec2, Turn};

    #[test]
    fn on_circle_with_reference_on_it_demands_centripetal_accel_exactly() {
        // SPEC §3: sin η = L/(2R) and a = V²/R exactly on the circle, tangent velocity.
        for &(radius, lookahead) in &[(400.0, 60.0), (100.0, 60.0), (1000.0, 200.0)] {
            let path = Path::circle(vec2(0.0, 0.0), radius, Turn::Ccw);
            let out = guide(&path, &vec2(radius, 0.0), &vec2(0.0, 30.0), lookahead, None);
            assert!((out.eta_rad.sin() - lookahead / (2.0 * radius)).abs() < 1e-12);
            assert!(
                (out.lat_accel_mps2 - 900.0 / radius).abs() < 1e-9,
                "R={radius} L={lookahead}"
            );
        }
    }

    #[test]
    fn reference_behind_demands_full_turn() {
        let (a, eta) = lateral_accel(&vec2(30.0, 0.0), &vec2(0.0, 0.0), &vec2(-60.0, 1.0));
        assert!(eta > std::f64::consts::FRAC_PI_2);
        assert!((a - 2.0 * 900.0 / (3601.0f64).sqrt()).abs() < 1e-9);
    }

    #[test]
    fn heading_increment_is_eq_12() {
        assert!((heading_increment(1.0, 15.0, 30.0) - 0.5f64.atan()).abs() < 1e-15);
    }
}
