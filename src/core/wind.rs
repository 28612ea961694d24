//! Wind: a constant mean wind plus optional Dryden turbulence (MIL-F-8785C spectra, horizontal
//! components only, since flight is at constant altitude).
//!
//! Longitudinal gust (along the air heading), first order:
//!   H_u(s) = σ·√(2L/(πV)) / (1 + (L/V)s),   autocorrelation σ²·e^{−τ/T}, T = L/V.
//! Lateral gust (to the left of the air heading), second order:
//!   H_v(s) = σ·√(L/(πV))·(1 + √3(L/V)s) / (1 + (L/V)s)²,   autocorrelation σ²(1 − τ/(2T))·e^{−τ/T}.
//!
//! Both filters are discretised exactly (matrix exponential of the state equation and the exact
//! covariance of the integrated white noise), so the statistics do not depend on the sample
//! interval. The states are kept normalised to unit stationary covariance, which has a useful
//! consequence: the stationary covariance does not depend on T, so a change of airspeed between
//! samples changes the correlation time without disturbing the variance. The states start drawn
//! from the stationary distribution, so the turbulence is stationary from the first sample.
//!
//! Randomness: `ChaCha8Rng` seeded from a `u64` and `rand_distr::StandardNormal`, so a seed gives
//! the same gust sequence on every platform.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::core::config::{Problem, Problems};
use crate::core::geometry::{unit, vec2, Vec2};

/// Wind acting on one vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct WindParams {
    /// Constant wind in the local frame (x east, y north), m/s: the velocity of the air mass.
    pub velocity_mps: [f64; 2],
    /// Turbulence added to the constant wind.
    pub turbulence: Turbulence,
}

/// Turbulence model. In TOML: `turbulence = { kind = "none" }` or
/// `turbulence = { kind = "dryden", sigma_mps = 1.5, length_scale_m = 533.0 }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Turbulence {
    /// Steady air.
    #[default]
    None,
    /// Dryden turbulence with the same intensity and scale length for both horizontal components
    /// (the MIL-F-8785C choice above 2000 ft; below it, pick the low-altitude values yourself).
    Dryden {
        /// Standard deviation of each horizontal gust component, m/s.
        sigma_mps: f64,
        /// Turbulence scale length L, m; the correlation time is L/V.
        length_scale_m: f64,
    },
}

impl WindParams {
    /// The constant wind as a vector.
    pub fn mean(&self) -> Vec2 {
        vec2(self.velocity_mps[0], self.velocity_mps[1])
    }

    /// Pushes one problem per bad value, with dotted keys under `key`.
    pub fn check(&self, key: &str, problems: &mut Problems) {
        use crate::core::config::limits::{DISTANCE, SPEED};
        for (i, v) in self.velocity_mps.iter().enumerate() {
            problems.finite(&format!("{key}.velocity_mps[{i}]"), *v);
            problems.at_most(&format!("{key}.velocity_mps[{i}]"), *v, SPEED);
        }
        if let Turbulence::Dryden {
            sigma_mps,
            length_scale_m,
        } = self.turbulence
        {
            problems.non_negative(&format!("{key}.turbulence.sigma_mps"), sigma_mps);
            problems.at_most(&format!("{key}.turbulence.sigma_mps"), sigma_mps, SPEED);
            problems.positive(&format!("{key}.turbulence.length_scale_m"), length_scale_m);
            problems.at_most(
                &format!("{key}.turbulence.length_scale_m"),
                length_scale_m,
                DISTANCE,
            );
            if sigma_mps.is_finite() && sigma_mps > 10.0 {
                problems.push(Problem::warning(
                    format!("{key}.turbulence.sigma_mps"),
                    sigma_mps,
                    "exceeds severe turbulence (about 7 m/s); the vehicle may lose the formation",
                ));
            }
        }
    }
}

/// Gust filter state in normalised coordinates (unit stationary covariance).
#[derive(Debug, Clone)]
struct DrydenState {
    sigma_mps: f64,
    length_scale_m: f64,
    /// Longitudinal state: u_gust = σ·longitudinal.
    longitudinal: f64,
    /// Lateral states: v_gust = σ·(lateral[0] + √3·lateral[1])/2 (see `lateral_gust`).
    lateral: [f64; 2],
    /// The white noise driving the filters.
    rng: ChaCha8Rng,
}

/// Generator of the wind seen by one vehicle.
#[derive(Debug, Clone)]
pub struct WindField {
    mean: Vec2,
    /// Boxed, with its random-number generator (≈ 300 bytes of buffered output): steady air
    /// then costs a fleet of thousands no memory traffic for turbulence it does not have.
    dryden: Option<Box<DrydenState>>,
}

impl WindField {
    /// Creates the field. With turbulence, the filter states are drawn from their stationary
    /// distribution using `seed`.
    pub fn new(params: &WindParams, seed: u64) -> Self {
        let dryden = match params.turbulence {
            Turbulence::None => None,
            Turbulence::Dryden {
                sigma_mps,
                length_scale_m,
            } => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let longitudinal = rng.sample(StandardNormal);
                let lateral = [rng.sample(StandardNormal), rng.sample(StandardNormal)];
                Some(Box::new(DrydenState {
                    sigma_mps,
                    length_scale_m,
                    longitudinal,
                    lateral,
                    rng,
                }))
            }
        };
        WindField {
            mean: params.mean(),
            dryden,
        }
    }

    /// The wind now, for a vehicle whose air heading is `heading_rad` (the gust components are
    /// defined relative to the heading; the constant wind is not).
    pub fn current(&self, heading_rad: f64) -> Vec2 {
        self.mean + self.gust_body(heading_rad)
    }

    /// The gust alone (without the constant wind) in the local frame.
    pub fn gust(&self, heading_rad: f64) -> Vec2 {
        self.gust_body(heading_rad)
    }

    /// Longitudinal and lateral gust components (m/s) in the vehicle's air-heading frame.
    pub fn gust_components(&self) -> (f64, f64) {
        match &self.dryden {
            None => (0.0, 0.0),
            Some(d) => (d.sigma_mps * d.longitudinal, lateral_gust(d)),
        }
    }

    /// Advances the turbulence by `dt_s` for a vehicle flying through it at `airspeed_mps`.
    /// A non-positive or non-finite interval or airspeed leaves the field unchanged (frozen air:
    /// no motion through it, no change). Without turbulence it draws no random numbers.
    #[inline]
    pub fn advance(&mut self, dt_s: f64, airspeed_mps: f64) {
        // Inlined, so that still air is told apart in the caller: an airframe step then makes
        // no call (a call makes the caller spill every floating-point value it holds).
        if let Some(d) = self.dryden.as_mut() {
            advance_turbulence(d, dt_s, airspeed_mps);
        }
    }

    /// Advances by `dt_s` (see [`WindField::advance`]) and returns the new wind (constant +
    /// gust) in the local frame for air heading `heading_rad`.
    pub fn sample(&mut self, dt_s: f64, airspeed_mps: f64, heading_rad: f64) -> Vec2 {
        self.advance(dt_s, airspeed_mps);
        self.current(heading_rad)
    }

    #[inline]
    fn gust_body(&self, heading_rad: f64) -> Vec2 {
        // Without turbulence, no gust and nothing to compute (an airframe step asks twice).
        if self.dryden.is_none() {
            return Vec2::zeros();
        }
        let (u, v) = self.gust_components();
        if u == 0.0 && v == 0.0 {
            return Vec2::zeros();
        }
        u * unit(heading_rad) + v * unit(heading_rad + std::f64::consts::FRAC_PI_2)
    }
}

/// [`WindField::advance`] of the turbulence `d`.
#[inline(never)]
fn advance_turbulence(d: &mut DrydenState, dt_s: f64, airspeed_mps: f64) {
    if !(dt_s > 0.0 && airspeed_mps > 0.0 && airspeed_mps.is_finite()) {
        return;
    }
    // θ = Δt/T with T = L/V: the filter's time step in units of its time constant.
    let theta = dt_s * airspeed_mps / d.length_scale_m;
    if theta.is_nan() {
        return;
    }
    let noise: [f64; 3] = [
        d.rng.sample(StandardNormal),
        d.rng.sample(StandardNormal),
        d.rng.sample(StandardNormal),
    ];
    let step = DiscreteDryden::new(theta);
    d.longitudinal = step.longitudinal_decay * d.longitudinal + step.longitudinal_noise * noise[0];
    let [s1, s2] = d.lateral;
    let [[a, b], [c, e]] = step.lateral_transition;
    let [[l11, _], [l21, l22]] = step.lateral_noise;
    d.lateral = [
        a * s1 + b * s2 + l11 * noise[1],
        c * s1 + e * s2 + l21 * noise[1] + l22 * noise[2],
    ];
}

/// With z the output of 1/(1 + Ts)² and the normalised states s1 = z/std(z), s2 = ż/std(ż), the
/// lateral gust σ√(T/q)·(z + √3·T·ż) has the two parts in variance ratio 1 : 3, hence the weights.
fn lateral_gust(d: &DrydenState) -> f64 {
    0.5 * d.sigma_mps * (d.lateral[0] + 3.0_f64.sqrt() * d.lateral[1])
}

/// Exact one-step transition and noise factors of the normalised Dryden filters for θ = Δt·V/L.
struct DiscreteDryden {
    longitudinal_decay: f64,
    longitudinal_noise: f64,
    /// e^{−θ}·[[1 + θ, θ], [−θ, 1 − θ]]: the critically damped pair in normalised coordinates.
    lateral_transition: [[f64; 2]; 2],
    /// Lower Cholesky factor of Q = I − ΦΦᵀ (stationarity: P = ΦPΦᵀ + Q with P = I).
    lateral_noise: [[f64; 2]; 2],
}

impl DiscreteDryden {
    fn new(theta: f64) -> Self {
        // Beyond this the previous state has no memory left (e^{−700} underflows); treating the
        // step as a fresh stationary draw also avoids 0·∞ in the formulas below.
        if theta > 700.0 {
            return DiscreteDryden {
                longitudinal_decay: 0.0,
                longitudinal_noise: 1.0,
                lateral_transition: [[0.0; 2]; 2],
                lateral_noise: [[1.0, 0.0], [0.0, 1.0]],
            };
        }
        let decay = (-theta).exp();
        let decay_sq = decay * decay;
        // Q = [[1 − e^{−2θ}(1 + 2θ + 2θ²), 2θ²e^{−2θ}], [·, 1 − e^{−2θ}(1 − 2θ + 2θ²)]].
        // For small θ both diagonal terms cancel catastrophically (Q00 ≈ 4θ³/3); writing
        // 1 + 2θ + 2θ² as the start of the series of e^{2θ} gives Q00 = e^{−2θ}·S with
        // S = e^{2θ} − 1 − 2θ − 2θ² summed as a series, and Q11 = e^{−2θ}·(S + 4θ).
        let (q00, q11) = if theta < 0.5 {
            let s = exp_tail_from_cubic(2.0 * theta);
            (decay_sq * s, decay_sq * (s + 4.0 * theta))
        } else {
            let t2 = theta * theta;
            (
                1.0 - decay_sq * (1.0 + 2.0 * theta + 2.0 * t2),
                1.0 - decay_sq * (1.0 - 2.0 * theta + 2.0 * t2),
            )
        };
        let q01 = 2.0 * theta * theta * decay_sq;
        let l11 = q00.max(0.0).sqrt();
        let l21 = if l11 > 0.0 { q01 / l11 } else { 0.0 };
        let l22 = (q11 - l21 * l21).max(0.0).sqrt();
        DiscreteDryden {
            longitudinal_decay: decay,
            longitudinal_noise: (-(-2.0 * theta).exp_m1()).max(0.0).sqrt(),
            lateral_transition: [
                [decay * (1.0 + theta), decay * theta],
                [-decay * theta, decay * (1.0 - theta)],
            ],
            lateral_noise: [[l11, 0.0], [l21, l22]],
        }
    }
}

/// Σ_{k≥3} x^k/k! = eˣ − 1 − x − x²/2, summed term by term (for 0 ≤ x < 1 the terms fall fast).
fn exp_tail_from_cubic(x: f64) -> f64 {
    let mut term = x * x * x / 6.0;
    let mut sum = 0.0_f64;
    let mut k = 3.0;
    while term > f64::EPSILON * sum.max(f64::MIN_POSITIVE) {
        sum += term;
        k += 1.0;
        term *= x / k;
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dryden(sigma_mps: f64, length_scale_m: f64) -> WindParams {
        WindParams {
            velocity_mps: [0.0, 0.0],
            turbulence: Turbulence::Dryden {
                sigma_mps,
                length_scale_m,
            },
        }
    }

    /// Normalised sample autocorrelation at `lag` samples.
    fn autocorrelation(xs: &[f64], lag: usize) -> f64 {
        let n = xs.len();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let cov = (0..n - lag)
            .map(|i| (xs[i] - mean) * (xs[i + lag] - mean))
            .sum::<f64>()
            / (n - lag) as f64;
        cov / var
    }

    fn std_dev(xs: &[f64]) -> f64 {
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt()
    }

    /// Gust components over `n` samples of `dt_s` at `airspeed`.
    fn record(
        params: &WindParams,
        seed: u64,
        n: usize,
        dt_s: f64,
        airspeed: f64,
    ) -> (Vec<f64>, Vec<f64>) {
        let mut field = WindField::new(params, seed);
        let mut us = Vec::with_capacity(n);
        let mut vs = Vec::with_capacity(n);
        for _ in 0..n {
            field.advance(dt_s, airspeed);
            let (u, v) = field.gust_components();
            us.push(u);
            vs.push(v);
        }
        (us, vs)
    }

    #[test]
    fn steady_wind_is_exactly_the_constant() {
        let params = WindParams {
            velocity_mps: [3.0, -4.0],
            turbulence: Turbulence::None,
        };
        let mut field = WindField::new(&params, 7);
        for k in 0..100 {
            assert_eq!(
                field.sample(0.1 * k as f64, 30.0, 0.3 * k as f64),
                vec2(3.0, -4.0)
            );
        }
    }

    #[test]
    fn same_seed_same_sequence_different_seed_different_sequence() {
        let params = dryden(1.5, 200.0);
        let a = record(&params, 42, 500, 0.1, 30.0);
        let b = record(&params, 42, 500, 0.1, 30.0);
        let c = record(&params, 43, 500, 0.1, 30.0);
        assert_eq!(a, b);
        let differing = a.0.iter().zip(&c.0).filter(|(x, y)| x != y).count();
        assert_eq!(differing, 500);
    }

    #[test]
    fn first_draws_of_a_fixed_seed_are_pinned() {
        // Guards the reproducibility of ChaCha8 + StandardNormal across platforms and dependency
        // updates: these are the initial gust components for seed 1, σ = 1; a change here changes
        // every recorded run with turbulence.
        let (u, v) = WindField::new(&dryden(1.0, 100.0), 1).gust_components();
        assert!((u - -0.234_847_058_555_920_97).abs() < 1e-15, "u = {u}");
        assert!((v - -0.416_997_596_988_935_24).abs() < 1e-15, "v = {v}");
    }

    #[test]
    fn stationary_standard_deviation_is_sigma() {
        // T = L/V = 200/30 = 6.7 s; 200 000 samples at 1 s are ≈ 15 000 correlation times, so the
        // sample standard deviation is within about 1 % of σ (measured 0.2–0.4 % over four seeds); the
        // band allows 3 %.
        let sigma = 1.5;
        let (us, vs) = record(&dryden(sigma, 200.0), 2024, 200_000, 1.0, 30.0);
        let (su, sv) = (std_dev(&us), std_dev(&vs));
        assert!((su / sigma - 1.0).abs() < 0.03, "longitudinal std {su}");
        assert!((sv / sigma - 1.0).abs() < 0.03, "lateral std {sv}");
    }

    #[test]
    fn variance_holds_when_airspeed_changes_and_for_tiny_steps() {
        let sigma = 2.0;
        let mut field = WindField::new(&dryden(sigma, 100.0), 5);
        let (mut us, mut vs) = (Vec::new(), Vec::new());
        for k in 0..400_000 {
            // Alternating speeds and step sizes, including steps of θ ≈ 1e-7 where the noise
            // covariance would vanish in naive arithmetic.
            let (dt, v) = match k % 3 {
                0 => (1e-6, 18.0),
                1 => (0.5, 42.0),
                _ => (2.0, 25.0),
            };
            field.advance(dt, v);
            let (u, l) = field.gust_components();
            us.push(u);
            vs.push(l);
        }
        let (su, sv) = (std_dev(&us), std_dev(&vs));
        assert!((su / sigma - 1.0).abs() < 0.04, "longitudinal std {su}");
        assert!((sv / sigma - 1.0).abs() < 0.04, "lateral std {sv}");
    }

    #[test]
    fn autocorrelation_time_is_length_over_speed() {
        // V = 25 m/s, L = 250 m: T = 10 s; sampled every 1 s.
        let (us, vs) = record(&dryden(1.0, 250.0), 99, 300_000, 1.0, 25.0);
        // Longitudinal: ρ(τ) = e^{−τ/T}; ρ(1 s) = e^{−0.1} = 0.905, ρ(T) = e^{−1} = 0.368.
        let rho1 = autocorrelation(&us, 1);
        let rho_t = autocorrelation(&us, 10);
        assert!((rho1 - (-0.1_f64).exp()).abs() < 0.01, "ρu(1 s) = {rho1}");
        assert!((rho_t - (-1.0_f64).exp()).abs() < 0.03, "ρu(T) = {rho_t}");
        // The e-folding lag, found from the sample, is T within 15 %.
        let e_fold = (1..60)
            .find(|&lag| autocorrelation(&us, lag) < (-1.0_f64).exp())
            .unwrap();
        assert!((9..=12).contains(&e_fold), "e-folding lag {e_fold} s");
        // Lateral: ρ(τ) = (1 − τ/(2T))e^{−τ/T}: ρ(T) = e^{−1}/2 = 0.184, zero at τ = 2T, negative
        // beyond with a minimum of −e^{−3}/2 = −0.025 at τ = 3T.
        let rho_v_t = autocorrelation(&vs, 10);
        let rho_v_2t = autocorrelation(&vs, 20);
        let rho_v_3t = autocorrelation(&vs, 30);
        // Bands: about three standard errors at this record length (measured over four seeds the
        // deviations are below 0.005).
        assert!(
            (rho_v_t - 0.5 * (-1.0_f64).exp()).abs() < 0.02,
            "ρv(T) = {rho_v_t}"
        );
        assert!(rho_v_2t.abs() < 0.02, "ρv(2T) = {rho_v_2t}");
        assert!(
            (rho_v_3t + 0.5 * (-3.0_f64).exp()).abs() < 0.015,
            "ρv(3T) = {rho_v_3t}"
        );
    }

    #[test]
    fn discrete_transition_keeps_unit_covariance_exactly() {
        // Stationarity in closed form: Φ·I·Φᵀ + LLᵀ = I for every θ.
        for theta in [1e-9, 1e-5, 1e-3, 0.1, 0.49, 0.5, 1.0, 3.0, 50.0, 800.0] {
            let d = DiscreteDryden::new(theta);
            let [[a, b], [c, e]] = d.lateral_transition;
            let [[l11, _], [l21, l22]] = d.lateral_noise;
            let p00 = a * a + b * b + l11 * l11;
            let p01 = a * c + b * e + l11 * l21;
            let p11 = c * c + e * e + l21 * l21 + l22 * l22;
            assert!((p00 - 1.0).abs() < 1e-12, "θ {theta}: P00 {p00}");
            assert!(p01.abs() < 1e-12, "θ {theta}: P01 {p01}");
            assert!((p11 - 1.0).abs() < 1e-12, "θ {theta}: P11 {p11}");
            let pu = d.longitudinal_decay.powi(2) + d.longitudinal_noise.powi(2);
            assert!((pu - 1.0).abs() < 1e-12, "θ {theta}: Pu {pu}");
        }
        // The series branch agrees with the direct formula where both are accurate.
        let theta: f64 = 0.3;
        let s = exp_tail_from_cubic(2.0 * theta);
        let direct = (2.0 * theta).exp() - 1.0 - 2.0 * theta - 2.0 * theta * theta;
        assert!((s - direct).abs() < 1e-14, "{s} vs {direct}");
    }

    #[test]
    fn frozen_air_does_not_change_and_gusts_rotate_with_heading() {
        let params = WindParams {
            velocity_mps: [1.0, 2.0],
            ..dryden(1.0, 100.0)
        };
        let mut field = WindField::new(&params, 3);
        let before = field.gust_components();
        field.advance(0.0, 30.0);
        field.advance(1.0, 0.0);
        field.advance(f64::NAN, 30.0);
        assert_eq!(field.gust_components(), before);
        let (u, v) = before;
        let east = field.current(0.0);
        assert!((east - vec2(1.0 + u, 2.0 + v)).norm() < 1e-12);
        let north = field.current(std::f64::consts::FRAC_PI_2);
        assert!((north - vec2(1.0 - v, 2.0 + u)).norm() < 1e-12);
    }

    #[test]
    fn params_parse_from_toml_and_reject_unknown_fields() {
        let params: WindParams = toml::from_str(
            "velocity_mps = [3.0, -1.0]\nturbulence = { kind = \"dryden\", sigma_mps = 1.5, length_scale_m = 533.0 }",
        )
        .unwrap();
        assert_eq!(
            params,
            WindParams {
                velocity_mps: [3.0, -1.0],
                ..dryden(1.5, 533.0)
            }
        );
        assert_eq!(
            toml::from_str::<WindParams>("").unwrap(),
            WindParams::default()
        );
        let none: WindParams = toml::from_str("turbulence = { kind = \"none\" }").unwrap();
        assert_eq!(none.turbulence, Turbulence::None);
        for bad in [
            "speed = 3.0",
            "turbulence = { kind = \"dryden\", sigma_mps = 1.0, length_scale_m = 1.0, extra = 2 }",
            "turbulence = { kind = \"karman\" }",
        ] {
            assert!(toml::from_str::<WindParams>(bad).is_err(), "accepted {bad}");
        }
    }

    #[test]
    fn check_names_each_bad_value() {
        let mut problems = Problems::default();
        WindParams {
            velocity_mps: [f64::INFINITY, 0.0],
            ..dryden(-1.0, 0.0)
        }
        .check("wind", &mut problems);
        let keys: Vec<&str> = problems.0.iter().map(|p| p.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "wind.velocity_mps[0]",
                "wind.turbulence.sigma_mps",
                "wind.turbulence.length_scale_m"
            ]
        );
        let mut ok = Problems::default();
        dryden(1.5, 533.0).check("wind", &mut ok);
        assert!(ok.0.is_empty());
    }
}
