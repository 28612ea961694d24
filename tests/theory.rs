mod common;
use common::*;

#[test]
fn explore() {
    for dt in [0.05, 1.0] {
        let f = Follow { dt_s: dt, lookahead_m: 60.0, speed_mps: 30.0, position: [0.0, 500.0], heading_deg: 90.0,
            path: "{ kind = \"line\", from = [0.0, 0.0], to = [100000.0, 0.0] }", duration_s: 200.0 };
        let rows = f.fly();
        let last_above = rows.iter().rposition(|r| r.y_m.abs() >= 1.0).unwrap();
        let maxy = max(rows.iter().map(|r| r.y_m));
        let miny = rows.iter().map(|r| r.y_m).fold(f64::INFINITY, f64::min);
        let t60 = rows.iter().find(|r| r.y_m.abs() < 60.0).unwrap().t_s;
        println!("capture dt {dt}: last |y|>=1 at {} ; max y {maxy:.2}; min y {miny:.3}; first within L at {t60}; max a {}", rows[last_above].t_s, max(rows.iter().map(|r| r.lat_accel_mps2.abs())));
        for r in rows.iter().step_by((5.0/dt) as usize).take(20) { print!("({:.0},{:.0},{:.0},{:.1}) ", r.t_s, r.x_m, r.y_m, r.lat_accel_mps2); }
        println!();
    }
    for dt in [0.05, 1.0] {
        for r in [20.0, 25.0, 29.0] {
            let path = format!("{{ kind = \"circle\", centre = [0.0, 0.0], radius_m = {r:?} }}");
            let f = Follow { dt_s: dt, lookahead_m: 60.0, speed_mps: 30.0, position: [r, 0.0], heading_deg: 90.0, path: &path, duration_s: 300.0 };
            let v = f.validated();
            println!("warnings: {:?}", v.warnings.iter().map(|w| w.to_string()).collect::<Vec<_>>());
            let rows = f.fly();
            let late: Vec<_> = rows.iter().filter(|x| x.t_s > 200.0).collect();
            println!("L>2R dt {dt} R {r}: mean radius {:.4} min {:.4} max {:.4} a {:.3}", mean(late.iter().map(|x| position(x).norm())),
              late.iter().map(|x| position(x).norm()).fold(f64::INFINITY, f64::min), max(late.iter().map(|x| position(x).norm())), mean(late.iter().map(|x| x.lat_accel_mps2)));
        }
    }
}
