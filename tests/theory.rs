mod common;
use common::*;

fn circle_fixed_point(r_path: f64, l: f64, v: f64, dt: f64) -> (f64, f64) {
    // vehicle at radius r tangent; a(r); r = V dt / atan(dt a / V)
    let a_of = |r: f64| {
        let cos_alpha = ((r * r + r_path * r_path - l * l) / (2.0 * r * r_path)).clamp(-1.0, 1.0);
        2.0 * v * v / (l * l) * (r - r_path * cos_alpha)
    };
    let g = |r: f64| v * dt / (dt * a_of(r) / v).atan() - r;
    let (mut lo, mut hi) = (r_path - l / 2.0 + 1e-9, r_path + l / 2.0);
    println!("   g(lo) {} g(hi) {}", g(lo), g(hi));
    for _ in 0..200 { let m = 0.5 * (lo + hi); if g(m) * g(lo) > 0.0 { lo = m } else { hi = m } }
    let r = 0.5 * (lo + hi);
    (r, a_of(r))
}

#[test]
fn explore() {
    for dt in [0.01, 0.05, 0.1, 1.0] {
        for r in [100.0, 200.0, 400.0, 1000.0] {
            for l in [30.0, 60.0, 100.0] {
                let path = format!("{{ kind = \"circle\", centre = [0.0, 0.0], radius_m = {r:?} }}");
                let dur = 2.0 * std::f64::consts::TAU * r / 30.0 + 60.0;
                let f = Follow { dt_s: dt, lookahead_m: l, speed_mps: 30.0, position: [r, 0.0], heading_deg: 90.0, path: &path, duration_s: dur };
                let rows = f.fly();
                let late: Vec<_> = rows.iter().filter(|x| x.t_s > dur - 30.0).collect();
                let err = mean(late.iter().map(|x| position(x).norm() - r));
                let errspread = max(late.iter().map(|x| (position(x).norm() - r - err).abs()));
                let a = mean(late.iter().map(|x| x.lat_accel_mps2));
                let (rf, af) = circle_fixed_point(r, l, 30.0, dt);
                println!("dt {dt} R {r} L {l}: err {err:.5} (spread {errspread:.1e}) a {a:.5} (V2/R {:.5}); fixed point r-R {:.5} a {:.5}", 900.0/r, rf - r, af);
            }
        }
    }
}
