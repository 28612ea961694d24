//! Helpers shared by the integration tests: building configurations from TOML text the way a
//! user would write them, and flying them in process without touching the file system.
// Each test crate uses a different subset of these helpers.
#![allow(dead_code)]

pub mod binaries;
pub mod process;
pub mod realtime;
pub mod testbeds;

use std::convert::Infallible;
use uavbs::core::config::{self, Config, Validated, PAPER_HEXAGON_TOML};
use uavbs::core::geometry::{vec2, Vec2};
use uavbs::core::mission::Stage;
use uavbs::engine::inproc::InProcessLink;
use uavbs::roles::lockstep::{run_lockstep, TickSink};
use uavbs::roles::setup::Fleet;
use uavbs::roles::telemetry::TelemetryRow;

/// Keeps every telemetry row in memory.
#[derive(Default)]
pub struct CollectRows(pub Vec<TelemetryRow>);

impl TickSink for CollectRows {
    type Error = Infallible;

    fn on_tick(&mut self, rows: &[TelemetryRow]) -> Result<(), Infallible> {
        self.0.extend_from_slice(rows);
        Ok(())
    }
}

/// Flies `config` in process and returns its telemetry (state at the start of each step joined
/// with the command flown over it), vehicle rows of one tick adjacent.
pub fn fly(config: &Config) -> Vec<TelemetryRow> {
    let Fleet {
        plan,
        mut plant,
        coordinator,
        vehicles,
    } = Fleet::build(config).expect("a validated config compiles to a plan");
    let mut link = InProcessLink::new(coordinator, vehicles);
    let mut sink = CollectRows::default();
    run_lockstep(&mut plant, &mut link, &mut sink, plan.ticks, |_| true)
        .expect("the in-process engine cannot fail");
    sink.0
}

/// A single-vehicle `follow_path` scenario. `path` is the inline TOML table of the path, e.g.
/// `{ kind = "line", from = [0.0, 0.0], to = [100000.0, 0.0] }`.
pub struct Follow<'a> {
    pub dt_s: f64,
    pub lookahead_m: f64,
    pub speed_mps: f64,
    pub position: [f64; 2],
    pub heading_deg: f64,
    pub path: &'a str,
    pub duration_s: f64,
}

impl Follow<'_> {
    pub fn toml(&self) -> String {
        format!(
            "[scenario]\nname = \"theory\"\n\n[control]\ndt_s = {:?}\nlookahead_m = {:?}\ncruise_speed_mps = {:?}\n\n\
             [mission]\nkind = \"follow_path\"\nduration_s = {:?}\n\
             initial = {{ position = [{:?}, {:?}], heading_deg = {:?} }}\npath = {}\n",
            self.dt_s,
            self.lookahead_m,
            self.speed_mps,
            self.duration_s,
            self.position[0],
            self.position[1],
            self.heading_deg,
            self.path
        )
    }

    pub fn validated(&self) -> Validated {
        config::parse("follow.toml", &self.toml())
            .unwrap_or_else(|e| panic!("{e}\n{}", self.toml()))
    }

    pub fn fly(&self) -> Vec<TelemetryRow> {
        fly(&self.validated().config)
    }
}

/// The paper scenario with `--set`-style overrides applied to its text.
pub fn paper_with(overrides: &[&str]) -> Config {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    config::parse_with_overrides("paper-hexagon.toml", PAPER_HEXAGON_TOML, &overrides)
        .unwrap_or_else(|e| panic!("{e}"))
        .config
}

pub fn position(r: &TelemetryRow) -> Vec2 {
    vec2(r.x_m, r.y_m)
}

pub fn vp(r: &TelemetryRow) -> Vec2 {
    vec2(r.vp_x_m, r.vp_y_m)
}

/// The rows of one vehicle, in time order.
pub fn of_vehicle(rows: &[TelemetryRow], vehicle: u32) -> Vec<TelemetryRow> {
    rows.iter()
        .filter(|r| r.vehicle == vehicle)
        .copied()
        .collect()
}

/// Time of the first row of `vehicle` in `stage`.
pub fn stage_start(rows: &[TelemetryRow], vehicle: u32, stage: Stage) -> Option<f64> {
    rows.iter()
        .find(|r| r.vehicle == vehicle && r.stage == stage)
        .map(|r| r.t_s)
}

/// Time of the last row of `vehicle` in `stage`.
pub fn stage_end(rows: &[TelemetryRow], vehicle: u32, stage: Stage) -> Option<f64> {
    rows.iter()
        .rev()
        .find(|r| r.vehicle == vehicle && r.stage == stage)
        .map(|r| r.t_s)
}

pub fn mean(values: impl IntoIterator<Item = f64>) -> f64 {
    let (sum, n) = values
        .into_iter()
        .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    assert!(n > 0, "mean of no values");
    sum / n as f64
}

pub fn max(values: impl IntoIterator<Item = f64>) -> f64 {
    values.into_iter().fold(f64::NEG_INFINITY, f64::max)
}

/// |a − b| ≤ rel·|b|, with a message that shows both.
#[track_caller]
pub fn assert_rel(what: &str, measured: f64, theory: f64, rel: f64) {
    assert!(
        (measured - theory).abs() <= rel * theory.abs(),
        "{what}: measured {measured}, theory {theory}, off by {:.3} % (allowed {:.3} %)",
        100.0 * (measured - theory).abs() / theory.abs(),
        100.0 * rel
    );
}

/// lo ≤ value ≤ hi.
#[track_caller]
pub fn assert_within(what: &str, value: f64, lo: f64, hi: f64) {
    assert!(
        value >= lo && value <= hi,
        "{what}: {value} outside [{lo}, {hi}]"
    );
}
