//! Direction controller (paper eq. 11–12): Park–Deyst–How nonlinear guidance.
//!
//! The vehicle steers toward a reference point on the desired path at distance L ahead of it.
//! With η the signed angle from the ground velocity to the line of sight, the commanded lateral
//! acceleration is a = 2V²/L₁·sin η, where L₁ is the distance to the reference point (L whenever
//! the path is within reach). Positive a turns left (counter-clockwise).
use crate::core::geometry::{cross, signed_angle, Vec2};
use crate::core::path::{Aim, Path, PathHint, ReferenceKind};

/// What one guidance step computed, kept for telemetry and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidanceOutput {
    pub lat_accel_mps2: f64,
    pub aim: Aim,
}

/// Lateral acceleration from eq. 11, and η. When the reference lies behind (|η| > 90°) sin η
/// would shrink and the vehicle would ease off exactly when it most needs to turn, so the demand
/// is held at its maximum 2V²/L₁ in the direction of η.
pub fn lateral_accel(
    ground_velocity: &Vec2,
    position: &Vec2,
    reference_point: &Vec2,
) -> (f64, f64) {
    let accel = lateral_accel_mps2(ground_velocity, position, reference_point);
    let line_of_sight = reference_point - position;
    if line_of_sight.norm_squared() == 0.0 || ground_velocity.norm_squared() == 0.0 {
        return (0.0, 0.0);
    }
    (accel, signed_angle(ground_velocity, &line_of_sight))
}

/// Eq. 11 without the angle: sin η = (v × los)/(V·L₁), so a = 2V²/L₁·sin η = 2V·(v × los)/L₁²;
/// and |η| > 90° exactly when v · los < 0. No atan2, no sin, one square root (they were a
/// third of a control step).
fn lateral_accel_mps2(ground_velocity: &Vec2, position: &Vec2, reference_point: &Vec2) -> f64 {
    let l1_sq = (reference_point - position).norm_squared();
    lateral_accel_at(ground_velocity, position, reference_point, l1_sq)
}

/// [`lateral_accel_mps2`] with L₁² given: on the look-ahead circle it is L², known before the
/// reference point is, so the control step does not wait on a division after finding it.
fn lateral_accel_at(
    ground_velocity: &Vec2,
    position: &Vec2,
    reference_point: &Vec2,
    l1_sq: f64,
) -> f64 {
    let line_of_sight = reference_point - position;
    let speed_sq = ground_velocity.norm_squared();
    if l1_sq == 0.0 || speed_sq == 0.0 {
        return 0.0;
    }
    let cross_vl = cross(ground_velocity, &line_of_sight);
    if ground_velocity.dot(&line_of_sight) < 0.0 {
        // Held at 2V²/L₁ in the direction of η (atan2 of a signed zero keeps its sign, as
        // signum does).
        2.0 * speed_sq / l1_sq.sqrt() * cross_vl.signum()
    } else {
        // The gain first: with L₁ = L it does not depend on the reference point.
        (2.0 * speed_sq.sqrt() / l1_sq) * cross_vl
    }
}

/// One guidance step against a path. `hint` is where the previous step's closest point was
/// (keeps polyline searches local).
pub fn guide(
    path: &Path,
    position: &Vec2,
    ground_velocity: &Vec2,
    lookahead_m: f64,
    hint: Option<PathHint>,
) -> GuidanceOutput {
    let aim = path.aim(position, lookahead_m, hint);
    let lat_accel_mps2 = match aim.kind {
        ReferenceKind::OnLookahead => lateral_accel_at(
            ground_velocity,
            position,
            &aim.point,
            lookahead_m * lookahead_m,
        ),
        ReferenceKind::Capture | ReferenceKind::InsideLookahead => {
            lateral_accel_mps2(ground_velocity, position, &aim.point)
        }
    };
    GuidanceOutput {
        lat_accel_mps2,
        aim,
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
        // docs/decisions.md §3: sin η = L/(2R) and a = V²/R exactly on the circle, tangent velocity.
        for &(radius, lookahead) in &[(400.0, 60.0), (100.0, 60.0), (1000.0, 200.0)] {
            let path = Path::circle(vec2(0.0, 0.0), radius, Turn::Ccw);
            let out = guide(&path, &vec2(radius, 0.0), &vec2(0.0, 30.0), lookahead, None);
            let position = vec2(radius, 0.0);
            let (_, eta) = lateral_accel(&vec2(0.0, 30.0), &position, &out.aim.point);
            assert!((eta.sin() - lookahead / (2.0 * radius)).abs() < 1e-12);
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
    fn angle_free_accel_equals_eq_11_with_the_signed_angle() {
        // Eq. 11 as written, with η from atan2: the angle-free form must agree to rounding.
        let v = vec2(24.0, -18.0);
        let p = vec2(3.0, 4.0);
        for l1 in [0.5, 60.0, 4000.0] {
            for k in 0..720 {
                let bearing = k as f64 * 0.5f64.to_radians() + 0.001;
                let reference = p + l1 * crate::core::geometry::unit(bearing);
                let eta = signed_angle(&v, &(reference - p));
                let sin_eta = if eta.abs() > std::f64::consts::FRAC_PI_2 {
                    eta.signum()
                } else {
                    eta.sin()
                };
                let expected = 2.0 * 900.0 / l1 * sin_eta;
                let (a, _) = lateral_accel(&v, &p, &reference);
                assert!(
                    (a - expected).abs() <= 1e-13 * (2.0 * 900.0 / l1),
                    "L1 {l1}, bearing {bearing}: {a} vs {expected}"
                );
            }
        }
    }

    #[test]
    fn heading_increment_is_eq_12() {
        assert!((heading_increment(1.0, 15.0, 30.0) - 0.5f64.atan()).abs() < 1e-15);
    }
}
