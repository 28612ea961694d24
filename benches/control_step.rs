//! One control step of one vehicle, and one airframe step. `cargo bench --bench control_step`.
//!
//! The vehicle steps run on states taken from real flights (the fleet is flown in process up
//! to the tick of interest), so the path queries see the hints they see in a run.
use criterion::{criterion_group, criterion_main, Criterion};
use std::convert::Infallible;
use std::hint::black_box;
use std::time::Duration;
use uavbs::core::airframe::{Actuation, Airframe, AirframeParams, AirframeState, FidelityModel};
use uavbs::core::config::{self, Config};
use uavbs::core::geometry::vec2;
use uavbs::core::mission::Stage;
use uavbs::core::wind::{Turbulence, WindParams};
use uavbs::engine::inproc::InProcessLink;
use uavbs::roles::lockstep::{run_lockstep, TickSink};
use uavbs::roles::messages::StateMsg;
use uavbs::roles::setup::Fleet;
use uavbs::roles::telemetry::TelemetryRow;
use uavbs::roles::vehicle::Vehicle;

struct Discard;

impl TickSink for Discard {
    type Error = Infallible;
    fn on_tick(&mut self, _rows: &[TelemetryRow]) -> Result<(), Infallible> {
        Ok(())
    }
}

/// Flies `config` up to `tick` and returns vehicle `vehicle` with the state it is about to see.
fn vehicle_at(config: &Config, vehicle: usize, tick: u64) -> (Vehicle, StateMsg) {
    let Fleet {
        mut plant,
        coordinator,
        vehicles,
        ..
    } = Fleet::build(config).expect("valid config");
    let mut link = InProcessLink::new(coordinator, vehicles);
    run_lockstep(&mut plant, &mut link, &mut Discard, tick, |_| true).expect("in process");
    let state = plant.sense(vehicle);
    (link.vehicles.swap_remove(vehicle), state)
}

fn follow(path: &str) -> Config {
    let text = format!(
        "[scenario]\nname = \"bench\"\n[mission]\nkind = \"follow_path\"\nduration_s = 600.0\n\
         initial = {{ position = [400.0, 0.0], heading_deg = 90.0 }}\npath = {path}\n"
    );
    config::parse("bench.toml", &text)
        .expect("valid follow config")
        .config
}

fn vehicle_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("vehicle_on_state");
    group
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    let paper = Config::paper();
    let cases = [
        (
            "circle",
            vehicle_at(
                &follow("{ kind = \"circle\", centre = [0.0, 0.0], radius_m = 400.0 }"),
                0,
                100,
            ),
        ),
        (
            "line",
            vehicle_at(
                &follow("{ kind = \"line\", from = [0.0, 0.0], to = [0.0, 100000.0] }"),
                0,
                100,
            ),
        ),
        // Serving area A: a GoTo law on its circle leg.
        ("serve_a_circle", vehicle_at(&paper, 0, 400)),
        // Mid-transfer: the group polyline of eq. 16 (≈ 3500 vertices), queried near its hint.
        ("group_polyline", vehicle_at(&paper, 0, 720)),
    ];
    for (name, (vehicle, state)) in cases {
        let mut vehicle = vehicle;
        let stage = Stage::from_code(vehicle.on_state(&state).stage).expect("known stage");
        println!("vehicle_on_state/{name}: stage {}", stage.name());
        group.bench_function(name, |b| b.iter(|| vehicle.on_state(black_box(&state))));
    }
    group.finish();
}

fn airframe_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("airframe_step");
    group
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    let realistic = AirframeParams {
        model: FidelityModel::Realistic,
        ..AirframeParams::default()
    };
    let windy = AirframeParams {
        wind: WindParams {
            velocity_mps: [5.0, 3.0],
            turbulence: Turbulence::Dryden {
                sigma_mps: 1.5,
                length_scale_m: 533.0,
            },
        },
        ..realistic
    };
    let ideal = AirframeParams {
        model: FidelityModel::Ideal,
        ..AirframeParams::default()
    };
    let command = Actuation {
        lat_accel_mps2: 2.25,
        along_accel_mps2: 0.1,
    };
    for (name, params) in [
        ("ideal", ideal),
        ("realistic", realistic),
        ("realistic_dryden", windy),
    ] {
        let mut frame = Airframe::new(
            &params,
            AirframeState::level(vec2(400.0, 0.0), 50.0, 1.57, 30.0),
            1,
        );
        let mut speeding_up = false;
        group.bench_function(name, |b| {
            b.iter(|| {
                // Alternate the along-track command so the airspeed stays inside its limits
                // (a clamped speed would take a cheaper branch).
                speeding_up = !speeding_up;
                let along = if speeding_up {
                    command.along_accel_mps2
                } else {
                    -command.along_accel_mps2
                };
                frame.step(
                    black_box(Actuation {
                        along_accel_mps2: along,
                        ..command
                    }),
                    1.0,
                )
            })
        });
    }
    group.finish();
}

/// A vehicle's first query on a new path has no hint: the closest point of the paper's whole
/// group path (4,805 segments) from each hexagon slot's start, and from far off the path.
fn unhinted_closest_point(c: &mut Criterion) {
    let plan = uavbs::core::mission::MissionPlan::from_config(&Config::paper()).expect("valid");
    let uavbs::core::mission::PlanKind::Formation(f) = &plan.kind else {
        unreachable!("the paper scenario is a formation")
    };
    let path = uavbs::core::path::Path::Polyline(f.group_path.clone());
    let mut group = c.benchmark_group("unhinted_closest_point");
    group
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    let start = f.group_path.points()[0];
    let queries: Vec<_> = f.slot_offsets.iter().map(|o| start + o).collect();
    group.bench_function("paper group path, from the 6 slots", |b| {
        b.iter(|| {
            for q in &queries {
                black_box(path.closest(black_box(q), None));
            }
        })
    });
    let far = vec2(-40_000.0, 25_000.0);
    group.bench_function("paper group path, from 40 km away", |b| {
        b.iter(|| black_box(path.closest(black_box(&far), None)))
    });
    group.finish();
}

criterion_group!(benches, vehicle_step, airframe_step, unhinted_closest_point);
criterion_main!(benches);
