//! Propulsion power of a fixed-wing UAV after Zeng & Zhang, "Energy-Efficient UAV Communication With
//! Trajectory Optimization", IEEE TWC 2017, eq. (7):
//!
//! P(v, a) = c1‖v‖³ + (c2/‖v‖)·(1 + (‖a‖² − (aᵀv)²/‖v‖²)/g²)
//!
//! The first term is parasitic drag, the second induced drag; only the acceleration normal to the
//! velocity (the turn) raises the induced drag. The along-track part of the acceleration changes the
//! kinetic energy, which Zeng & Zhang account for separately (½m(‖v_end‖² − ‖v_start‖²)); that term
//! needs the mass and is not part of this power.
use serde::{Deserialize, Serialize};

use crate::core::config::{Problem, Problems};
use crate::core::geometry::Vec2;
use crate::core::series::Series;

/// Standard gravity, m/s².
pub const STANDARD_GRAVITY_MPS2: f64 = 9.80665;

/// Coefficients of the Zeng–Zhang model. The defaults are the paper's values, which put the
/// minimum-power speed at ≈ 30 m/s and the minimum power at ≈ 100 W.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct EnergyParams {
    /// Parasitic-drag coefficient, W·s³/m³ (kg/m).
    pub c1: f64,
    /// Induced-drag coefficient, W·m/s (kg·m³/s⁴).
    pub c2: f64,
    /// Gravitational acceleration, m/s².
    pub g: f64,
}

impl Default for EnergyParams {
    fn default() -> Self {
        EnergyParams {
            c1: 9.26e-4,
            c2: 2250.0,
            g: STANDARD_GRAVITY_MPS2,
        }
    }
}

impl EnergyParams {
    /// Pushes one problem per coefficient that is not a finite positive number.
    pub fn check(&self, key: &str, problems: &mut Problems) {
        problems.positive(&format!("{key}.c1"), self.c1);
        problems.positive(&format!("{key}.c2"), self.c2);
        problems.positive(&format!("{key}.g"), self.g);
        if self.g.is_finite() && (self.g < 1.0 || self.g > 30.0) {
            problems.push(Problem::warning(
                format!("{key}.g"),
                self.g,
                "is far from Earth's 9.80665 m/s²; check the unit",
            ));
        }
    }
}

/// Propulsion power in watts at ground-frame (no wind: air-frame) velocity `velocity` and
/// acceleration `accel`. A fixed wing cannot fly at zero speed: for ‖v‖ = 0 the induced term is
/// unbounded and the result is `f64::INFINITY` (or NaN for non-finite inputs), never a panic.
pub fn power_w(params: &EnergyParams, velocity: Vec2, accel: Vec2) -> f64 {
    let speed_sq = velocity.norm_squared();
    let speed = speed_sq.sqrt();
    if speed == 0.0 {
        return f64::INFINITY;
    }
    let along = accel.dot(&velocity);
    // ‖a‖² − (aᵀv)²/‖v‖² is the squared normal component; clamp the rounding residue at 0 so that a
    // purely along-track acceleration gives exactly the straight-flight power.
    let normal_sq = (accel.norm_squared() - along * along / speed_sq).max(0.0);
    params.c1 * speed * speed_sq + params.c2 / speed * (1.0 + normal_sq / (params.g * params.g))
}

/// Power in watts of level flight at `speed_mps` with lateral (normal) acceleration
/// `lateral_accel_mps2`; the same as [`power_w`] with a perpendicular to v.
pub fn level_power_w(params: &EnergyParams, speed_mps: f64, lateral_accel_mps2: f64) -> f64 {
    if speed_mps == 0.0 {
        return f64::INFINITY;
    }
    let speed = speed_mps.abs();
    let turn = lateral_accel_mps2 / params.g;
    params.c1 * speed * speed * speed + params.c2 / speed * (1.0 + turn * turn)
}

/// Speed that minimises straight-flight power: d/dv (c1v³ + c2/v) = 0 ⇒ v = (c2/(3c1))^¼.
pub fn min_power_speed_mps(params: &EnergyParams) -> f64 {
    (params.c2 / (3.0 * params.c1)).powf(0.25)
}

/// Straight-flight power at the minimum-power speed. There c1v⁴ = c2/3, so P = 4c2/(3v).
pub fn min_power_w(params: &EnergyParams) -> f64 {
    4.0 * params.c2 / (3.0 * min_power_speed_mps(params))
}

/// Energy in joules of one flight segment in which the airspeed changes linearly from `speed0_mps`
/// to `speed1_mps` over `duration_s` while the heading turns at the constant rate `turn_rate_rps`.
///
/// The acceleration is then (V̇ along, V·ψ̇ normal), so P(t) = c1V³ + c2/V + c2·V·ψ̇²/g² and each
/// term integrates in closed form over a linear V(t):
/// ∫V³ = T(V0³ + V0²V1 + V0V1² + V1³)/4, ∫1/V = T·ln(V1/V0)/(V1 − V0), ∫V = T(V0 + V1)/2.
/// Non-positive speeds give `f64::INFINITY` (see [`power_w`]); a non-positive duration gives 0.
#[inline(always)]
pub fn segment_energy_j(
    params: &EnergyParams,
    speed0_mps: f64,
    speed1_mps: f64,
    turn_rate_rps: f64,
    duration_s: f64,
) -> f64 {
    if duration_s.is_nan() || duration_s <= 0.0 {
        return 0.0;
    }
    let (v0, v1) = (speed0_mps, speed1_mps);
    if v0.is_nan() || v1.is_nan() || v0 <= 0.0 || v1 <= 0.0 {
        return f64::INFINITY;
    }
    let cube = v0 * v0 * v0;
    // Constant speed (cruise): the means are v³, 1/v and v, which is what the general sums
    // round to at v1 = v0 (c + c + c + c is 4c exactly, and a quarter of it c) unless 4c
    // overflows; the general form then keeps its infinity.
    let (mean_cube, mean_inverse, mean_speed) = if v0 == v1 && cube <= f64::MAX / 4.0 {
        (cube, 1.0 / v0, v0)
    } else {
        let mean_cube = (cube + v0 * v0 * v1 + v0 * v1 * v1 + v1 * v1 * v1) / 4.0;
        // ln(V1/V0)/(V1 − V0) = ln(1 + x)/(x·V0) with x = (V1 − V0)/V0; ln_1p keeps it
        // accurate when the speed barely changes, and the x = 0 limit is 1/V0.
        let x = (v1 - v0) / v0;
        let mean_inverse = if x == 0.0 {
            1.0 / v0
        } else if x.abs() < LN_1P_SERIES_BELOW {
            (1.0 + x * LN_1P_OVER_X_SERIES.at(x)) / v0
        } else {
            x.ln_1p() / (x * v0)
        };
        (mean_cube, mean_inverse, 0.5 * (v0 + v1))
    };
    let turn_over_g = turn_rate_rps / params.g;
    duration_s
        * (params.c1 * mean_cube
            + params.c2 * mean_inverse
            + params.c2 * turn_over_g * turn_over_g * mean_speed)
}

/// Below this |x| ln(1 + x)/x is summed as a series: a step's relative speed change at 10 Hz
/// is a few thousandths, and libm's ln_1p and a second division were a tenth of an
/// accelerating airframe step.
const LN_1P_SERIES_BELOW: f64 = 1.0 / 128.0;

/// ln(1 + x)/x = 1 + x·Σ (−1)ᵏxᵏ⁻¹/(k + 1), k = 1..7, each coefficient the correctly rounded
/// f64 of the fraction; for |x| < 1/128 the first omitted term is below x⁸/9 < 2e-18. The
/// sum's rounding errors are scaled by |x|/2 < 0.004 before 1 is added.
const LN_1P_OVER_X_SERIES: Series = Series::new([
    -0.5,
    0.3333333333333333,
    -0.25,
    0.2,
    -0.16666666666666666,
    0.14285714285714285,
    -0.125,
]);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::{unit, vec2};
    use proptest::prelude::*;

    #[test]
    fn constant_speed_segments_equal_the_general_sums_bit_for_bit() {
        // The general form's arithmetic at v1 = v0 (x = 0), as it was before the shortcut.
        fn general(p: &EnergyParams, v: f64, turn_rate: f64, duration: f64) -> f64 {
            let mean_cube = (v * v * v + v * v * v + v * v * v + v * v * v) / 4.0;
            let turn_over_g = turn_rate / p.g;
            duration
                * (p.c1 * mean_cube
                    + p.c2 * (1.0 / v)
                    + p.c2 * turn_over_g * turn_over_g * (0.5 * (v + v)))
        }
        let p = EnergyParams::default();
        let mut speeds: Vec<f64> = (0..200_000).map(|k| 5.0 + k as f64 * 3.1e-4).collect();
        // Odd mantissas (where 3c rounds), tiny and huge speeds, and one whose cube's quadruple
        // overflows (the general form's infinity is kept).
        speeds.extend([
            f64::from_bits(30.0f64.to_bits() | 1),
            f64::MIN_POSITIVE,
            1e-100,
            1e100,
            (f64::MAX / 4.0).cbrt(),
            (f64::MAX / 2.0).cbrt(),
        ]);
        for (k, &v) in speeds.iter().enumerate() {
            let turn_rate = 0.3 * ((k % 7) as f64 - 3.0);
            let got = segment_energy_j(&p, v, v, turn_rate, 0.1);
            let want = general(&p, v, turn_rate, 0.1);
            assert_eq!(
                got.to_bits(),
                want.to_bits(),
                "v = {v:e}, turn rate {turn_rate}"
            );
        }
    }

    #[test]
    fn min_power_speed_matches_closed_form_and_is_about_30() {
        let p = EnergyParams::default();
        let v = min_power_speed_mps(&p);
        let closed_form = (2250.0_f64 / (3.0 * 9.26e-4)).powf(0.25);
        assert!(
            (v - closed_form).abs() < 1e-9,
            "v = {v}, closed form {closed_form}"
        );
        assert!((29.0..=31.0).contains(&v), "v = {v}");
        // (809 935.2…)^¼ = 29.99940…
        assert!((v - 29.9994).abs() < 1e-4, "v = {v}");
    }

    #[test]
    fn min_power_is_about_100_w_and_is_a_minimum() {
        let p = EnergyParams::default();
        let v = min_power_speed_mps(&p);
        let p_min = power_w(&p, vec2(v, 0.0), Vec2::zeros());
        // 4c2/(3v*) = 3000/29.9994 = 100.0020 W.
        assert!(
            (p_min - min_power_w(&p)).abs() < 1e-9,
            "{p_min} vs {}",
            min_power_w(&p)
        );
        assert!((p_min - 100.0020).abs() < 1e-3, "P(v*) = {p_min}");
        for dv in [-5.0, -0.5, 0.5, 5.0] {
            assert!(
                power_w(&p, vec2(v + dv, 0.0), Vec2::zeros()) > p_min,
                "dv = {dv}"
            );
        }
    }

    #[test]
    fn along_track_acceleration_adds_no_turn_term() {
        let p = EnergyParams::default();
        let velocity = 30.0 * unit(0.7);
        let straight = power_w(&p, velocity, Vec2::zeros());
        for along in [-3.0, 0.5, 3.0, 50.0] {
            let with_along = power_w(&p, velocity, along * unit(0.7));
            assert!(
                (with_along - straight).abs() < 1e-9,
                "along {along}: {with_along} vs {straight}"
            );
        }
    }

    #[test]
    fn normal_acceleration_adds_the_induced_turn_term() {
        let p = EnergyParams::default();
        let heading = -2.1;
        let velocity = 30.0 * unit(heading);
        let normal = unit(heading + std::f64::consts::FRAC_PI_2);
        let a = 9.0; // V²/R for R = 100 m
        let expected = p.c1 * 27_000.0 + p.c2 / 30.0 * (1.0 + (a / p.g).powi(2));
        let got = power_w(&p, velocity, a * normal + 2.0 * unit(heading));
        assert!((got - expected).abs() < 1e-9, "{got} vs {expected}");
        assert!((level_power_w(&p, 30.0, a) - expected).abs() < 1e-9);
        // The turn costs (c2/V)(a/g)² = 75·0.8422 = 63.17 W on top of 100.0 W.
        assert!((got - power_w(&p, velocity, Vec2::zeros()) - 63.17).abs() < 0.01);
    }

    #[test]
    fn zero_speed_is_infinite_not_a_panic() {
        let p = EnergyParams::default();
        assert_eq!(power_w(&p, Vec2::zeros(), vec2(1.0, 0.0)), f64::INFINITY);
        assert_eq!(level_power_w(&p, 0.0, 1.0), f64::INFINITY);
        assert_eq!(segment_energy_j(&p, 0.0, 30.0, 0.0, 1.0), f64::INFINITY);
        assert_eq!(segment_energy_j(&p, 30.0, 30.0, 0.0, -1.0), 0.0);
    }

    #[test]
    fn constant_speed_segment_is_power_times_duration() {
        let p = EnergyParams::default();
        let (v, r, t) = (30.0, 400.0, 7.0);
        let e = segment_energy_j(&p, v, v, v / r, t);
        let expected = level_power_w(&p, v, v * v / r) * t;
        assert!((e - expected).abs() < 1e-9 * expected, "{e} vs {expected}");
    }

    /// Composite Simpson integration of power_w along the segment: the brute-force oracle.
    fn simpson_energy(p: &EnergyParams, v0: f64, v1: f64, rate: f64, duration: f64) -> f64 {
        let n = 2000;
        let h = duration / n as f64;
        let power_at = |t: f64| {
            let speed = v0 + (v1 - v0) * t / duration;
            let heading = rate * t;
            let accel = (v1 - v0) / duration * unit(heading)
                + speed * rate * unit(heading + std::f64::consts::FRAC_PI_2);
            power_w(p, speed * unit(heading), accel)
        };
        let mut sum = power_at(0.0) + power_at(duration);
        for k in 1..n {
            sum += power_at(k as f64 * h) * if k % 2 == 1 { 4.0 } else { 2.0 };
        }
        sum * h / 3.0
    }

    proptest! {
        #[test]
        fn segment_energy_equals_integrated_power(
            v0 in 15.0..45.0_f64, dv in -6.0..6.0_f64, rate in -0.5..0.5_f64, duration in 0.01..3.0_f64
        ) {
            let p = EnergyParams::default();
            let v1 = v0 + dv;
            let closed = segment_energy_j(&p, v0, v1, rate, duration);
            let numeric = simpson_energy(&p, v0, v1, rate, duration);
            prop_assert!((closed - numeric).abs() < 1e-8 * numeric, "{} vs {}", closed, numeric);
        }
    }

    #[test]
    fn the_log_mean_series_is_libm_within_rounding_and_libm_above_it() {
        // Induced drag alone: E = T·c2·ln(V1/V0)/(V1 − V0), with ln(V1/V0) = ln_1p(x), x = ΔV/V0.
        let p = EnergyParams {
            c1: 0.0,
            ..EnergyParams::default()
        };
        let v0 = 23.7;
        let n = 50_000;
        for k in -n..=n {
            for x in [
                LN_1P_SERIES_BELOW * f64::from(k) / f64::from(n),
                3.0 * LN_1P_SERIES_BELOW * f64::from(k) / f64::from(n),
            ] {
                let v1 = v0 + x * v0;
                let x = (v1 - v0) / v0;
                let libm = if x == 0.0 {
                    p.c2 / v0
                } else {
                    p.c2 * (x.ln_1p() / (x * v0))
                };
                let ours = segment_energy_j(&p, v0, v1, 0.0, 1.0);
                assert!(
                    (ours - libm).abs() <= 4.0 * f64::EPSILON * libm,
                    "x = {x:e}: {ours:e} vs {libm:e}"
                );
                if x.abs() >= LN_1P_SERIES_BELOW {
                    assert_eq!(ours, libm, "x = {x:e}");
                }
            }
        }
    }

    #[test]
    fn tiny_speed_change_keeps_the_log_mean_accurate() {
        let p = EnergyParams::default();
        let exact = segment_energy_j(&p, 30.0, 30.0, 0.1, 1.0);
        let nearly = segment_energy_j(&p, 30.0, 30.0 + 1e-12, 0.1, 1.0);
        assert!((exact - nearly).abs() < 1e-9, "{exact} vs {nearly}");
    }

    #[test]
    fn params_parse_with_defaults_and_reject_unknown_fields() {
        let p: EnergyParams = toml::from_str("c1 = 1e-3").unwrap();
        assert_eq!(
            p,
            EnergyParams {
                c1: 1e-3,
                ..EnergyParams::default()
            }
        );
        let err = toml::from_str::<EnergyParams>("c3 = 1.0")
            .unwrap_err()
            .to_string();
        assert!(err.contains("c3"), "{err}");
    }

    #[test]
    fn check_names_each_bad_coefficient() {
        let mut problems = Problems::default();
        EnergyParams {
            c1: -1.0,
            c2: f64::NAN,
            g: 9.80665,
        }
        .check("energy", &mut problems);
        let keys: Vec<&str> = problems.0.iter().map(|p| p.key.as_str()).collect();
        assert_eq!(keys, ["energy.c1", "energy.c2"]);
        let mut ok = Problems::default();
        EnergyParams::default().check("energy", &mut ok);
        assert!(ok.0.is_empty());
    }
}
