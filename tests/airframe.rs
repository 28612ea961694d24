//! The airframe against analytic oracles: exact circles and straight lines, eq. 12's heading
//! increment, the limits, the roll lag, wind drift, determinism and the Zeng–Zhang energy.
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use proptest::prelude::*;
use uavbs::core::airframe::{Actuation, Airframe, AirframeParams, AirframeState, FidelityModel};
use uavbs::core::config::Problems;
use uavbs::core::energy::{level_power_w, min_power_speed_mps, min_power_w, EnergyParams};
use uavbs::core::geometry::{unit, vec2, wrap_pi, Vec2};
use uavbs::core::wind::{Turbulence, WindParams};

const G: f64 = 9.80665;
const V: f64 = 30.0;

fn ideal() -> AirframeParams {
    AirframeParams {
        model: FidelityModel::Ideal,
        ..AirframeParams::default()
    }
}

fn realistic(roll_time_constant_s: f64) -> AirframeParams {
    AirframeParams {
        model: FidelityModel::Realistic,
        roll_time_constant_s,
        ..AirframeParams::default()
    }
}

fn start(heading: f64, speed: f64) -> AirframeState {
    AirframeState::level(vec2(100.0, -50.0), 50.0, heading, speed)
}

fn turn(lat: f64) -> Actuation {
    Actuation {
        lat_accel_mps2: lat,
        along_accel_mps2: 0.0,
    }
}

fn along(accel: f64) -> Actuation {
    Actuation {
        lat_accel_mps2: 0.0,
        along_accel_mps2: accel,
    }
}

/// Largest |distance to `centre` − `radius`| over `steps` steps of a constant command.
fn worst_radius_error(
    frame: &mut Airframe,
    command: Actuation,
    dt: f64,
    steps: usize,
    centre: Vec2,
    r: f64,
) -> f64 {
    (0..steps)
        .map(|_| {
            frame.step(command, dt);
            ((frame.state().position - centre).norm() - r).abs()
        })
        .fold(0.0, f64::max)
}

#[test]
fn ideal_constant_lateral_accel_traces_a_circle_of_radius_r() {
    for r in [400.0, 100.0] {
        let dt = 0.01;
        let a = V * V / r;
        // Eq. 12 turns atan(ΔT·a/V) per step, so the exact arcs lie on the circle of radius
        // R' = V·ΔT/atan(ΔT·a/V) = R·(1 + (ΔT·a/V)²/3 + …), which is R to 3e-4 m at ΔT = 0.01 s.
        let r_traced = V * dt / (dt * a / V).atan();
        assert!((r_traced - r).abs() < 1e-3, "R = {r}: traced {r_traced}");
        let s = start(0.3, V);
        let centre = s.position + r_traced * unit(0.3 + FRAC_PI_2);
        let mut frame = Airframe::new(&ideal(), s, 1);
        // 200 s: more than two laps of the 400 m circle.
        let worst = worst_radius_error(&mut frame, turn(a), dt, 20_000, centre, r_traced);
        assert!(worst < 1e-6, "R = {r}: radius error {worst} m");
    }
}

#[test]
fn ideal_arcs_at_one_second_stay_on_their_circle() {
    // ΔT = 1 s, a = V²/400: φ = atan(0.075) per step, R' = 30/atan(0.075) = 400.75 m.
    let a = V * V / 400.0;
    let r_traced = V / (a / V).atan();
    assert!((r_traced - 400.7489).abs() < 1e-4, "R' = {r_traced}");
    let s = start(-1.0, V);
    let centre = s.position + r_traced * unit(-1.0 + FRAC_PI_2);
    let mut frame = Airframe::new(&ideal(), s, 1);
    let worst = worst_radius_error(&mut frame, turn(a), 1.0, 300, centre, r_traced);
    assert!(worst < 1e-9, "radius error {worst} m");
}

#[test]
fn realistic_without_roll_lag_traces_the_exact_circle() {
    // τ = 0: bank = atan(a/g) at once, ψ̇ = g·tan(bank)/V = a/V = V/R exactly.
    for r in [400.0, 100.0] {
        let s = start(2.0, V);
        let centre = s.position + r * unit(2.0 + FRAC_PI_2);
        let mut frame = Airframe::new(&realistic(0.0), s, 1);
        let worst = worst_radius_error(&mut frame, turn(V * V / r), 1.0, 300, centre, r);
        assert!(worst < 1e-8, "R = {r}: radius error {worst} m");
        // A right turn (negative command) circles the centre on the right.
        let centre_right = s.position + r * unit(2.0 - FRAC_PI_2);
        let mut right = Airframe::new(&realistic(0.0), s, 1);
        let worst_right =
            worst_radius_error(&mut right, turn(-V * V / r), 1.0, 300, centre_right, r);
        assert!(
            worst_right < 1e-8,
            "R = {r}: right-turn radius error {worst_right} m"
        );
    }
}

#[test]
fn straight_flight_moves_v_t_exactly() {
    for params in [ideal(), realistic(0.5)] {
        let s = start(0.7, V);
        let mut frame = Airframe::new(&params, s, 1);
        let mut distance = 0.0;
        for _ in 0..100 {
            distance += frame.step(Actuation::default(), 1.0).distance_m;
        }
        let expected = s.position + 3000.0 * unit(0.7);
        assert!(
            (frame.state().position - expected).norm() < 1e-9,
            "{:?}",
            params.model
        );
        assert!(
            (distance - 3000.0).abs() < 1e-9,
            "{:?}: distance {distance}",
            params.model
        );
        assert_eq!(frame.state().altitude_m, 50.0);
        assert!((frame.state().ground_velocity - V * unit(0.7)).norm() < 1e-12);
    }
}

#[test]
fn ideal_heading_increment_is_exactly_eq_12() {
    for (a, speed, dt) in [
        (2.25, 30.0, 1.0),
        (9.23, 30.0, 1.0),
        (-30.0, 30.0, 1.0),
        (4.0, 22.0, 0.5),
        (1e3, 40.0, 2.0),
    ] {
        // Start near ±π so that some increments cross the wrap.
        let mut frame = Airframe::new(&ideal(), start(3.1, speed), 1);
        let before = frame.state().heading_rad;
        frame.step(turn(a), dt);
        let increment = wrap_pi(frame.state().heading_rad - before);
        let eq12 = (dt * a / speed).atan();
        assert!(
            (increment - eq12).abs() < 1e-14,
            "a {a}: {increment} vs {eq12}"
        );
    }
}

#[test]
fn ideal_heading_vector_stays_the_unit_vector_of_the_heading_over_a_long_flight() {
    // The ideal model turns its heading vector by rotations instead of taking sin_cos of the
    // heading: over 200,000 steps of changing turns (a day and a half at 1 Hz) it must still be
    // unit(heading) to rounding, seen through the still-air ground velocity.
    let mut frame = Airframe::new(&ideal(), start(0.3, V), 1);
    let mut worst_direction: f64 = 0.0;
    let mut worst_norm: f64 = 0.0;
    for k in 0..200_000 {
        let lat = 6.0 * (k as f64 * 0.013).sin() + if k % 97 == 0 { 40.0 } else { 0.0 };
        frame.step(turn(lat), 0.1);
        let s = frame.state();
        let direction = s.ground_velocity / s.ground_velocity.norm();
        let expected = vec2(s.heading_rad.cos(), s.heading_rad.sin());
        worst_direction = worst_direction.max((direction - expected).norm());
        worst_norm = worst_norm.max((s.ground_velocity.norm() / s.airspeed_mps - 1.0).abs());
    }
    assert!(
        worst_direction < 1e-11,
        "direction off by {worst_direction:e}"
    );
    assert!(worst_norm < 1e-11, "norm off by {worst_norm:e}");
}

#[test]
fn ideal_model_has_no_bank_limit() {
    // 1000 m/s² at 30 m/s: φ = atan(33.3) = 1.5408 rad in one 1 s step; the realised lateral
    // acceleration V·φ/ΔT = 46.2 m/s² is a coordinated bank of 78.0°, far beyond any bank limit.
    let mut frame = Airframe::new(&ideal(), start(0.0, V), 1);
    let report = frame.step(turn(1000.0), 1.0);
    assert!((frame.state().heading_rad - (1000.0_f64 / 30.0).atan()).abs() < 1e-15);
    assert_eq!(report.applied.lat_accel_mps2, 1000.0);
    let bank = (V * (1000.0_f64 / 30.0).atan() / G).atan();
    assert!((frame.coordinated_bank_rad() - bank).abs() < 1e-15);
    // No roll dynamics: the bank state stays where it started.
    assert_eq!(frame.state().bank_rad, 0.0);
    assert!(
        (bank.to_degrees() - 78.0).abs() < 0.05,
        "{}",
        bank.to_degrees()
    );
}

#[test]
fn along_accel_is_clamped_to_its_limit() {
    for (command, expected_speed) in [(10.0, 33.0), (-10.0, 27.0), (1.5, 31.5)] {
        for params in [ideal(), realistic(0.5)] {
            let mut frame = Airframe::new(&params, start(0.0, V), 1);
            let report = frame.step(along(command), 1.0);
            assert!(
                (frame.state().airspeed_mps - expected_speed).abs() < 1e-12,
                "{command}: {:?}",
                params.model
            );
            assert!((report.applied.along_accel_mps2 - (expected_speed - V)).abs() < 1e-12);
            // Straight with linear speed change: distance = mean speed · ΔT.
            assert!((report.distance_m - 0.5 * (V + expected_speed)).abs() < 1e-12);
        }
    }
}

#[test]
fn airspeed_limits_clamp_and_split_the_step() {
    for params in [ideal(), realistic(0.5)] {
        // 40 → 42 m/s after 2/3 s at +3 m/s², then 42 m/s: 40·⅔ + ½·3·(⅔)² + 42·⅓ = 41.3333 m.
        let mut fast = Airframe::new(&params, start(0.0, 40.0), 1);
        let report = fast.step(along(100.0), 1.0);
        assert_eq!(fast.state().airspeed_mps, 42.0);
        assert!(
            (report.distance_m - 124.0 / 3.0).abs() < 1e-12,
            "{}",
            report.distance_m
        );
        assert!((report.applied.along_accel_mps2 - 2.0).abs() < 1e-12);
        assert!((fast.state().position.x - 100.0 - 124.0 / 3.0).abs() < 1e-12);
        // 19 → 18 m/s after 1/3 s at −3 m/s²: 19·⅓ − ½·3·(⅓)² + 18·⅔ = 18.1667 m.
        let mut slow = Airframe::new(&params, start(0.0, 19.0), 1);
        let report = slow.step(along(-100.0), 1.0);
        assert_eq!(slow.state().airspeed_mps, 18.0);
        assert!(
            (report.distance_m - 109.0 / 6.0).abs() < 1e-12,
            "{}",
            report.distance_m
        );
        assert!((report.applied.along_accel_mps2 + 1.0).abs() < 1e-12);
    }
    // An initial airspeed outside the limits is clamped into them.
    let frame = Airframe::new(&ideal(), start(0.0, 100.0), 1);
    assert_eq!(frame.state().airspeed_mps, 42.0);
}

#[test]
fn realistic_bank_limit_caps_the_turn_rate() {
    let mut frame = Airframe::new(&realistic(0.5), start(0.0, V), 1);
    let mut report = Default::default();
    // 20 s = 40 τ: the bank has settled at the 45° limit to e^{−40}.
    for _ in 0..20 {
        report = frame.step(turn(1000.0), 1.0);
    }
    assert!((frame.state().bank_rad - FRAC_PI_4).abs() < 1e-12);
    assert!(
        (report.applied.lat_accel_mps2 - G).abs() < 1e-12,
        "g·tan 45° = g"
    );
    let before = frame.state().heading_rad;
    frame.step(turn(1000.0), 1.0);
    let rate = wrap_pi(frame.state().heading_rad - before);
    // ψ̇ = g·tan(45°)/V = 9.80665/30 = 0.326888 rad/s.
    assert!((rate - G / V).abs() < 1e-12, "turn rate {rate}");
    // The same limit holds to the right.
    let mut right = Airframe::new(&realistic(0.0), start(0.0, V), 1);
    right.step(turn(-1e6), 1.0);
    assert!((right.state().heading_rad + G / V).abs() < 1e-12);
}

#[test]
fn roll_lag_reaches_63_percent_after_one_time_constant() {
    let command_bank = 30.0_f64.to_radians();
    let lat = G * command_bank.tan();
    for substeps in [1, 7, 10, 100] {
        let params = AirframeParams {
            substeps,
            ..realistic(0.5)
        };
        let mut frame = Airframe::new(&params, start(0.0, V), 1);
        // One step of ΔT = τ = 0.5 s: b = b_c·(1 − e^{−1}) = 63.2 % whatever the substeps.
        frame.step(turn(lat), 0.5);
        let fraction = frame.state().bank_rad / command_bank;
        assert!(
            (fraction - (1.0 - (-1.0_f64).exp())).abs() < 1e-12,
            "substeps {substeps}: {fraction}"
        );
        assert!((fraction - 0.632).abs() < 1e-3);
        // Two more τ: 1 − e^{−3} = 95.0 %.
        frame.step(turn(lat), 1.0);
        let fraction = frame.state().bank_rad / command_bank;
        assert!(
            (fraction - (1.0 - (-3.0_f64).exp())).abs() < 1e-12,
            "substeps {substeps}: {fraction}"
        );
    }
}

#[test]
fn realistic_substeps_converge_with_roll_lag() {
    // With lag the turn rate varies inside a control step; each substep holds it at the rate of the
    // mean bank and mean airspeed, a second-order method. After a 20 s left-right turn sequence,
    // against 4000 substeps: 1 substep 1.54 m, 10 substeps 0.027 m, 20 substeps 0.0068 m.
    let run = |substeps: u32| {
        let params = AirframeParams {
            substeps,
            ..realistic(0.5)
        };
        let mut frame = Airframe::new(&params, start(0.0, V), 1);
        for k in 0..20 {
            let lat = if k < 10 { 6.0 } else { -9.0 };
            frame.step(turn(lat), 1.0);
        }
        frame.state().position
    };
    let reference = run(4000);
    let err10 = (run(10) - reference).norm();
    let err20 = (run(20) - reference).norm();
    assert!(err10 < 0.04, "10 substeps: {err10} m");
    let order = (err10 / err20).log2();
    assert!((order - 2.0).abs() < 0.2, "convergence order {order}");
}

fn windy(mut params: AirframeParams, wind: [f64; 2]) -> AirframeParams {
    params.wind = WindParams {
        velocity_mps: wind,
        turbulence: Turbulence::None,
    };
    params
}

#[test]
fn constant_wind_drifts_the_ground_track_by_w_t() {
    let w = vec2(5.0, -2.0);
    for params in [
        windy(ideal(), [5.0, -2.0]),
        windy(realistic(0.0), [5.0, -2.0]),
    ] {
        // Straight: ground track = V·t along the heading + w·t; ground speed constant.
        let s = start(0.7, V);
        let mut frame = Airframe::new(&params, s, 1);
        let mut distance = 0.0;
        for _ in 0..100 {
            distance += frame.step(Actuation::default(), 1.0).distance_m;
        }
        let ground_velocity = V * unit(0.7) + w;
        assert!((frame.state().position - (s.position + 100.0 * ground_velocity)).norm() < 1e-9);
        assert!((frame.state().ground_velocity - ground_velocity).norm() < 1e-12);
        assert!(
            (distance - 100.0 * ground_velocity.norm()).abs() < 1e-9,
            "{distance}"
        );
    }
    // Circling in wind: the circle's centre drifts with the air mass, w·t.
    let r = 400.0;
    let s = start(0.0, V);
    let mut frame = Airframe::new(&windy(realistic(0.0), [5.0, -2.0]), s, 1);
    let centre0 = s.position + r * unit(FRAC_PI_2);
    let mut worst: f64 = 0.0;
    for k in 1..=300 {
        frame.step(turn(V * V / r), 1.0);
        let centre = centre0 + k as f64 * w;
        worst = worst.max(((frame.state().position - centre).norm() - r).abs());
    }
    assert!(
        worst < 1e-8,
        "radius about the drifting centre off by {worst} m"
    );
}

#[test]
fn tailwind_path_is_the_ground_path() {
    // 10 m/s tailwind: 40 m of ground per second, and still 30 m of air (energy unchanged).
    let mut frame = Airframe::new(&windy(ideal(), [10.0, 0.0]), start(0.0, V), 1);
    let report = frame.step(Actuation::default(), 1.0);
    assert!((report.distance_m - 40.0).abs() < 1e-12);
    let still = Airframe::new(&ideal(), start(0.0, V), 1).step(Actuation::default(), 1.0);
    assert!((report.energy_j - still.energy_j).abs() < 1e-12);
}

fn turbulent(seed: u64) -> Vec<Vec2> {
    let mut params = realistic(0.5);
    params.wind = WindParams {
        velocity_mps: [2.0, 1.0],
        turbulence: Turbulence::Dryden {
            sigma_mps: 2.0,
            length_scale_m: 200.0,
        },
    };
    let mut frame = Airframe::new(&params, start(0.0, V), seed);
    (0..120)
        .map(|_| {
            frame.step(turn(2.25), 1.0);
            frame.state().position
        })
        .collect()
}

#[test]
fn turbulence_same_seed_same_trajectory_different_seed_differs() {
    let a = turbulent(11);
    assert_eq!(a, turbulent(11));
    let b = turbulent(12);
    let spread = a
        .iter()
        .zip(&b)
        .map(|(p, q)| (p - q).norm())
        .fold(0.0, f64::max);
    // σ = 2 m/s gusts over two minutes move the vehicle by tens of metres.
    assert!(
        spread > 10.0,
        "seeds 11 and 12 differ by at most {spread} m"
    );
    // Turbulence-free reference: the gusts do displace the vehicle.
    let mut calm = Airframe::new(&windy(realistic(0.5), [2.0, 1.0]), start(0.0, V), 11);
    for _ in 0..120 {
        calm.step(turn(2.25), 1.0);
    }
    assert!((calm.state().position - a[119]).norm() > 10.0);
}

#[test]
fn step_energy_is_zeng_zhang_power_times_time() {
    let energy = EnergyParams::default();
    // Straight at the minimum-power speed: 100.002 J per 1 s.
    let v_star = min_power_speed_mps(&energy);
    let mut frame = Airframe::new(&ideal(), start(0.0, v_star), 1);
    let report = frame.step(Actuation::default(), 1.0);
    assert!((report.energy_j - min_power_w(&energy)).abs() < 1e-9);
    assert!((report.energy_j - 100.002).abs() < 1e-3);
    // Circling R = 100 m at 30 m/s, exact (τ = 0): 25.0 + 75·(1 + (9/g)²) = 163.17 J per second.
    let mut circling = Airframe::new(&realistic(0.0), start(0.0, V), 1);
    let report = circling.step(turn(9.0), 1.0);
    let expected = level_power_w(&energy, V, 9.0);
    assert!(
        (report.energy_j - expected).abs() < 1e-9,
        "{} vs {expected}",
        report.energy_j
    );
    assert!((expected - 163.17).abs() < 0.01);
    // Ideal at ΔT = 1 s realises the lateral acceleration V·atan(a/V)/ΔT, not a.
    let mut ideal_circle = Airframe::new(&ideal(), start(0.0, V), 1);
    let report = ideal_circle.step(turn(9.0), 1.0);
    let realised = V * (9.0_f64 / V).atan();
    assert!((report.energy_j - level_power_w(&energy, V, realised)).abs() < 1e-9);
    // Custom coefficients are used.
    let doubled = EnergyParams {
        c1: 2.0 * energy.c1,
        ..energy
    };
    let mut frame = Airframe::new(&ideal(), start(0.0, V), 1).with_energy(doubled);
    let report = frame.step(Actuation::default(), 1.0);
    assert!((report.energy_j - level_power_w(&doubled, V, 0.0)).abs() < 1e-9);
}

#[test]
fn bad_inputs_change_nothing_and_do_not_panic() {
    for params in [ideal(), realistic(0.5)] {
        let mut frame = Airframe::new(&params, start(0.0, V), 1);
        let before = *frame.state();
        for dt in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let report = frame.step(turn(5.0), dt);
            assert_eq!(report.distance_m, 0.0);
            assert_eq!(*frame.state(), before);
        }
        // Non-finite command components count as zero: straight, constant speed.
        let nan = Actuation {
            lat_accel_mps2: f64::NAN,
            along_accel_mps2: f64::INFINITY,
        };
        let report = frame.step(nan, 1.0);
        assert!((frame.state().position - (before.position + vec2(V, 0.0))).norm() < 1e-12);
        assert_eq!(report.applied.along_accel_mps2, 0.0);
    }
    // substeps = 0 (rejected by check) runs as one substep.
    let params = AirframeParams {
        substeps: 0,
        ..realistic(0.0)
    };
    let mut frame = Airframe::new(&params, start(0.0, V), 1);
    frame.step(turn(2.25), 1.0);
    assert!((frame.state().heading_rad - 0.075).abs() < 1e-12);
}

#[test]
fn params_parse_from_toml_with_defaults() {
    let params: AirframeParams = toml::from_str(
        "model = \"realistic\"\nbank_limit_deg = 50.0\n[wind]\nvelocity_mps = [1.0, 2.0]\n\
         turbulence = { kind = \"dryden\", sigma_mps = 1.0, length_scale_m = 300.0 }",
    )
    .unwrap();
    assert_eq!(params.model, FidelityModel::Realistic);
    assert_eq!(params.bank_limit_deg, 50.0);
    assert_eq!(params.substeps, 10);
    assert_eq!(params.wind.velocity_mps, [1.0, 2.0]);
    assert_eq!(
        toml::from_str::<AirframeParams>("").unwrap(),
        AirframeParams::default()
    );
    let default = AirframeParams::default();
    assert_eq!(
        (
            default.min_airspeed_mps,
            default.max_airspeed_mps,
            default.max_along_accel_mps2,
            default.bank_limit_deg
        ),
        (18.0, 42.0, 3.0, 45.0)
    );
    assert_eq!(
        (
            default.roll_time_constant_s,
            default.substeps,
            default.model
        ),
        (0.5, 10, FidelityModel::Ideal)
    );
    for bad in [
        "model = \"exact\"",
        "bank_limit = 45.0",
        "[wind]\nspeed = 3.0",
    ] {
        assert!(
            toml::from_str::<AirframeParams>(bad).is_err(),
            "accepted {bad}"
        );
    }
}

#[test]
fn check_names_every_bad_value() {
    let mut problems = Problems::default();
    let bad = AirframeParams {
        min_airspeed_mps: 30.0,
        max_airspeed_mps: 20.0,
        max_along_accel_mps2: -1.0,
        bank_limit_deg: 90.0,
        roll_time_constant_s: f64::NAN,
        substeps: 0,
        wind: WindParams {
            velocity_mps: [0.0, 0.0],
            turbulence: Turbulence::Dryden {
                sigma_mps: 1.0,
                length_scale_m: -5.0,
            },
        },
        ..AirframeParams::default()
    };
    bad.check("airframe", &mut problems);
    let keys: Vec<&str> = problems.0.iter().map(|p| p.key.as_str()).collect();
    assert_eq!(
        keys,
        [
            "airframe.max_airspeed_mps",
            "airframe.max_along_accel_mps2",
            "airframe.bank_limit_deg",
            "airframe.roll_time_constant_s",
            "airframe.substeps",
            "airframe.wind.turbulence.length_scale_m",
        ]
    );
    assert!(
        problems.0[0].allowed.contains("min_airspeed_mps (30)"),
        "{}",
        problems.0[0].allowed
    );
    let mut ok = Problems::default();
    AirframeParams::default().check("airframe", &mut ok);
    assert!(ok.0.is_empty());
}

proptest! {
    #[test]
    fn limits_hold_for_any_command_sequence(
        realistic_model in any::<bool>(),
        commands in prop::collection::vec((-100.0..100.0_f64, -20.0..20.0_f64, 0.05..2.0_f64), 1..40),
    ) {
        let params = if realistic_model { realistic(0.5) } else { ideal() };
        let mut frame = Airframe::new(&params, start(0.0, V), 3);
        let limit = params.bank_limit_deg.to_radians();
        for (lat, acc, dt) in commands {
            let before = *frame.state();
            let report = frame.step(Actuation { lat_accel_mps2: lat, along_accel_mps2: acc }, dt);
            let s = *frame.state();
            prop_assert!((18.0..=42.0).contains(&s.airspeed_mps), "airspeed {}", s.airspeed_mps);
            prop_assert!(report.applied.along_accel_mps2.abs() <= 3.0 + 1e-12);
            if realistic_model {
                prop_assert!(s.bank_rad.abs() <= limit + 1e-12, "bank {}", s.bank_rad);
            }
            prop_assert!(s.heading_rad > -PI && s.heading_rad <= PI);
            prop_assert_eq!(s.altitude_m, 50.0);
            // The chord never exceeds the path, and the path never exceeds the speed limit.
            let chord = (s.position - before.position).norm();
            prop_assert!(chord <= report.distance_m + 1e-9, "chord {} > path {}", chord, report.distance_m);
            prop_assert!(report.distance_m <= 42.0 * dt + 1e-9);
            prop_assert!(report.energy_j.is_finite() && report.energy_j > 0.0);
        }
    }
}

/// Step response of eq. 11–12 guidance to a 30 m parallel offset from the line y = 0 (flown in
/// +x): the reference point is where the circle of radius L around the vehicle meets the line
/// ahead. A stand-in for core::guidance, to document docs/decisions.md §3's integration numbers.
fn guidance_accel(position: Vec2, heading: f64, look_ahead: f64) -> f64 {
    let reach = (look_ahead * look_ahead - position.y * position.y)
        .max(0.0)
        .sqrt();
    let line_of_sight = vec2(position.x + reach, 0.0) - position;
    let eta = wrap_pi(line_of_sight.y.atan2(line_of_sight.x) - heading);
    2.0 * V * V / look_ahead * eta.sin()
}

/// Overshoot (largest y > 0) over 120 s from y = −30 m, heading +x.
fn overshoot_exact_arcs(dt: f64) -> f64 {
    let mut frame = Airframe::new(
        &ideal(),
        AirframeState::level(vec2(0.0, -30.0), 50.0, 0.0, V),
        1,
    );
    let mut worst: f64 = 0.0;
    for _ in 0..(120.0 / dt).round() as usize {
        let s = *frame.state();
        frame.step(turn(guidance_accel(s.position, s.heading_rad, 60.0)), dt);
        worst = worst.max(frame.state().position.y);
    }
    worst
}

fn overshoot_forward_euler(dt: f64) -> f64 {
    let (mut position, mut heading) = (vec2(0.0, -30.0), 0.0);
    let mut worst: f64 = 0.0;
    for _ in 0..(120.0 / dt).round() as usize {
        let a = guidance_accel(position, heading, 60.0);
        position += V * dt * unit(heading);
        heading += (dt * a / V).atan();
        worst = worst.max(position.y);
    }
    worst
}

#[test]
fn exact_arcs_keep_the_guidance_step_response_near_theory_unlike_euler() {
    // Linear theory: ζ = 1/√2, overshoot e^{−π} = 4.3 % of 30 m = 1.30 m; the nonlinear law gives
    // 1.33 m at small steps. Measured with this stand-in: exact arcs 1.331 m at 0.01 s and 1.448 m at
    // 1 s; forward Euler 7.95 m at 1 s (docs/decisions.md §3 quotes ≈ 7.7 m; its reference-point construction may
    // differ) and 30.6 m at 2 s, more than the initial offset.
    let fine = overshoot_exact_arcs(0.01);
    let coarse = overshoot_exact_arcs(1.0);
    let euler = overshoot_forward_euler(1.0);
    let euler_2s = overshoot_forward_euler(2.0);
    assert!(
        (fine - 1.331).abs() < 0.01,
        "exact arcs at 0.01 s: {fine} m"
    );
    assert!(
        (coarse - 1.448).abs() < 0.01,
        "exact arcs at 1 s: {coarse} m"
    );
    assert!((euler - 7.95).abs() < 0.05, "Euler at 1 s: {euler} m");
    assert!(euler_2s > 30.0, "Euler at 2 s: {euler_2s} m");
}
