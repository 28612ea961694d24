//! The in-memory picture of one run directory: `summary.json` as typed structs and the telemetry
//! of the vehicles that will be plotted, plus fleet-wide aggregates for the ones that will not.
//!
//! Reading is streaming: a 10,000-vehicle telemetry file is never held in memory, only the
//! [`MAX_PLOTTED_VEHICLES`] selected tracks and one aggregate per control step.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Deserialize;
use serde_json::Value;

use super::ReportError;

/// At most this many vehicles' tracks are kept and plotted; larger fleets are sampled evenly by id
/// and every figure says how many of how many are shown.
pub const MAX_PLOTTED_VEHICLES: usize = 50;

/// The telemetry columns of the run-directory contract (`/work/shared/tools/check_run.py`).
pub const TELEMETRY_COLUMNS: [&str; 15] = [
    "t_s",
    "vehicle",
    "stage",
    "x_m",
    "y_m",
    "z_m",
    "heading_rad",
    "speed_mps",
    "lat_accel_mps2",
    "along_accel_mps2",
    "ref_x_m",
    "ref_y_m",
    "vp_x_m",
    "vp_y_m",
    "tracking_error_m",
];

/// Mission stage of one telemetry row (the `stage` column).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Stage {
    /// Circling its start point before the formation exists.
    Start,
    /// Straight line to its assigned slot.
    Transit,
    /// Circling its slot in mission area A.
    ServeA,
    /// Catching its moving virtual point.
    Join,
    /// Tracking the moving virtual point along the group path.
    Transfer,
    /// Circling its slot in the new area.
    ServeB,
    /// Single-vehicle path following.
    Follow,
    /// Circling without a slot (more vehicles than slots, or its slot was lost).
    Spare,
    /// The vehicle stopped reporting (fault).
    Lost,
    /// A stage name this report does not know; shown as "other".
    Other,
}

impl Stage {
    /// Every stage in mission order, for legends and tables.
    pub const ALL: [Stage; 10] = [
        Stage::Start,
        Stage::Transit,
        Stage::ServeA,
        Stage::Join,
        Stage::Transfer,
        Stage::ServeB,
        Stage::Follow,
        Stage::Spare,
        Stage::Lost,
        Stage::Other,
    ];

    /// Parses the telemetry spelling; unknown names map to [`Stage::Other`] so that a newer
    /// engine's extra stage does not stop the report.
    pub fn parse(name: &str) -> Stage {
        match name.trim() {
            "start" => Stage::Start,
            "transit" => Stage::Transit,
            "serve_a" => Stage::ServeA,
            "join" => Stage::Join,
            "transfer" => Stage::Transfer,
            "serve_b" => Stage::ServeB,
            "follow" => Stage::Follow,
            "spare" => Stage::Spare,
            "lost" => Stage::Lost,
            _ => Stage::Other,
        }
    }

    /// The telemetry spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Start => "start",
            Stage::Transit => "transit",
            Stage::ServeA => "serve_a",
            Stage::Join => "join",
            Stage::Transfer => "transfer",
            Stage::ServeB => "serve_b",
            Stage::Follow => "follow",
            Stage::Spare => "spare",
            Stage::Lost => "lost",
            Stage::Other => "other",
        }
    }

    /// True for the stages in which the vehicle circles a fixed centre.
    pub fn is_circling(self) -> bool {
        matches!(self, Stage::Start | Stage::ServeA | Stage::ServeB)
    }
}

/// One telemetry row of one vehicle (the columns the report uses).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Simulated time, s.
    pub t_s: f64,
    /// Mission stage.
    pub stage: Stage,
    /// Position east, m.
    pub x_m: f64,
    /// Position north, m.
    pub y_m: f64,
    /// Heading, rad.
    pub heading_rad: f64,
    /// Ground speed, m/s.
    pub speed_mps: f64,
    /// Lateral (guidance) acceleration, m/s².
    pub lat_accel_mps2: f64,
    /// Along-track (error feedback) acceleration, m/s².
    pub along_accel_mps2: f64,
    /// Guidance reference point, m.
    pub ref_x_m: f64,
    /// Guidance reference point, m.
    pub ref_y_m: f64,
    /// Virtual point (circle centre while circling, moving point in transfer), m.
    pub vp_x_m: f64,
    /// Virtual point, m.
    pub vp_y_m: f64,
    /// Tracking error, m.
    pub tracking_error_m: f64,
}

/// The telemetry of one plotted vehicle, sorted by time.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleTrack {
    /// Vehicle id (the `vehicle` column).
    pub vehicle: usize,
    /// Rows in time order.
    pub samples: Vec<Sample>,
}

/// Fleet-wide tracking error at one control step, over every vehicle (plotted or not).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FleetErrorPoint {
    /// Simulated time, s.
    pub t_s: f64,
    /// Mean tracking error over the vehicles that reported at this step, m.
    pub mean_m: f64,
    /// Largest tracking error at this step, m.
    pub max_m: f64,
    /// How many vehicles reported at this step.
    pub vehicles: usize,
}

/// One assignment event (paper Table 4).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct Assignment {
    /// When the coordinator assigned, s.
    pub t_s: Option<f64>,
    /// Vehicle positions at that time, indexed by vehicle.
    pub positions: Vec<[f64; 2]>,
    /// Slot positions, indexed by slot.
    pub slots: Vec<[f64; 2]>,
    /// Chosen `[vehicle, slot]` pairs.
    pub pairs: Vec<[usize; 2]>,
    /// Sum of straight-line leg lengths, m.
    pub total_distance_m: Option<f64>,
    /// The assignment's objective value.
    pub cost: Option<f64>,
}

/// Statistics of one stage of one vehicle (paper Table 5).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct StageStats {
    /// Vehicle id.
    pub vehicle: Value,
    /// Stage name (telemetry spelling).
    pub name: String,
    /// Stage start, s.
    pub t_start_s: Option<f64>,
    /// Stage end, s.
    pub t_end_s: Option<f64>,
    /// Mean tracking error, m.
    pub mean_tracking_error_m: Option<f64>,
    /// Largest tracking error, m.
    pub max_tracking_error_m: Option<f64>,
    /// Mean lateral acceleration (of its magnitude), m/s².
    pub mean_lateral_accel_mps2: Option<f64>,
    /// Largest lateral acceleration magnitude, m/s² (not in the contract; shown when present).
    pub max_lateral_accel_mps2: Option<f64>,
    /// Telemetry rows in the stage (not in the contract; shown when present).
    pub samples: Option<f64>,
}

/// Formation quality over one window of stages; `null` figures (no samples) read as `None`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct FormationFigures {
    /// Rows in the window (not in the contract; shown when present).
    pub samples: Option<f64>,
    /// Mean distance vehicle–virtual point, m.
    pub mean_position_error_m: Option<f64>,
    /// Largest distance vehicle–virtual point, m.
    pub max_position_error_m: Option<f64>,
    /// Vehicle pairs measured (shown when present).
    pub pair_samples: Option<f64>,
    /// Mean |‖p_i−p_j‖ − ‖vp_i−vp_j‖| over pairs, m.
    pub mean_relative_distance_error_m: Option<f64>,
    /// Largest relative distance error, m (shown when present).
    pub max_relative_distance_error_m: Option<f64>,
}

/// One stage of `formation.stages`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct StageFormationFigures {
    /// Stage name (telemetry spelling).
    pub stage: String,
    #[serde(flatten)]
    pub figures: FormationFigures,
}

/// `formation`: the figures over the moving structure's window (`window`, e.g.
/// "join+transfer"; older runs: the transfer only, without a name), and per stage of it.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct FormationStats {
    /// The stages the top-level figures cover (not in the contract; shown when present).
    pub window: Option<String>,
    #[serde(flatten)]
    pub figures: FormationFigures,
    /// The same figures per stage of the window (not in the contract; shown when present).
    pub stages: Vec<StageFormationFigures>,
}

/// Traffic of one message class.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct MessageStats {
    /// Messages sent.
    pub count: Option<f64>,
    /// Payload bytes sent.
    pub bytes: Option<f64>,
    /// Messages per vehicle per simulated second.
    pub per_vehicle_per_s: Option<f64>,
    /// Payload bytes per simulated second (shown when present).
    pub bytes_per_s: Option<f64>,
    /// Messages lost.
    pub lost: Option<f64>,
}

/// Delivery latency percentiles of one message class, ns.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct LatencyStats {
    /// Delivered messages measured (shown when present).
    pub samples: Option<f64>,
    /// Median, ns.
    pub p50: Option<f64>,
    /// 99th percentile, ns.
    pub p99: Option<f64>,
    /// 99.9th percentile, ns.
    pub p999: Option<f64>,
    /// Largest, ns.
    pub max: Option<f64>,
}

/// One injected fault.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct Fault {
    /// When it was injected, s.
    pub t_s: Option<f64>,
    /// What was done (e.g. "kill").
    pub kind: String,
    /// What it was done to: a role name (`vehicle`, `coordinator`, `plant`) or a vehicle id.
    pub target: Value,
    /// Which one of the role, for `vehicle`.
    pub id: Option<u64>,
    /// How long until the system noticed, ms.
    pub detected_after_ms: Option<f64>,
    /// How long until the formation recovered, s.
    pub recovered_after_s: Option<f64>,
    /// What happened, in words.
    pub detail: String,
}

impl Fault {
    /// "vehicle 3", "coordinator".
    pub fn target_text(&self) -> String {
        match self.id {
            Some(id) => format!("{} {id}", value_text(&self.target)),
            None => value_text(&self.target),
        }
    }

    /// "kill vehicle 3"-style label for legends.
    pub fn label(&self) -> String {
        format!("{} {}", self.kind, self.target_text())
    }

    /// "kill v3"-style label for the marker on a plot (short: it sits beside a line);
    /// "kill coordinator" for the other roles.
    pub fn marker_label(&self) -> String {
        match self.vehicle() {
            Some(v) => format!("{} v{v}", self.kind),
            None => self.label(),
        }
    }

    /// The vehicle the fault hit, if it hit one: `target: "vehicle", id: 3` or `target: 3`.
    pub fn vehicle(&self) -> Option<usize> {
        match (&self.target, self.id) {
            (Value::String(t), Some(id)) if t == "vehicle" => Some(id as usize),
            (Value::Number(n), _) => n.as_u64().map(|n| n as usize),
            _ => None,
        }
    }
}

/// `summary.json`. Every part may be missing (it then renders as "—"), so that a partial run
/// still gets a report; the contract checker is what insists on completeness.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Summary {
    /// Scenario name or description (string or object).
    pub scenario: Value,
    /// Engine that produced the run.
    pub engine: Value,
    /// Vehicle count (or list of vehicles).
    pub vehicles: Value,
    /// Simulated time, s.
    pub sim_time_s: Option<f64>,
    /// Wall-clock time, s.
    pub wall_time_s: Option<f64>,
    /// Assignment events.
    pub assignments: Vec<Assignment>,
    /// Per-vehicle, per-stage statistics.
    pub stages: Vec<StageStats>,
    /// Formation quality.
    pub formation: FormationStats,
    /// Energy per vehicle, J (`None` where the file holds null).
    pub energy_j: Vec<Option<f64>>,
    /// Distance flown per vehicle, m.
    pub distance_m: Vec<Option<f64>>,
    /// Polyline of the formation centre's path.
    pub group_path: Vec<[f64; 2]>,
    /// Message counts per class.
    pub messages: BTreeMap<String, MessageStats>,
    /// Latency percentiles per class.
    pub latency_ns: BTreeMap<String, LatencyStats>,
    /// Injected faults.
    pub faults: Vec<Fault>,
    /// What the radio did (`links`, docs/links.md), as written; null with ideal links.
    pub links: Value,
    /// `[t_s, msgs_per_s]` series per class.
    pub message_rate: BTreeMap<String, Vec<[f64; 2]>>,
    /// `[bucket_upper_ns, count]` per class.
    pub latency_histogram_ns: BTreeMap<String, Vec<[f64; 2]>>,
    /// Top-level fields this report has no special place for (shown generically).
    pub extra: BTreeMap<String, Value>,
    /// `formation` as written, so that fields beyond the contract are shown too.
    pub formation_raw: Value,
}

/// The top-level fields [`Summary`] decodes; the rest go to [`Summary::extra`].
const KNOWN_FIELDS: [&str; 18] = [
    "links",
    "scenario",
    "engine",
    "vehicles",
    "sim_time_s",
    "wall_time_s",
    "assignments",
    "stages",
    "formation",
    "energy_j",
    "distance_m",
    "group_path",
    "messages",
    "latency_ns",
    "faults",
    "message_rate",
    // The bin width of `message_rate` (its points say it too).
    "message_rate_bin_s",
    "latency_histogram_ns",
];

impl Summary {
    /// Parses `summary.json` text. Each top-level field is decoded on its own so that an error
    /// names the field; the `Err` is `(field, message)`.
    pub fn from_json(text: &str) -> Result<Summary, (String, String)> {
        let root: Value =
            serde_json::from_str(text).map_err(|e| ("(whole file)".to_string(), e.to_string()))?;
        let Value::Object(map) = root else {
            return Err((
                "(whole file)".to_string(),
                "expected a JSON object at the top level".to_string(),
            ));
        };
        fn field<T: DeserializeOwned + Default>(
            map: &serde_json::Map<String, Value>,
            key: &str,
        ) -> Result<T, (String, String)> {
            match map.get(key) {
                None | Some(Value::Null) => Ok(T::default()),
                Some(v) => {
                    serde_json::from_value(v.clone()).map_err(|e| (key.to_string(), e.to_string()))
                }
            }
        }
        Ok(Summary {
            scenario: map.get("scenario").cloned().unwrap_or(Value::Null),
            engine: map.get("engine").cloned().unwrap_or(Value::Null),
            vehicles: map.get("vehicles").cloned().unwrap_or(Value::Null),
            sim_time_s: field(&map, "sim_time_s")?,
            wall_time_s: field(&map, "wall_time_s")?,
            assignments: field(&map, "assignments")?,
            stages: field(&map, "stages")?,
            formation: field(&map, "formation")?,
            energy_j: field(&map, "energy_j")?,
            distance_m: field(&map, "distance_m")?,
            group_path: field(&map, "group_path")?,
            messages: field(&map, "messages")?,
            latency_ns: field(&map, "latency_ns")?,
            faults: field(&map, "faults")?,
            links: map.get("links").cloned().unwrap_or(Value::Null),
            message_rate: field(&map, "message_rate")?,
            latency_histogram_ns: field(&map, "latency_histogram_ns")?,
            extra: map
                .iter()
                .filter(|(k, _)| !KNOWN_FIELDS.contains(&k.as_str()))
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect(),
            formation_raw: map.get("formation").cloned().unwrap_or(Value::Null),
        })
    }

    /// The fleet size the summary states (`vehicles` as a number or a list), else the length of
    /// the per-vehicle arrays.
    pub fn vehicle_count(&self) -> Option<usize> {
        match &self.vehicles {
            Value::Number(n) => n.as_u64().map(|n| n as usize),
            Value::Array(a) => Some(a.len()),
            _ => None,
        }
        .or_else(|| {
            let n = self.energy_j.len().max(self.distance_m.len());
            (n > 0).then_some(n)
        })
    }

    /// The scenario as one line of text (its `name` when it is an object).
    pub fn scenario_name(&self) -> String {
        match &self.scenario {
            Value::Object(m) => m
                .get("name")
                .map(value_text)
                .unwrap_or_else(|| "(unnamed scenario)".to_string()),
            v => value_text(v),
        }
    }
}

/// A JSON value as display text: strings without quotes, null as "—".
pub fn value_text(v: &Value) -> String {
    match v {
        Value::Null => "—".to_string(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// Everything the figures and the HTML page are drawn from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunData {
    /// `summary.json`.
    pub summary: Summary,
    /// Tracks of the plotted vehicles, ascending by id.
    pub tracks: Vec<VehicleTrack>,
    /// Vehicles in the run (plotted or not).
    pub vehicle_count: usize,
    /// Tracking error over the whole fleet per control step, in time order.
    pub fleet_error: Vec<FleetErrorPoint>,
}

impl RunData {
    /// Builds the data from in-memory rows `(vehicle, sample)`, selecting the plotted vehicles
    /// exactly as [`RunData::load`] does.
    pub fn from_samples(
        summary: Summary,
        rows: impl IntoIterator<Item = (usize, Sample)>,
    ) -> RunData {
        let mut collector = Collector::new(summary.vehicle_count());
        for (vehicle, sample) in rows {
            if collector.wants(vehicle) {
                collector.push_full(vehicle, sample);
            } else {
                collector.push_error(vehicle, sample.t_s, sample.tracking_error_m);
            }
        }
        collector.finish(summary)
    }

    /// Reads `summary.json` and `telemetry.csv` of a run directory.
    pub fn load(run_dir: &Path) -> Result<RunData, ReportError> {
        let summary_path = run_dir.join("summary.json");
        let text = std::fs::read_to_string(&summary_path).map_err(|source| ReportError::Io {
            path: summary_path.clone(),
            source,
        })?;
        let summary =
            Summary::from_json(&text).map_err(|(field, message)| ReportError::Summary {
                path: summary_path.clone(),
                field,
                message,
            })?;
        let telemetry_path = run_dir.join("telemetry.csv");
        let file = std::fs::File::open(&telemetry_path).map_err(|source| ReportError::Io {
            path: telemetry_path.clone(),
            source,
        })?;
        let mut collector = Collector::new(summary.vehicle_count());
        read_telemetry(
            std::io::BufReader::with_capacity(1 << 20, file),
            &telemetry_path,
            &mut collector,
        )?;
        Ok(collector.finish(summary))
    }

    /// "40 of 120 vehicles shown" when not every vehicle is plotted.
    pub fn sampling_note(&self) -> Option<String> {
        (self.tracks.len() < self.vehicle_count).then(|| {
            format!(
                "{} of {} vehicles shown (ids that are multiples of {})",
                self.tracks.len(),
                self.vehicle_count,
                plot_stride(self.vehicle_count)
            )
        })
    }

    /// The track of a vehicle, if it is plotted.
    pub fn track(&self, vehicle: usize) -> Option<&VehicleTrack> {
        self.tracks.iter().find(|t| t.vehicle == vehicle)
    }
}

/// Every `plot_stride(n)`-th vehicle id is plotted.
pub fn plot_stride(vehicle_count: usize) -> usize {
    vehicle_count.div_ceil(MAX_PLOTTED_VEHICLES).max(1)
}

/// Telemetry times are joined across vehicles on microseconds, so that 0.1 + 0.2 and 0.3 meet.
pub fn time_key(t_s: f64) -> i64 {
    (t_s * 1e6).round() as i64
}

struct Collector {
    /// `None`: fleet size unknown, keep everyone and sample at the end.
    stride: Option<usize>,
    tracks: BTreeMap<usize, Vec<Sample>>,
    fleet: HashMap<i64, (f64, f64, usize, f64)>,
    seen: HashSet<usize>,
}

impl Collector {
    fn new(vehicle_count: Option<usize>) -> Collector {
        Collector {
            stride: vehicle_count.map(plot_stride),
            tracks: BTreeMap::new(),
            fleet: HashMap::new(),
            seen: HashSet::new(),
        }
    }

    fn wants(&self, vehicle: usize) -> bool {
        self.stride.is_none_or(|s| vehicle.is_multiple_of(s))
    }

    fn push_error(&mut self, vehicle: usize, t_s: f64, error_m: f64) {
        self.seen.insert(vehicle);
        if !error_m.is_finite() {
            return;
        }
        let entry = self
            .fleet
            .entry(time_key(t_s))
            .or_insert((t_s, 0.0, 0, f64::NEG_INFINITY));
        entry.1 += error_m;
        entry.2 += 1;
        entry.3 = entry.3.max(error_m);
    }

    fn push_full(&mut self, vehicle: usize, sample: Sample) {
        self.push_error(vehicle, sample.t_s, sample.tracking_error_m);
        self.tracks.entry(vehicle).or_default().push(sample);
    }

    fn finish(self, summary: Summary) -> RunData {
        let vehicle_count = self.seen.len().max(summary.vehicle_count().unwrap_or(0));
        let stride = self.stride.unwrap_or_else(|| plot_stride(vehicle_count));
        let tracks = self
            .tracks
            .into_iter()
            .filter(|(v, _)| v.is_multiple_of(stride))
            .take(MAX_PLOTTED_VEHICLES)
            .map(|(vehicle, mut samples)| {
                samples.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
                VehicleTrack { vehicle, samples }
            })
            .collect();
        let mut fleet_error: Vec<FleetErrorPoint> = self
            .fleet
            .into_values()
            .map(|(t_s, sum, n, max)| FleetErrorPoint {
                t_s,
                mean_m: sum / n as f64,
                max_m: max,
                vehicles: n,
            })
            .collect();
        fleet_error.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        RunData {
            summary,
            tracks,
            vehicle_count,
            fleet_error,
        }
    }
}

fn read_telemetry<R: std::io::Read>(
    reader: R,
    path: &Path,
    collector: &mut Collector,
) -> Result<(), ReportError> {
    let mut csv = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(false)
        .from_reader(reader);
    let csv_err = |e: csv::Error| ReportError::Telemetry {
        path: path.to_path_buf(),
        line: e.position().map(|p| p.line()).unwrap_or(0),
        message: e.to_string(),
    };
    let header = csv.byte_headers().map_err(csv_err)?.clone();
    let index = |name: &'static str| header.iter().position(|h| h == name.as_bytes()).ok_or(name);
    let mut columns = [0usize; TELEMETRY_COLUMNS.len()];
    let mut missing = Vec::new();
    for (slot, name) in columns.iter_mut().zip(TELEMETRY_COLUMNS) {
        match index(name) {
            Ok(i) => *slot = i,
            Err(name) => missing.push(name),
        }
    }
    if !missing.is_empty() {
        return Err(ReportError::MissingColumns {
            path: path.to_path_buf(),
            columns: missing.join(", "),
        });
    }
    let [c_t, c_vehicle, c_stage, c_x, c_y, _c_z, c_heading, c_speed, c_lat, c_along, c_ref_x, c_ref_y, c_vp_x, c_vp_y, c_err] =
        columns;
    let mut record = csv::ByteRecord::new();
    while csv.read_byte_record(&mut record).map_err(csv_err)? {
        let line = record.position().map(|p| p.line()).unwrap_or(0);
        let field = |i: usize| -> Result<&str, ReportError> {
            let bytes = record.get(i).unwrap_or(b"");
            std::str::from_utf8(bytes).map_err(|_| ReportError::BadValue {
                path: path.to_path_buf(),
                line,
                column: column_name(&header, i),
                value: String::from_utf8_lossy(bytes).into_owned(),
                expected: "UTF-8 text",
            })
        };
        let number = |i: usize| -> Result<f64, ReportError> {
            let text = field(i)?;
            text.trim()
                .parse::<f64>()
                .map_err(|_| ReportError::BadValue {
                    path: path.to_path_buf(),
                    line,
                    column: column_name(&header, i),
                    value: text.to_string(),
                    expected: "a number (NaN allowed)",
                })
        };
        let vehicle_text = field(c_vehicle)?;
        let vehicle: usize = vehicle_text
            .trim()
            .parse()
            .map_err(|_| ReportError::BadValue {
                path: path.to_path_buf(),
                line,
                column: "vehicle".to_string(),
                value: vehicle_text.to_string(),
                expected: "a vehicle id, a non-negative integer",
            })?;
        let t_s = number(c_t)?;
        if !collector.wants(vehicle) {
            collector.push_error(vehicle, t_s, number(c_err)?);
            continue;
        }
        let sample = Sample {
            t_s,
            stage: Stage::parse(field(c_stage)?),
            x_m: number(c_x)?,
            y_m: number(c_y)?,
            heading_rad: number(c_heading)?,
            speed_mps: number(c_speed)?,
            lat_accel_mps2: number(c_lat)?,
            along_accel_mps2: number(c_along)?,
            ref_x_m: number(c_ref_x)?,
            ref_y_m: number(c_ref_y)?,
            vp_x_m: number(c_vp_x)?,
            vp_y_m: number(c_vp_y)?,
            tracking_error_m: number(c_err)?,
        };
        collector.push_full(vehicle, sample);
    }
    Ok(())
}

fn column_name(header: &csv::ByteRecord, i: usize) -> String {
    header
        .get(i)
        .map(|h| String::from_utf8_lossy(h).into_owned())
        .unwrap_or_else(|| format!("column {i}"))
}

/// A maximal run of consecutive samples of one stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageRun {
    /// The stage.
    pub stage: Stage,
    /// Index of the first sample.
    pub first: usize,
    /// Index one past the last sample.
    pub end: usize,
    /// Time of the first sample, s.
    pub t_start_s: f64,
    /// Time of the next run's first sample (or of this run's last sample when it is the last), s.
    pub t_end_s: f64,
}

/// Splits a track into runs of equal stage.
pub fn stage_runs(samples: &[Sample]) -> Vec<StageRun> {
    runs_of(samples.iter().map(|s| (s.t_s, s.stage)))
}

/// Runs of equal stage in a `(t_s, stage)` sequence (indices count its items).
fn runs_of(points: impl Iterator<Item = (f64, Stage)>) -> Vec<StageRun> {
    let mut runs: Vec<StageRun> = Vec::new();
    for (i, (t_s, stage)) in points.enumerate() {
        match runs.last_mut() {
            Some(run) if run.stage == stage => {
                run.end = i + 1;
                run.t_end_s = t_s;
            }
            _ => {
                if let Some(run) = runs.last_mut() {
                    run.t_end_s = t_s;
                }
                runs.push(StageRun {
                    stage,
                    first: i,
                    end: i + 1,
                    t_start_s: t_s,
                    t_end_s: t_s,
                });
            }
        }
    }
    runs
}

/// The fleet's stage timeline: at each sample time, the stage most of the vehicles are in
/// (vehicles that are lost vote only when all are; a tie goes to the later stage of the
/// mission, so that the timeline moves on when half the fleet has). Indices count the
/// distinct sample times.
pub fn fleet_stage_runs(tracks: &[VehicleTrack]) -> Vec<StageRun> {
    let mut votes: BTreeMap<i64, (f64, BTreeMap<Stage, usize>)> = BTreeMap::new();
    for track in tracks {
        for s in &track.samples {
            let slot = votes
                .entry(time_key(s.t_s))
                .or_insert_with(|| (s.t_s, BTreeMap::new()));
            *slot.1.entry(s.stage).or_default() += 1;
        }
    }
    runs_of(votes.into_values().map(|(t_s, stages)| {
        let flying = stages.iter().filter(|(s, _)| **s != Stage::Lost);
        let winner = flying
            .max_by_key(|(s, n)| (**n, **s))
            .or_else(|| stages.iter().next())
            .map(|(s, _)| *s)
            .unwrap_or(Stage::Other);
        (t_s, winner)
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t_s: f64, stage: Stage) -> Sample {
        Sample {
            t_s,
            stage,
            x_m: 0.0,
            y_m: 0.0,
            heading_rad: 0.0,
            speed_mps: 30.0,
            lat_accel_mps2: 0.0,
            along_accel_mps2: 0.0,
            ref_x_m: 0.0,
            ref_y_m: 0.0,
            vp_x_m: 0.0,
            vp_y_m: 0.0,
            tracking_error_m: t_s,
        }
    }

    #[test]
    fn the_fleet_timeline_follows_the_majority_of_the_flying_vehicles() {
        let track = |vehicle: usize, stages: &[Stage]| VehicleTrack {
            vehicle,
            samples: stages
                .iter()
                .enumerate()
                .map(|(k, &st)| sample(k as f64, st))
                .collect(),
        };
        use Stage::*;
        let tracks = [
            track(0, &[Start, Transit, Transit, ServeA, ServeA]),
            track(1, &[Start, Start, Transit, Transit, Lost]),
            track(2, &[Start, Start, ServeA, ServeA, Lost]),
        ];
        let runs = fleet_stage_runs(&tracks);
        let got: Vec<(Stage, f64, f64)> = runs
            .iter()
            .map(|r| (r.stage, r.t_start_s, r.t_end_s))
            .collect();
        // t=1: 2 of 3 still start; t=2: 2 in transit; t=4: the only one still flying.
        assert_eq!(
            got,
            vec![(Start, 0.0, 2.0), (Transit, 2.0, 3.0), (ServeA, 3.0, 4.0)]
        );
        let lost = [track(0, &[Lost, Lost])];
        assert_eq!(fleet_stage_runs(&lost)[0].stage, Lost);
        // A tie goes to the later stage.
        let tie = [track(0, &[Transit]), track(1, &[ServeA])];
        assert_eq!(fleet_stage_runs(&tie)[0].stage, ServeA);
    }

    #[test]
    fn stage_names_round_trip_and_unknown_is_other() {
        for stage in Stage::ALL.into_iter().filter(|s| *s != Stage::Other) {
            assert_eq!(Stage::parse(stage.as_str()), stage);
        }
        assert_eq!(Stage::parse("hover"), Stage::Other);
        // Every stage the engines write is known to the report (a spare vehicle once showed as
        // "other").
        for stage in crate::core::mission::Stage::ALL {
            assert_eq!(Stage::parse(stage.name()).as_str(), stage.name());
        }
    }

    #[test]
    fn stage_runs_abut_and_cover_the_track() {
        let stages = [
            Stage::Start,
            Stage::Start,
            Stage::Transit,
            Stage::ServeA,
            Stage::ServeA,
        ];
        let samples: Vec<_> = stages
            .iter()
            .enumerate()
            .map(|(i, s)| sample(i as f64, *s))
            .collect();
        let runs = stage_runs(&samples);
        assert_eq!(runs.len(), 3);
        assert_eq!((runs[0].first, runs[0].end, runs[0].t_end_s), (0, 2, 2.0));
        assert_eq!((runs[1].first, runs[1].end, runs[1].t_end_s), (2, 3, 3.0));
        assert_eq!((runs[2].first, runs[2].end, runs[2].t_end_s), (3, 5, 4.0));
    }

    #[test]
    fn large_fleet_is_sampled_and_fleet_error_covers_everyone() {
        let summary = Summary {
            vehicles: Value::from(120),
            ..Summary::default()
        };
        let rows =
            (0..120usize).flat_map(|v| (0..3).map(move |k| (v, sample(k as f64, Stage::Start))));
        let data = RunData::from_samples(summary, rows);
        assert_eq!(data.vehicle_count, 120);
        // stride = ceil(120 / 50) = 3 → ids 0, 3, …, 117
        assert_eq!(data.tracks.len(), 40);
        assert!(data.tracks.iter().all(|t| t.vehicle % 3 == 0));
        assert_eq!(data.fleet_error.len(), 3);
        assert!(data.fleet_error.iter().all(|p| p.vehicles == 120));
        assert_eq!(data.fleet_error[2].mean_m, 2.0);
        assert!(data.sampling_note().unwrap().starts_with("40 of 120"));
    }

    #[test]
    fn summary_error_names_the_field() {
        let err = Summary::from_json(r#"{"assignments": "none"}"#).unwrap_err();
        assert_eq!(err.0, "assignments");
        let ok = Summary::from_json(r#"{"energy_j": [1.5, null], "vehicles": 2}"#).unwrap();
        assert_eq!(ok.energy_j, vec![Some(1.5), None]);
        assert_eq!(ok.vehicle_count(), Some(2));
    }
}
