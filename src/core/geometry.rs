//! Plane geometry shared by the whole core. Flight is at constant altitude, so the state that
//! matters for guidance and formation is planar; altitude is carried alongside where needed.
use nalgebra::Vector2;

/// A point or vector in the local horizontal frame: x east, y north, metres.
pub type Vec2 = Vector2<f64>;

pub fn vec2(x: f64, y: f64) -> Vec2 {
    Vec2::new(x, y)
}

/// Unit vector of a heading measured counter-clockwise from the x axis.
pub fn unit(heading_rad: f64) -> Vec2 {
    let (s, c) = heading_rad.sin_cos();
    Vec2::new(c, s)
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(angle: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    // fmod returns its argument unchanged below the modulus; skipping the call there (every
    // airframe step wraps a heading that is almost always in range) saves a libm call per step.
    let mut a = if angle.abs() < two_pi {
        angle
    } else {
        angle % two_pi
    };
    if a <= -std::f64::consts::PI {
        a += two_pi;
    } else if a > std::f64::consts::PI {
        a -= two_pi;
    }
    a
}

/// z component of the cross product a × b (positive when b is counter-clockwise of a).
pub fn cross(a: &Vec2, b: &Vec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Signed angle from a to b in (−π, π], counter-clockwise positive.
pub fn signed_angle(a: &Vec2, b: &Vec2) -> f64 {
    cross(a, b).atan2(a.dot(b))
}

/// Direction of travel around a circle.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    Default,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Turn {
    /// Counter-clockwise (left turns).
    #[default]
    Ccw,
    /// Clockwise (right turns).
    Cw,
}

impl Turn {
    /// +1 for counter-clockwise, −1 for clockwise.
    pub fn sign(self) -> f64 {
        match self {
            Turn::Ccw => 1.0,
            Turn::Cw => -1.0,
        }
    }

    pub fn from_sign(sign: f64) -> Turn {
        if sign < 0.0 {
            Turn::Cw
        } else {
            Turn::Ccw
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_pi_maps_into_half_open_interval() {
        use std::f64::consts::PI;
        assert!((wrap_pi(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(-3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(0.5) - 0.5).abs() < 1e-15);
        assert!((wrap_pi(-0.5 - 2.0 * PI) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn wrap_pi_equals_the_plain_fmod_form_bit_for_bit() {
        fn reference(angle: f64) -> f64 {
            let two_pi = std::f64::consts::TAU;
            let mut a = angle % two_pi;
            if a <= -std::f64::consts::PI {
                a += two_pi;
            } else if a > std::f64::consts::PI {
                a -= two_pi;
            }
            a
        }
        let tau = std::f64::consts::TAU;
        let mut cases = vec![
            0.0,
            -0.0,
            tau,
            -tau,
            tau.next_down(),
            (-tau).next_up(),
            1e300,
        ];
        cases.extend((-2000..2000).map(|k| k as f64 * 0.00731));
        for a in cases {
            assert_eq!(wrap_pi(a).to_bits(), reference(a).to_bits(), "{a}");
        }
        assert!(wrap_pi(f64::NAN).is_nan() && wrap_pi(f64::INFINITY).is_nan());
    }

    #[test]
    fn signed_angle_is_counter_clockwise_positive() {
        let a = vec2(1.0, 0.0);
        assert!((signed_angle(&a, &vec2(0.0, 2.0)) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((signed_angle(&a, &vec2(0.0, -2.0)) + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}
