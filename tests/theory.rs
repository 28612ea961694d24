//! The guidance law and the plant against the analytic oracles of docs/decisions.md §3, flown through the
//! real fleet (follow_path mission, ideal airframe) and, where a tiny reference model documents a
//! design choice, against that model.
//!
//! Notation: V speed, L look-ahead, ΔT control step, y cross-track offset, ψ heading.
mod common;

use common::*;
use std::f64::consts::PI;
use uavbs::core::geometry::{unit, vec2, Vec2};
use uavbs::core::guidance::guide;
use uavbs::core::path::Path;
use uavbs::roles::telemetry::TelemetryRow;

const V: f64 = 30.0;
const L: f64 = 60.0;
const LINE: &str = "{ kind = \"line\", from = [0.0, 0.0], to = [100000.0, 0.0] }";

/// Linearised straight-line dynamics ÿ + 2(V/L)ẏ + 2(V/L)²y = 0.
fn natural_frequency() -> f64 {
    2f64.sqrt() * V / L
}
const DAMPING: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// Overshoot fraction of a second-order system released from rest: e^{−ζπ/√(1−ζ²)} (= e^{−π}).
fn theory_overshoot_fraction() -> f64 {
    (-DAMPING * PI / (1.0 - DAMPING * DAMPING).sqrt()).exp()
}

/// Time of that overshoot: π/(ω_n·√(1−ζ²)) (= πL/V = 6.283 s).
fn theory_peak_time_s() -> f64 {
    PI / (natural_frequency() * (1.0 - DAMPING * DAMPING).sqrt())
}

/// A vehicle flying parallel to the x axis at `offset_m`, released at t = 0.
fn parallel_offset(dt_s: f64, offset_m: f64, duration_s: f64) -> Vec<TelemetryRow> {
    Follow {
        dt_s,
        lookahead_m: L,
        speed_mps: V,
        position: [0.0, offset_m],
        heading_deg: 0.0,
        path: LINE,
        duration_s,
    }
    .fly()
}

/// (overshoot beyond the line in metres, time of the deepest sample). Samples are the plant's
/// state at the start of each step; the peak time is refined by a parabola through the three
/// samples around the minimum so that it does not carry a ΔT/2 quantisation error.
fn overshoot_and_peak_time(rows: &[TelemetryRow]) -> (f64, f64) {
    let (i, deepest) = rows
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.y_m.total_cmp(&b.1.y_m))
        .expect("rows");
    let mut t_peak = deepest.t_s;
    if i > 0 && i + 1 < rows.len() {
        let (ym, y0, yp) = (rows[i - 1].y_m, rows[i].y_m, rows[i + 1].y_m);
        let curvature = ym - 2.0 * y0 + yp;
        if curvature > 0.0 {
            let dt = rows[i + 1].t_s - rows[i].t_s;
            t_peak += 0.5 * dt * (ym - yp) / curvature;
        }
    }
    (-deepest.y_m, t_peak)
}

#[test]
fn straight_line_overshoot_and_natural_frequency_match_the_second_order_theory_at_small_steps() {
    let os_theory = theory_overshoot_fraction();
    assert!((os_theory - 0.0432).abs() < 1e-4, "e^-π = {os_theory}");
    assert!((theory_peak_time_s() - PI * L / V).abs() < 1e-12);
    // The 1 m step stays in the linear range; the 30 m step (sin η up to 0.5) does not quite,
    // which adds ≈ 0.1 percentage point of overshoot: measured 4.32 % vs 4.44 %.
    for (offset, rel_tol) in [(1.0, 0.005), (30.0, 0.05)] {
        for dt in [0.01, 0.02, 0.05] {
            let rows = parallel_offset(dt, offset, 40.0);
            let (overshoot, t_peak) = overshoot_and_peak_time(&rows);
            let fraction = overshoot / offset;
            println!("{offset} m step, ΔT = {dt}: overshoot {overshoot:.4} m ({:.3} %), peak at {t_peak:.3} s", 100.0 * fraction);
            assert_rel(
                &format!("overshoot fraction, {offset} m step, ΔT = {dt}"),
                fraction,
                os_theory,
                rel_tol,
            );
            // ω_n from the time of the peak, with the theoretical ζ; ζ from the overshoot.
            let omega_n = PI / (t_peak * (1.0 - DAMPING * DAMPING).sqrt());
            assert_rel(
                &format!("ω_n from t_peak, {offset} m step, ΔT = {dt}"),
                omega_n,
                natural_frequency(),
                0.05,
            );
            let log_os = fraction.ln();
            let zeta = -log_os / (PI * PI + log_os * log_os).sqrt();
            assert_rel(
                &format!("ζ from overshoot, {offset} m step, ΔT = {dt}"),
                zeta,
                DAMPING,
                0.05,
            );
        }
    }
    // The number docs/decisions.md §3 quotes: ≈ 1.33 m at small steps.
    let (overshoot_30, _) = overshoot_and_peak_time(&parallel_offset(0.01, 30.0, 40.0));
    assert_within(
        "30 m step overshoot at ΔT = 0.01 s (m)",
        overshoot_30,
        1.32,
        1.34,
    );
    assert_rel(
        "30 m step vs linear theory 30·e^-π",
        overshoot_30,
        30.0 * os_theory,
        0.03,
    );
}

/// The straight-line dynamics of the plant linearised at ΔT: per step the heading turns by
/// Δψ = ΔT·a/V with a = (2V²/L)·η and η = −y/L − ψ, and position follows the exact arc, so
/// y ← y + VΔT·(ψ + Δψ/2). Returns the deepest overshoot of a unit step.
fn linear_exact_arc_map_overshoot(dt_s: f64, steps: usize) -> f64 {
    let (mut y, mut psi, mut deepest) = (1.0f64, 0.0f64, 0.0f64);
    for _ in 0..steps {
        let turn = dt_s * 2.0 * V / L * (-y / L - psi);
        y += V * dt_s * (psi + 0.5 * turn);
        psi += turn;
        deepest = deepest.min(y);
    }
    -deepest
}

#[test]
fn straight_line_overshoot_at_one_second_steps() {
    // Measured 1.448 m (4.83 %). The linearised exact-arc map at ΔT = 1 s predicts 4.3945 %
    // (the sampled plant reproduces it for a 1 m step, below); the 30 m step adds the same kind
    // of nonlinear excess as at small steps, a little larger because the first step turns by a
    // full atan(ΔT·a/V). The "≈ 1.4 m" of docs/decisions.md §3 is this figure.
    let (overshoot_30, t_peak) = overshoot_and_peak_time(&parallel_offset(1.0, 30.0, 60.0));
    println!("30 m step, ΔT = 1 s: overshoot {overshoot_30:.4} m, peak at {t_peak:.3} s");
    assert_within(
        "30 m step overshoot at ΔT = 1 s (m)",
        overshoot_30,
        1.40,
        1.50,
    );
    assert_within("time of the overshoot at ΔT = 1 s (s)", t_peak, 4.5, 5.5);
    let map = linear_exact_arc_map_overshoot(1.0, 60);
    assert_rel(
        "linear exact-arc map at ΔT = 1 s vs hand value",
        map,
        0.043945,
        1e-4,
    );
    let (overshoot_1, _) = overshoot_and_peak_time(&parallel_offset(1.0, 1.0, 60.0));
    assert_rel(
        "1 m step at ΔT = 1 s vs linear exact-arc map",
        overshoot_1,
        map,
        2e-3,
    );
    // The map converges to the continuous theory as ΔT → 0.
    assert_rel(
        "linear map at ΔT = 0.001 s vs e^-π",
        linear_exact_arc_map_overshoot(0.001, 60_000),
        theory_overshoot_fraction(),
        2e-3,
    );
}

/// Forward Euler on the kinematics (ṗ = V·unit(ψ), ψ̇ = a/V) with the crate's guidance: what
/// the plant would do without exact arcs. Returns (deepest overshoot, max |y| over the last
/// 30 s of a 90 s flight).
fn forward_euler(dt_s: f64, offset_m: f64) -> (f64, f64) {
    let path = Path::line(vec2(0.0, 0.0), vec2(1e6, 0.0));
    let (mut p, mut psi) = (vec2(0.0, offset_m), 0.0f64);
    let (mut deepest, mut late) = (0.0f64, 0.0f64);
    let steps = (90.0 / dt_s).round() as usize;
    for k in 0..steps {
        let velocity: Vec2 = V * unit(psi);
        let a = guide(&path, &p, &velocity, L, None).lat_accel_mps2;
        p += velocity * dt_s;
        psi += dt_s * a / V;
        deepest = deepest.min(p.y);
        if (k + 1) as f64 * dt_s > 60.0 {
            late = late.max(p.y.abs());
        }
    }
    (-deepest, late)
}

#[test]
fn forward_euler_distorts_the_response_where_exact_arcs_do_not() {
    // At ΔT = 1 s: Euler 7.67 m (docs/decisions.md §3: ≈ 7.7 m), exact arcs 1.45 m.
    let (euler_1s, euler_1s_late) = forward_euler(1.0, 30.0);
    assert_within("Euler overshoot at ΔT = 1 s (m)", euler_1s, 7.5, 7.9);
    assert!(
        euler_1s_late < 1e-3,
        "Euler still converges at 1 s: late |y| {euler_1s_late}"
    );
    let (arc_1s, _) = overshoot_and_peak_time(&parallel_offset(1.0, 30.0, 60.0));
    assert!(
        euler_1s > 5.0 * arc_1s,
        "Euler {euler_1s} m vs arcs {arc_1s} m"
    );
    // At ΔT = 2 s (= L/V, where both linearised maps have an eigenvalue on the unit circle)
    // Euler never settles: measured a limit cycle of ≈ 21 m; the exact arcs settle.
    let (_, euler_2s_late) = forward_euler(2.0, 30.0);
    assert!(
        euler_2s_late > 15.0,
        "Euler at ΔT = 2 s, late max |y| = {euler_2s_late}"
    );
    let arc_2s = parallel_offset(2.0, 30.0, 90.0);
    let arc_2s_late = max(arc_2s.iter().filter(|r| r.t_s > 60.0).map(|r| r.y_m.abs()));
    assert!(
        arc_2s_late < 0.05,
        "exact arcs at ΔT = 2 s, late max |y| = {arc_2s_late}"
    );
    // Both integrators agree as ΔT → 0 (Euler's error is first order: 1.352 vs 1.331 m at 0.01 s).
    let (euler_small, _) = forward_euler(0.01, 30.0);
    let (arc_small, _) = overshoot_and_peak_time(&parallel_offset(0.01, 30.0, 40.0));
    assert_rel(
        "Euler vs arcs at ΔT = 0.01 s",
        euler_small,
        arc_small,
        0.025,
    );
}

/// Steady circling of the ideal plant around a circle of radius `r_path` (docs/decisions.md §3, derived):
/// a vehicle flying tangentially at radius r sees the reference on the path at angle α with
/// cos α = (r² + R² − L²)/(2rR), so a(r) = (2V²/L²)·(r − R·cos α). Each step turns the heading
/// by φ = atan(ΔT·a/V) at a constant rate, so the arcs close into a circle of radius VΔT/φ; the
/// steady state is the r where the two agree. Returns (r, a).
fn circle_fixed_point(r_path: f64, lookahead: f64, dt_s: f64) -> (f64, f64) {
    let accel = |r: f64| {
        let cos_alpha = ((r * r + r_path * r_path - lookahead * lookahead) / (2.0 * r * r_path))
            .clamp(-1.0, 1.0);
        2.0 * V * V / (lookahead * lookahead) * (r - r_path * cos_alpha)
    };
    // V·ΔT/atan(ΔT·a/V) > V²/a ≈ R at r = R, and the reference point stops existing at R + L/2.
    let mismatch = |r: f64| V * dt_s / (dt_s * accel(r) / V).atan() - r;
    let (mut lo, mut hi) = (r_path, r_path + lookahead / 2.0);
    assert!(
        mismatch(lo) > 0.0 && mismatch(hi) < 0.0,
        "bracket R = {r_path}, L = {lookahead}"
    );
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mismatch(mid) > 0.0 {
            lo = mid
        } else {
            hi = mid
        }
    }
    let r = 0.5 * (lo + hi);
    (r, accel(r))
}

/// Flies two laps of a circle from a point on it, tangentially; returns (mean r − R, mean
/// lateral acceleration, spread of r − R) over the last 30 s.
fn circle_steady_state(r_path: f64, lookahead: f64, dt_s: f64) -> (f64, f64, f64) {
    let path = format!("{{ kind = \"circle\", centre = [0.0, 0.0], radius_m = {r_path:?} }}");
    let duration_s = 2.0 * std::f64::consts::TAU * r_path / V + 60.0;
    let rows = Follow {
        dt_s,
        lookahead_m: lookahead,
        speed_mps: V,
        position: [r_path, 0.0],
        heading_deg: 90.0,
        path: &path,
        duration_s,
    }
    .fly();
    let late: Vec<&TelemetryRow> = rows.iter().filter(|r| r.t_s > duration_s - 30.0).collect();
    let error = mean(late.iter().map(|r| position(r).norm() - r_path));
    let spread = max(late
        .iter()
        .map(|r| (position(r).norm() - r_path - error).abs()));
    (error, mean(late.iter().map(|r| r.lat_accel_mps2)), spread)
}

#[test]
fn circle_steady_state_demands_centripetal_accel_and_matches_the_discrete_fixed_point() {
    for r_path in [100.0, 200.0, 400.0, 1000.0] {
        for lookahead in [30.0, 60.0, 100.0] {
            assert!(lookahead <= 2.0 * r_path);
            let centripetal = V * V / r_path;
            for dt in [0.05, 1.0] {
                let (error, accel, spread) = circle_steady_state(r_path, lookahead, dt);
                let case = format!("R = {r_path}, L = {lookahead}, ΔT = {dt}");
                assert!(spread < 1e-6, "{case}: not settled, spread {spread}");
                // Tolerances cover what is left of the entry transient after two laps (≤ 3e-7 relative).
                let (r_fixed, a_fixed) = circle_fixed_point(r_path, lookahead, dt);
                assert!(
                    (error - (r_fixed - r_path)).abs() < 1e-5,
                    "{case}: error {error} vs fixed point {}",
                    r_fixed - r_path
                );
                assert_rel(
                    &format!("{case}: accel vs fixed point"),
                    accel,
                    a_fixed,
                    1e-6,
                );
                // The fixed point is exactly the ideal plant's arc: a = V·tan(VΔT/r)/ΔT.
                assert_rel(
                    &format!("{case}: accel vs arc"),
                    accel,
                    V * (V * dt / r_fixed).tan() / dt,
                    2e-6,
                );
                if dt < 0.1 {
                    // Small steps: a → V²/R and the error → 0 (both O(ΔT²)); worst measured
                    // 0.007 % and 3.8 mm (R = 100, L = 100).
                    assert_rel(&format!("{case}: accel vs V²/R"), accel, centripetal, 1e-4);
                    assert!(error.abs() < 0.005, "{case}: error {error} m");
                } else {
                    // ΔT = 1 s: always outside, by less than L/2 and at most 1.5 m here.
                    assert!(error > 0.0 && error < 1.5, "{case}: error {error} m");
                    assert!(accel > centripetal, "{case}: {accel} vs {centripetal}");
                }
            }
        }
    }
    // The numbers docs/decisions.md §3 quotes for ΔT = 1 s, L = 60 (measured 0.0085 m / 2.2542 and 0.552 m / 9.226).
    let (error_400, accel_400, _) = circle_steady_state(400.0, 60.0, 1.0);
    assert!(error_400.abs() < 0.01, "R = 400 settles {error_400} m off");
    assert_within("R = 400 lateral accel at ΔT = 1 s", accel_400, 2.253, 2.255);
    let (error_100, accel_100, _) = circle_steady_state(100.0, 60.0, 1.0);
    assert_within(
        "R = 100 steady offset at ΔT = 1 s (m, outside)",
        error_100,
        0.50,
        0.60,
    );
    assert_within("R = 100 lateral accel at ΔT = 1 s", accel_100, 9.20, 9.25);
    // At ΔT = 0.1 s "both are ≈ exact": 0.08 mm and 5.4 mm.
    assert!(circle_steady_state(400.0, 60.0, 0.1).0.abs() < 1e-3);
    assert!(circle_steady_state(100.0, 60.0, 0.1).0.abs() < 0.01);
}

#[test]
fn capture_from_500_m_heading_away_turns_back_and_converges() {
    for (dt, t_capture_lo, t_capture_hi) in [(1.0, 50.0, 62.0), (0.05, 50.0, 62.0)] {
        let rows = Follow {
            dt_s: dt,
            lookahead_m: L,
            speed_mps: V,
            position: [0.0, 500.0],
            heading_deg: 90.0,
            path: LINE,
            duration_s: 200.0,
        }
        .fly();
        // Beyond L the reference is the closest path point, 500 m away and straight behind:
        // the demand is the full 2V²/L₁ with L₁ = 500 m, i.e. 3.6 m/s² (a 250 m turn radius).
        assert!(
            (rows[0].lat_accel_mps2.abs() - 2.0 * V * V / 500.0).abs() < 1e-9,
            "first demand {}",
            rows[0].lat_accel_mps2
        );
        // So the vehicle swings out to ≈ 820 m before it comes back.
        let farthest = max(rows.iter().map(|r| r.y_m));
        assert_within(
            &format!("farthest excursion at ΔT = {dt} (m)"),
            farthest,
            800.0,
            830.0,
        );
        // Time after which |y| < 1 m for good (measured 57 s at ΔT = 1, 59.75 s at 0.05).
        let last_outside = rows
            .iter()
            .rposition(|r| r.y_m.abs() >= 1.0)
            .expect("starts outside");
        let t_capture = rows[last_outside + 1].t_s;
        assert_within(
            &format!("capture time at ΔT = {dt} (s)"),
            t_capture,
            t_capture_lo,
            t_capture_hi,
        );
        // It crosses the line once, steeply, by less than 10 m (measured 6.9 / 8.0 m), then settles.
        let undershoot = -rows.iter().map(|r| r.y_m).fold(f64::INFINITY, f64::min);
        assert_within(
            &format!("overshoot of the line at ΔT = {dt} (m)"),
            undershoot,
            0.0,
            10.0,
        );
        let late = max(rows.iter().filter(|r| r.t_s > 100.0).map(|r| r.y_m.abs()));
        assert!(late < 1e-3, "ΔT = {dt}: still {late} m off after 100 s");
    }
}

/// Steady circling when the circle lies inside the look-ahead circle (L > distance + R): the
/// reference is a quarter turn ahead of the vehicle's bearing, LOS = (−r, R) for a vehicle at
/// (r, 0) flying +y, so a(r) = 2V²·r/(r² + R²); steady state where VΔT/atan(ΔT·a/V) = r.
fn inside_lookahead_fixed_point(r_path: f64, dt_s: f64) -> f64 {
    let accel = |r: f64| 2.0 * V * V * r / (r * r + r_path * r_path);
    let mismatch = |r: f64| V * dt_s / (dt_s * accel(r) / V).atan() - r;
    let (mut lo, mut hi) = (r_path, L - r_path);
    assert!(mismatch(lo) > 0.0 && mismatch(hi) < 0.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mismatch(mid) > 0.0 {
            lo = mid
        } else {
            hi = mid
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn lookahead_beyond_the_diameter_is_a_warning_and_the_vehicle_still_circles() {
    let path = "{ kind = \"circle\", centre = [0.0, 0.0], radius_m = 20.0 }";
    for (dt, expected_radius) in [(0.05, 20.04), (1.0, 32.22)] {
        let follow = Follow {
            dt_s: dt,
            lookahead_m: L,
            speed_mps: V,
            position: [20.0, 0.0],
            heading_deg: 90.0,
            path,
            duration_s: 300.0,
        };
        let validated = follow.validated();
        assert_eq!(validated.warnings.len(), 1, "{:?}", validated.warnings);
        let warning = &validated.warnings[0];
        assert!(warning.warning && warning.key == "mission.path.radius_m" && warning.value == "20");
        let text = warning.to_string();
        assert!(
            text.contains("line 13") && text.contains("lookahead_m = 60") && text.contains("≥ 30"),
            "{text}"
        );
        let rows = follow.fly();
        let radius = mean(
            rows.iter()
                .filter(|r| r.t_s > 200.0)
                .map(|r| position(r).norm()),
        );
        assert!(
            (radius - expected_radius).abs() < 0.01,
            "ΔT = {dt}: circles at {radius} m"
        );
        assert!(
            (radius - inside_lookahead_fixed_point(20.0, dt)).abs() < 1e-6,
            "ΔT = {dt}: {radius} vs fixed point"
        );
    }
}
