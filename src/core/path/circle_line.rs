//! The closed forms of circles and straight lines: the reference point guidance steers by,
//! computed without the general search (a vehicle flies a circle or a line most of the time,
//! and these keep its guidance step at tens of nanoseconds). [`Path`](super::Path) dispatches
//! to them; their closest points are a few lines each and stay in its match.

use crate::core::geometry::{Turn, Vec2};

use super::{Aim, ReferenceKind};

/// [`Path::reference`] of a line, with the arithmetic of [`Path::closest`] and
/// [`Path::point_at`] (so the same digits) but the direction computed once: a vehicle in
/// transit asks this every control step, and the direction's square root and division were
/// a good part of it.
///
/// [`Path::reference`]: super::Path::reference
/// [`Path::closest`]: super::Path::closest
/// [`Path::point_at`]: super::Path::point_at
pub(super) fn line_aim(from: &Vec2, to: &Vec2, p: &Vec2, lookahead: f64) -> Aim {
    let dir = line_direction(from, to);
    let s = (p - from).dot(&dir);
    let closest = from + s * dir;
    let distance_m = (p - closest).norm();
    let (point, kind) = if distance_m >= lookahead {
        (closest, ReferenceKind::Capture)
    } else {
        let ahead = (lookahead * lookahead - distance_m * distance_m).sqrt();
        (from + (s + ahead) * dir, ReferenceKind::OnLookahead)
    };
    Aim {
        point,
        kind,
        distance_m,
        hint: None,
    }
}

/// Arc length of the circle point `point` (on the circle), from angle 0 in the direction of travel.
pub(super) fn circle_arc_length(centre: &Vec2, radius: f64, turn: Turn, point: &Vec2) -> f64 {
    let radial = point - centre;
    let angle = radial.y.atan2(radial.x);
    (turn.sign() * angle).rem_euclid(std::f64::consts::TAU) * radius
}

/// Reference point of a circle (see [`Path::reference`] and [`ReferenceKind`]) from vectors
/// and side lengths only.
///
/// [`Path::reference`]: super::Path::reference
pub(super) fn circle_aim(centre: &Vec2, radius: f64, turn: Turn, p: &Vec2, lookahead: f64) -> Aim {
    let offset = p - centre;
    let d_sq = offset.norm_squared();
    let d = d_sq.sqrt();
    // At the exact centre every point is closest; bearing 0 keeps the answer defined. Only the
    // rare branches need it (the common one, on the look-ahead circle, works from `offset`), so
    // its divisions are not paid on every step.
    let radial = || {
        if d > 0.0 {
            offset / d
        } else {
            Vec2::new(1.0, 0.0)
        }
    };
    let distance_m = (d - radius).abs();
    let (point, kind) = if distance_m >= lookahead {
        (centre + radius * radial(), ReferenceKind::Capture)
    } else if d + radius < lookahead || d == 0.0 {
        // A quarter turn from the radial, in the direction of travel.
        let radial = radial();
        let ahead = turn.sign() * Vec2::new(-radial.y, radial.x);
        (centre + radius * ahead, ReferenceKind::InsideLookahead)
    } else {
        // Triangle centre–vehicle–reference with sides d, R, L: the reference sits at angle α
        // from the vehicle's bearing, ahead in the direction of travel, at
        // centre + R·(cos α·radial + sin α·ahead). cos α = (d² + R² − L²)/(2dR) (law of
        // cosines) and sin α = √((L² − (d − R)²)·((d + R)² − L²))/(2dR), the factored form of
        // 1 − cos²α, which keeps its digits when α is small. With radial = offset/d the
        // factors R/(2dR·d) = 1/(2d²) are shared: one division, no angle.
        let (gap, span) = (d - radius, d + radius);
        let sin_numerator =
            ((lookahead - gap) * (lookahead + gap) * (span - lookahead) * (span + lookahead))
                .max(0.0)
                .sqrt();
        let cos_numerator = d_sq + radius * radius - lookahead * lookahead;
        let scale = 0.5 / d_sq;
        let ahead_of_offset = turn.sign() * Vec2::new(-offset.y, offset.x);
        (
            centre + (cos_numerator * scale) * offset + (sin_numerator * scale) * ahead_of_offset,
            ReferenceKind::OnLookahead,
        )
    };
    Aim {
        point,
        kind,
        distance_m,
        hint: None,
    }
}

pub(super) fn line_direction(from: &Vec2, to: &Vec2) -> Vec2 {
    let d = to - from;
    let n = d.norm();
    if n > 0.0 {
        d / n
    } else {
        Vec2::new(1.0, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::{unit, vec2};
    use crate::core::path::Path;
    use proptest::prelude::*;

    proptest! {
        /// The line's fast `aim` is `reference` to the last bit (runs must not change).
        #[test]
        fn line_aim_equals_the_reference_bit_for_bit(
            fx in -5e3..5e3_f64, fy in -5e3..5e3_f64, tx in -5e3..5e3_f64, ty in -5e3..5e3_f64,
            px in -6e3..6e3_f64, py in -6e3..6e3_f64, lookahead in 1.0..500.0_f64,
            degenerate in proptest::bool::ANY,
        ) {
            let to = if degenerate { vec2(fx, fy) } else { vec2(tx, ty) };
            let path = Path::line(vec2(fx, fy), to);
            let p = vec2(px, py);
            let r = path.reference(&p, lookahead, None);
            let aim = path.aim(&p, lookahead, None);
            prop_assert_eq!(aim.point, r.point);
            prop_assert_eq!(aim.kind, r.kind);
            prop_assert_eq!(aim.distance_m, r.closest.distance_m);
            prop_assert_eq!(aim.hint, None);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(5000))]
        /// The circle's reference, found from side lengths only, is the intersection of the
        /// path and the look-ahead circle ahead of the vehicle, solved with angles, wherever the
        /// vehicle is strictly between the two capture distances.
        #[test]
        fn circle_reference_is_the_circles_intersection_ahead(
            radius in 20.0f64..2_000.0,
            lookahead_fraction in 0.01f64..1.99,
            // Strictly between the two capture distances: |d − R| < L.
            where_between in 0.0001f64..0.9999,
            bearing in -3.2f64..3.2,
            ccw in any::<bool>(),
        ) {
            let lookahead = lookahead_fraction * radius;
            let (inner, outer) = ((radius - lookahead).max(0.0), radius + lookahead);
            let inner = if lookahead > radius { (lookahead - radius) * 1.0001 } else { inner };
            let d = inner + where_between * (outer - inner);
            let turn = if ccw { Turn::Ccw } else { Turn::Cw };
            let centre = vec2(123.0, -45.0);
            let p = centre + d * unit(bearing);
            let aim = circle_aim(&centre, radius, turn, &p, lookahead);
            prop_assume!(aim.kind == ReferenceKind::OnLookahead);
            let cos_alpha = (d * d + radius * radius - lookahead * lookahead) / (2.0 * d * radius);
            let alpha = cos_alpha.clamp(-1.0, 1.0).acos();
            let expected = centre + radius * unit(bearing + turn.sign() * alpha);
            // acos loses digits near α = 0 and π: the tolerance follows its condition number.
            let tolerance = 1e-9 * radius * (1.0 + 1.0 / alpha.sin().max(1e-6));
            prop_assert!((aim.point - expected).norm() < tolerance,
                "{:?} vs {:?}", aim.point, expected);
            prop_assert!(((aim.point - centre).norm() - radius).abs() < 1e-9 * radius);
            prop_assert!(((aim.point - p).norm() - lookahead).abs() < 1e-9 * radius);
        }
    }

    #[test]
    fn circle_reference_is_at_lookahead_distance_and_ahead() {
        let path = Path::circle(vec2(0.0, 0.0), 400.0, Turn::Ccw);
        let p = vec2(400.0, 0.0);
        let r = path.reference(&p, 60.0, None);
        assert_eq!(r.kind, ReferenceKind::OnLookahead);
        assert!(((r.point - p).norm() - 60.0).abs() < 1e-9);
        assert!(
            r.point.y > 0.0,
            "counter-clockwise travel from (400, 0) goes to +y"
        );
        let cw = Path::circle(vec2(0.0, 0.0), 400.0, Turn::Cw).reference(&p, 60.0, None);
        assert!(cw.point.y < 0.0);
    }

    #[test]
    fn line_reference_matches_pythagoras_and_capture_is_continuous() {
        let path = Path::line(vec2(0.0, 0.0), vec2(1000.0, 0.0));
        let r = path.reference(&vec2(100.0, 30.0), 60.0, None);
        assert!((r.point.x - (100.0 + (3600.0f64 - 900.0).sqrt())).abs() < 1e-9);
        let at_l = path.reference(&vec2(100.0, 60.0 - 1e-9), 60.0, None);
        let beyond = path.reference(&vec2(100.0, 60.0 + 1e-9), 60.0, None);
        assert_eq!(beyond.kind, ReferenceKind::Capture);
        assert!((at_l.point - beyond.point).norm() < 1e-3);
    }

    #[test]
    fn inside_lookahead_circle_gives_a_defined_reference() {
        let path = Path::circle(vec2(0.0, 0.0), 20.0, Turn::Ccw);
        let r = path.reference(&vec2(5.0, 0.0), 60.0, None);
        assert_eq!(r.kind, ReferenceKind::InsideLookahead);
        assert!((r.point - vec2(0.0, 20.0)).norm() < 1e-9);
    }
}
