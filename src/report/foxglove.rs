//! A run in Foxglove's standard schemas, to an MCAP file (`uavbs export mcap`, `uavbs run
//! --mcap`) and to the Foxglove SDK's WebSocket server (`uavbs run --foxglove`): the same
//! channels either way, built from what the run directory holds (config.toml, telemetry.csv,
//! summary.json), so that a recording made while the fleet flies and one exported afterwards
//! agree message for message.
//!
//! Channels (simulated time is the log time: t = 0 s is the Unix epoch):
//! - `/vehicle_N/transform` (foxglove.FrameTransform): frame `world` (x east, y north, z up,
//!   metres) to frame `vehicle_N`, per telemetry row;
//! - `/vehicle_N/pose` (foxglove.PoseInFrame): the same pose in `world`;
//! - `/vehicle_N/fix` (foxglove.LocationFix): WGS84 through `[scenario] origin`; absent when
//!   the scenario has no origin;
//! - `/vehicle_N/series` (JSON): tracking error, lateral and along-track acceleration, ground
//!   speed, stage (name and index) and who flies it, for Plot panels;
//! - `/scene` (foxglove.SceneUpdate): the virtual points per row; the slots of areas A and B,
//!   their serving circles and the group path at the start and every
//!   [`STATIC_SCENE_EVERY_S`] (so that a viewer that joins late draws them too);
//! - `/messages` (JSON): every coordination message of messages.csv, at its delivery time
//!   (its sending time when it was not delivered): kind, sender, receiver, size, simulated
//!   and wall-clock latency, fate;
//! - `/messages/rate` (JSON): the traffic per message class and rate bin of summary.json:
//!   messages per second, count, mean payload size, the class's latency percentiles;
//! - `/log` (foxglove.Log): each stage change, each assignment and each fault, and each
//!   fault's outcome (detection, recovery) once the run is over. An assignment also draws
//!   its legs and slots on `/scene`.
//!
//! While a run goes on, assignments and faults come from events.jsonl as they happen;
//! afterwards from summary.json. Each is published once, at its simulated time, before the
//! telemetry rows of that time.
use super::data::{Assignment, Fault, Summary};
use super::ReportError;
use crate::core::config::Config;
use crate::core::geodesy::{GeodeticOrigin, LocalPoint};
use crate::core::geometry::Vec2;
use crate::core::mission::{MissionPlan, PlanKind, Stage};
use crate::engine::accounting::message_log::{
    node_name, parse_csv_line, tick_seconds, MessageRecord,
};
use foxglove::messages::{
    Color, CylinderPrimitive, FrameTransform, LinePrimitive, LocationFix, Log, Point3, Pose,
    PoseInFrame, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use foxglove::{Channel, ChannelBuilder, Context, Encode, Schema};
use std::io::{BufWriter, Read, Seek, SeekFrom};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The slots, circles and path are sent again this often (simulated seconds).
pub const STATIC_SCENE_EVERY_S: f64 = 10.0;

/// The group path is drawn through at most this many of its points: the plan samples it
/// finely (2000 points in the paper scenario), which a line on screen does not need, and the
/// static scene is sent again every [`STATIC_SCENE_EVERY_S`].
const DRAWN_PATH_POINTS: usize = 256;

/// Messages the live server queues per client before it drops the oldest: the end of a run
/// publishes the message log and the rate series at once (the paper scenario's rate series
/// alone is 3 × 1127 messages), which the SDK's default of 1024 would cut.
const LIVE_BACKLOG: usize = 1 << 16;

/// How long the live server stays up after the last message of a run while clients are
/// connected: stopping it drops what its queues still hold.
const END_LINGER: std::time::Duration = std::time::Duration::from_secs(1);

/// How often the follower of a running run looks for new telemetry rows.
const FOLLOW_POLL: std::time::Duration = std::time::Duration::from_millis(50);

/// Where the channels go.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FoxgloveSinks {
    /// An MCAP file, written beside its final name and renamed into place when complete.
    pub mcap: Option<PathBuf>,
    /// The address of a Foxglove WebSocket server to serve them live.
    pub websocket: Option<SocketAddr>,
}

/// One telemetry row, as the channels need it.
#[derive(Debug, Clone, PartialEq)]
pub struct TelemetryLine {
    pub t_s: f64,
    pub vehicle: usize,
    pub stage: String,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub heading_rad: f64,
    pub speed_mps: f64,
    pub lat_accel_mps2: f64,
    pub along_accel_mps2: f64,
    pub vp_x_m: f64,
    pub vp_y_m: f64,
    pub tracking_error_m: f64,
    pub status: String,
}

/// Column positions in telemetry.csv's header.
#[derive(Debug, Clone, Copy)]
struct Columns {
    at: [usize; 13],
    status: Option<usize>,
}

const NEEDED_COLUMNS: [&str; 13] = [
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
    "vp_x_m",
    "vp_y_m",
    "tracking_error_m",
];

impl Columns {
    fn from_header(path: &Path, header: &str) -> Result<Columns, ReportError> {
        let names: Vec<&str> = header.trim_end().split(',').collect();
        let position = |name: &str| names.iter().position(|n| *n == name);
        let missing: Vec<&str> = NEEDED_COLUMNS
            .into_iter()
            .filter(|c| position(c).is_none())
            .collect();
        if !missing.is_empty() {
            return Err(ReportError::MissingColumns {
                path: path.to_path_buf(),
                columns: missing.join(", "),
            });
        }
        Ok(Columns {
            at: NEEDED_COLUMNS.map(|c| position(c).expect("checked above")),
            status: position("status"),
        })
    }

    /// Parses one data line (1-based `line` for the error).
    fn parse(&self, path: &Path, line: u64, text: &str) -> Result<TelemetryLine, ReportError> {
        let fields: Vec<&str> = text.trim_end().split(',').collect();
        let cell = |k: usize| fields.get(self.at[k]).copied().unwrap_or("");
        let bad = |k: usize, expected: &'static str| ReportError::BadValue {
            path: path.to_path_buf(),
            line,
            column: NEEDED_COLUMNS[k].to_string(),
            value: cell(k).to_string(),
            expected,
        };
        let num = |k: usize| cell(k).parse::<f64>().map_err(|_| bad(k, "a number"));
        Ok(TelemetryLine {
            t_s: num(0)?,
            vehicle: cell(1)
                .parse()
                .map_err(|_| bad(1, "a vehicle id (0, 1, …)"))?,
            stage: cell(2).to_string(),
            x_m: num(3)?,
            y_m: num(4)?,
            z_m: num(5)?,
            heading_rad: num(6)?,
            speed_mps: num(7)?,
            lat_accel_mps2: num(8)?,
            along_accel_mps2: num(9)?,
            vp_x_m: num(10)?,
            vp_y_m: num(11)?,
            tracking_error_m: num(12)?,
            status: match self.status {
                Some(i) => fields.get(i).copied().unwrap_or("ok").to_string(),
                None => "ok".to_string(),
            },
        })
    }
}

/// A JSON message with a JSON Schema, for the channels Foxglove has no standard schema for.
trait JsonMessage: serde::Serialize {
    const SCHEMA_NAME: &'static str;
    const SCHEMA: &'static str;
}

/// Wraps a [`JsonMessage`] so that it can go on a typed channel.
#[derive(serde::Serialize)]
#[serde(transparent)]
struct Json<T>(T);

impl<T: JsonMessage> Encode for Json<T> {
    type Error = serde_json::Error;
    fn get_schema() -> Option<Schema> {
        Some(Schema::new(
            T::SCHEMA_NAME,
            "jsonschema",
            T::SCHEMA.as_bytes().to_vec(),
        ))
    }
    fn get_message_encoding() -> String {
        "json".to_string()
    }
    fn encode(&self, buf: &mut impl foxglove::bytes::BufMut) -> Result<(), Self::Error> {
        serde_json::to_writer(foxglove::bytes::BufMut::writer(buf), &self.0)
    }
}

/// `/vehicle_N/series`: one vehicle's plot-ready quantities at one telemetry row.
#[derive(serde::Serialize)]
struct VehicleSeries<'a> {
    t_s: f64,
    vehicle: usize,
    tracking_error_m: f64,
    lat_accel_mps2: f64,
    along_accel_mps2: f64,
    speed_mps: f64,
    stage: &'a str,
    /// The stage's position in the mission (start = 0 …), for a plot.
    stage_index: i64,
    /// Who flies the airframe: `ok` (its controller), `failsafe`, `lost`.
    status: &'a str,
}

impl JsonMessage for VehicleSeries<'_> {
    const SCHEMA_NAME: &'static str = "uavbs.VehicleSeries";
    const SCHEMA: &'static str = r#"{"type":"object","properties":{"t_s":{"type":"number"},"vehicle":{"type":"integer"},"tracking_error_m":{"type":"number"},"lat_accel_mps2":{"type":"number"},"along_accel_mps2":{"type":"number"},"speed_mps":{"type":"number"},"stage":{"type":"string"},"stage_index":{"type":"integer"},"status":{"type":"string"}}}"#;
}

/// `/messages`: one coordination message, as messages.csv records it.
#[derive(serde::Serialize)]
struct CoordinationMessage {
    sent_s: f64,
    /// None: not delivered (see `fate`).
    delivered_s: Option<f64>,
    /// Simulated time from sending to delivery, s.
    latency_s: Option<f64>,
    class: &'static str,
    /// `virtual_point` or `peer_state`.
    kind: &'static str,
    sender: String,
    receiver: String,
    seq: u64,
    bytes: u32,
    /// Measured over the transport (the ipc engine), ns.
    wall_latency_ns: Option<u64>,
    /// `delivered`, `lost`, `queue_full` or `out_of_order`.
    fate: &'static str,
}

impl JsonMessage for CoordinationMessage {
    const SCHEMA_NAME: &'static str = "uavbs.CoordinationMessage";
    const SCHEMA: &'static str = r#"{"type":"object","properties":{"sent_s":{"type":"number"},"delivered_s":{"type":["number","null"]},"latency_s":{"type":["number","null"]},"class":{"type":"string"},"kind":{"type":"string"},"sender":{"type":"string"},"receiver":{"type":"string"},"seq":{"type":"integer"},"bytes":{"type":"integer"},"wall_latency_ns":{"type":["integer","null"]},"fate":{"type":"string"}}}"#;
}

/// `/messages/rate`: one message class over one rate bin, as summary.json records it.
#[derive(serde::Serialize)]
struct MessageTraffic<'a> {
    /// The bin's centre, s.
    t_s: f64,
    class: &'a str,
    messages_per_s: f64,
    /// Messages in the bin (rate × bin width).
    count: f64,
    /// The class's payload bytes per message over the whole run.
    mean_bytes: Option<f64>,
    latency_p50_ns: Option<f64>,
    latency_p99_ns: Option<f64>,
    latency_max_ns: Option<f64>,
}

impl JsonMessage for MessageTraffic<'_> {
    const SCHEMA_NAME: &'static str = "uavbs.MessageTraffic";
    const SCHEMA: &'static str = r#"{"type":"object","properties":{"t_s":{"type":"number"},"class":{"type":"string"},"messages_per_s":{"type":"number"},"count":{"type":"number"},"mean_bytes":{"type":["number","null"]},"latency_p50_ns":{"type":["number","null"]},"latency_p99_ns":{"type":["number","null"]},"latency_max_ns":{"type":["number","null"]}}}"#;
}

/// What does not change during a run: the areas, their slots and the group path.
#[derive(Debug, Clone, Default)]
struct StaticScene {
    /// `(area, centre, slots, serving radius)`.
    areas: Vec<AreaSlots>,
    group_path: Vec<Vec2>,
}

#[derive(Debug, Clone)]
struct AreaSlots {
    name: &'static str,
    slots: Vec<Vec2>,
    serve_radius_m: f64,
}

impl StaticScene {
    fn of(plan: &MissionPlan) -> StaticScene {
        let PlanKind::Formation(f) = &plan.kind else {
            return StaticScene::default();
        };
        StaticScene {
            areas: vec![
                AreaSlots {
                    name: "A",
                    slots: f.slots_a(),
                    serve_radius_m: f.serve_radius_m,
                },
                AreaSlots {
                    name: "B",
                    slots: f.slots_b(),
                    serve_radius_m: f.serve_b_radius_m,
                },
            ],
            group_path: thinned(f.group_path.points(), DRAWN_PATH_POINTS),
        }
    }
}

/// Every k-th of `points` so that at most `most` remain, the last one always.
fn thinned(points: &[Vec2], most: usize) -> Vec<Vec2> {
    if points.len() <= most {
        return points.to_vec();
    }
    let stride = points.len().div_ceil(most - 1);
    let mut kept: Vec<Vec2> = points.iter().step_by(stride).copied().collect();
    if kept.last() != points.last() {
        kept.extend(points.last());
    }
    kept
}

/// An assignment or a fault, waiting for the rows of its time.
#[derive(Debug, Clone)]
struct RunEvent {
    t_s: f64,
    key: EventKey,
    what: EventWhat,
}

/// What tells two events apart, whichever file (events.jsonl or summary.json) named them.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
enum EventKey {
    Assignment { t_ns: u64 },
    Fault { t_ns: u64, what: String },
}

#[derive(Debug, Clone)]
enum EventWhat {
    Assignment(Assignment),
    Fault(Fault),
}

/// One line of events.jsonl.
#[derive(serde::Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
enum JournalLine {
    Assignment(Assignment),
    Fault(Fault),
}

/// The channels of one vehicle.
struct VehicleChannels {
    transform: Channel<FrameTransform>,
    pose: Channel<PoseInFrame>,
    fix: Option<Channel<LocationFix>>,
    series: Channel<Json<VehicleSeries<'static>>>,
}

/// The run's channels and the sinks they feed.
pub struct FoxglovePublisher {
    context: Arc<Context>,
    vehicles: Vec<VehicleChannels>,
    scene: Channel<SceneUpdate>,
    log: Channel<Log>,
    messages: Channel<Json<CoordinationMessage>>,
    message_rate: Channel<Json<MessageTraffic<'static>>>,
    static_scene: StaticScene,
    dt_s: f64,
    /// Assignments and faults not yet published, in time order.
    pending_events: Vec<RunEvent>,
    /// Those published or pending, so that each goes out once whichever file named it.
    known_events: std::collections::HashSet<EventKey>,
    /// The time of the last telemetry row published.
    last_row_t_s: Option<f64>,
    origin: Option<GeodeticOrigin>,
    /// The stage each vehicle was last seen in.
    stages: Vec<Option<String>>,
    /// When the slots and the path were last sent.
    static_sent_s: Option<f64>,
    /// The virtual points of the tick being gathered (rows come vehicle by vehicle).
    pending_points: Vec<(usize, Vec2)>,
    pending_t_s: Option<f64>,
    mcap: Option<(
        PathBuf,
        foxglove::McapWriterHandle<BufWriter<tempfile::NamedTempFile>>,
    )>,
    server: Option<foxglove::WebSocketServerHandle>,
}

fn foxglove_error(what: &str, e: foxglove::FoxgloveError) -> ReportError {
    ReportError::Export(format!("{what}: {e}"))
}

fn nanos(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

fn timestamp(t_s: f64) -> Timestamp {
    let ns = nanos(t_s);
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn vector(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x, y, z }
}

/// The rotation about z (up) by `yaw` (counter-clockwise from east).
fn yaw_quaternion(yaw: f64) -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: (yaw / 2.0).sin(),
        w: (yaw / 2.0).cos(),
    }
}

fn at(x: f64, y: f64, z: f64) -> Pose {
    Pose {
        position: Some(vector(x, y, z)),
        orientation: Some(yaw_quaternion(0.0)),
    }
}

fn colour(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

impl FoxglovePublisher {
    /// Opens the sinks and the channels of `config`'s fleet.
    pub fn open(config: &Config, sinks: &FoxgloveSinks) -> Result<FoxglovePublisher, ReportError> {
        let plan =
            MissionPlan::from_config(config).map_err(|e| ReportError::Export(e.to_string()))?;
        let context = Context::new();
        // The sinks first: a channel is announced to the sinks present when it is created.
        let mcap = match &sinks.mcap {
            None => None,
            Some(path) => {
                let dir = match path.parent() {
                    Some(d) if !d.as_os_str().is_empty() => d,
                    _ => Path::new("."),
                };
                let file = tempfile::Builder::new()
                    .prefix(".")
                    .suffix(".mcap.tmp")
                    .tempfile_in(dir)
                    .map_err(|source| ReportError::Io {
                        path: path.clone(),
                        source,
                    })?;
                let options = foxglove::McapWriteOptions::new()
                    .compression(Some(foxglove::McapCompression::Zstd));
                let handle = foxglove::McapWriter::with_options(options)
                    .context(&context)
                    .create(BufWriter::with_capacity(1 << 20, file))
                    .map_err(|e| foxglove_error(&path.display().to_string(), e))?;
                Some((path.clone(), handle))
            }
        };
        let server = match sinks.websocket {
            None => None,
            Some(address) => Some(
                foxglove::WebSocketServer::new()
                    .name("uavbs")
                    .message_backlog_size(LIVE_BACKLOG)
                    .bind(address.ip().to_string(), address.port())
                    .context(&context)
                    .start_blocking()
                    .map_err(|e| {
                        ReportError::Export(format!(
                            "--foxglove {address}: cannot serve there ({e}): pick another ADDR:PORT"
                        ))
                    })?,
            ),
        };
        let origin = config.scenario.origin;
        let vehicles = (0..plan.vehicles)
            .map(|v| VehicleChannels {
                transform: ChannelBuilder::new(format!("/vehicle_{v}/transform"))
                    .context(&context)
                    .build(),
                pose: ChannelBuilder::new(format!("/vehicle_{v}/pose"))
                    .context(&context)
                    .build(),
                fix: origin.map(|_| {
                    ChannelBuilder::new(format!("/vehicle_{v}/fix"))
                        .context(&context)
                        .build()
                }),
                series: ChannelBuilder::new(format!("/vehicle_{v}/series"))
                    .context(&context)
                    .build(),
            })
            .collect();
        Ok(FoxglovePublisher {
            vehicles,
            scene: ChannelBuilder::new("/scene").context(&context).build(),
            log: ChannelBuilder::new("/log").context(&context).build(),
            messages: ChannelBuilder::new("/messages").context(&context).build(),
            message_rate: ChannelBuilder::new("/messages/rate")
                .context(&context)
                .build(),
            static_scene: StaticScene::of(&plan),
            dt_s: plan.dt_s,
            pending_events: Vec::new(),
            known_events: std::collections::HashSet::new(),
            last_row_t_s: None,
            origin,
            stages: vec![None; plan.vehicles],
            static_sent_s: None,
            pending_points: Vec::new(),
            pending_t_s: None,
            context,
            mcap,
            server,
        })
    }

    /// The port the WebSocket server listens on (the one asked for, or the one the system
    /// chose for port 0).
    pub fn websocket_port(&self) -> Option<u16> {
        self.server.as_ref().map(|s| s.port())
    }

    /// Publishes one telemetry row (rows in file order: time, then vehicle).
    pub fn publish_row(&mut self, row: &TelemetryLine) {
        if self.pending_t_s.is_some_and(|t| t != row.t_s) {
            self.flush_points();
        }
        self.last_row_t_s = Some(row.t_s);
        self.publish_events_until(row.t_s);
        let due = self
            .static_sent_s
            .is_none_or(|sent| row.t_s - sent >= STATIC_SCENE_EVERY_S);
        if due {
            self.publish_static_scene(row.t_s);
        }
        let time = nanos(row.t_s);
        let Some(channels) = self.vehicles.get(row.vehicle) else {
            return;
        };
        let frame = format!("vehicle_{}", row.vehicle);
        let position = vector(row.x_m, row.y_m, row.z_m);
        let rotation = yaw_quaternion(row.heading_rad);
        channels.transform.log_with_time(
            &FrameTransform {
                timestamp: Some(timestamp(row.t_s)),
                parent_frame_id: "world".into(),
                child_frame_id: frame,
                translation: Some(position),
                rotation: Some(rotation),
            },
            time,
        );
        channels.pose.log_with_time(
            &PoseInFrame {
                timestamp: Some(timestamp(row.t_s)),
                frame_id: "world".into(),
                pose: Some(Pose {
                    position: Some(position),
                    orientation: Some(rotation),
                }),
            },
            time,
        );
        if let (Some(fix), Some(origin)) = (&channels.fix, self.origin) {
            let g = origin.to_geodetic(LocalPoint {
                east_m: row.x_m,
                north_m: row.y_m,
                up_m: row.z_m,
            });
            // LocationFix's heading is clockwise from north; telemetry's counter-clockwise from east.
            let compass =
                (std::f64::consts::FRAC_PI_2 - row.heading_rad).rem_euclid(std::f64::consts::TAU);
            fix.log_with_time(
                &LocationFix {
                    timestamp: Some(timestamp(row.t_s)),
                    frame_id: format!("vehicle_{}", row.vehicle),
                    latitude: g.lat_deg,
                    longitude: g.lon_deg,
                    altitude: g.alt_m,
                    heading: Some(compass),
                    ..Default::default()
                },
                time,
            );
        }
        channels.series.log_with_time(
            &Json(VehicleSeries {
                t_s: row.t_s,
                vehicle: row.vehicle,
                tracking_error_m: row.tracking_error_m,
                lat_accel_mps2: row.lat_accel_mps2,
                along_accel_mps2: row.along_accel_mps2,
                speed_mps: row.speed_mps,
                stage: &row.stage,
                stage_index: Stage::ALL
                    .iter()
                    .position(|s| s.name() == row.stage)
                    .map_or(-1, |i| i as i64),
                status: &row.status,
            }),
            time,
        );
        let seen = &mut self.stages[row.vehicle];
        if seen.as_deref() != Some(row.stage.as_str()) {
            let message = match seen {
                None => format!("vehicle {} starts in {}", row.vehicle, row.stage),
                Some(before) => {
                    format!("vehicle {}: stage {} -> {}", row.vehicle, before, row.stage)
                }
            };
            *seen = Some(row.stage.clone());
            self.log_line(
                row.t_s,
                foxglove::messages::log::Level::Info,
                "stage",
                message,
            );
        }
        self.pending_t_s = Some(row.t_s);
        self.pending_points.push((
            row.vehicle,
            crate::core::geometry::vec2(row.vp_x_m, row.vp_y_m),
        ));
    }

    fn log_line(
        &self,
        t_s: f64,
        level: foxglove::messages::log::Level,
        name: &str,
        message: String,
    ) {
        self.log.log_with_time(
            &Log {
                timestamp: Some(timestamp(t_s)),
                level: level as i32,
                message,
                name: name.into(),
                file: String::new(),
                line: 0,
            },
            nanos(t_s),
        );
    }

    /// The virtual points of the tick gathered so far, as one scene entity.
    fn flush_points(&mut self) {
        let Some(t_s) = self.pending_t_s.take() else {
            return;
        };
        let spheres = self
            .pending_points
            .drain(..)
            .map(|(_, p)| SpherePrimitive {
                pose: Some(at(p.x, p.y, 0.0)),
                size: Some(vector(30.0, 30.0, 30.0)),
                color: Some(colour(1.0, 0.6, 0.0, 0.9)),
            })
            .collect();
        self.scene.log_with_time(
            &SceneUpdate {
                deletions: Vec::new(),
                entities: vec![SceneEntity {
                    timestamp: Some(timestamp(t_s)),
                    frame_id: "world".into(),
                    id: "virtual_points".into(),
                    spheres,
                    ..Default::default()
                }],
            },
            nanos(t_s),
        );
    }

    fn publish_static_scene(&mut self, t_s: f64) {
        self.static_sent_s = Some(t_s);
        let mut entities = Vec::new();
        for area in &self.static_scene.areas {
            entities.push(SceneEntity {
                timestamp: Some(timestamp(t_s)),
                frame_id: "world".into(),
                id: format!("slots_{}", area.name),
                spheres: area
                    .slots
                    .iter()
                    .map(|s| SpherePrimitive {
                        pose: Some(at(s.x, s.y, 0.0)),
                        size: Some(vector(20.0, 20.0, 20.0)),
                        color: Some(colour(0.2, 0.4, 1.0, 1.0)),
                    })
                    .collect(),
                ..Default::default()
            });
            entities.push(SceneEntity {
                timestamp: Some(timestamp(t_s)),
                frame_id: "world".into(),
                id: format!("serving_circles_{}", area.name),
                // Flat discs: each slot's serving circle on the ground.
                cylinders: area
                    .slots
                    .iter()
                    .map(|s| CylinderPrimitive {
                        pose: Some(at(s.x, s.y, 0.0)),
                        size: Some(vector(
                            2.0 * area.serve_radius_m,
                            2.0 * area.serve_radius_m,
                            1.0,
                        )),
                        bottom_scale: 1.0,
                        top_scale: 1.0,
                        color: Some(colour(0.2, 0.8, 0.4, 0.15)),
                    })
                    .collect(),
                ..Default::default()
            });
        }
        if !self.static_scene.group_path.is_empty() {
            entities.push(SceneEntity {
                timestamp: Some(timestamp(t_s)),
                frame_id: "world".into(),
                id: "group_path".into(),
                lines: vec![LinePrimitive {
                    r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
                    pose: Some(at(0.0, 0.0, 0.0)),
                    thickness: 3.0,
                    scale_invariant: true,
                    points: self
                        .static_scene
                        .group_path
                        .iter()
                        .map(|p| Point3 {
                            x: p.x,
                            y: p.y,
                            z: 0.0,
                        })
                        .collect(),
                    color: Some(colour(1.0, 1.0, 1.0, 0.8)),
                    ..Default::default()
                }],
                ..Default::default()
            });
        }
        if entities.is_empty() {
            return;
        }
        self.scene.log_with_time(
            &SceneUpdate {
                deletions: Vec::new(),
                entities,
            },
            nanos(t_s),
        );
    }

    /// Queues an assignment, to be published before the rows of its time (or at once, when
    /// those were published already); one already known is ignored.
    pub fn queue_assignment(&mut self, a: &Assignment) {
        let t_s = a.t_s.unwrap_or(0.0);
        self.queue(RunEvent {
            t_s,
            key: EventKey::Assignment { t_ns: nanos(t_s) },
            what: EventWhat::Assignment(a.clone()),
        });
    }

    /// Queues a fault as [`FoxglovePublisher::queue_assignment`] does an assignment.
    pub fn queue_fault(&mut self, f: &Fault) {
        let t_s = f.t_s.unwrap_or(0.0);
        self.queue(RunEvent {
            t_s,
            key: EventKey::Fault {
                t_ns: nanos(t_s),
                what: f.label(),
            },
            what: EventWhat::Fault(f.clone()),
        });
    }

    fn queue(&mut self, event: RunEvent) {
        if !self.known_events.insert(event.key.clone()) {
            return;
        }
        let at = self.pending_events.partition_point(|e| e.t_s <= event.t_s);
        self.pending_events.insert(at, event);
        if let Some(t) = self.last_row_t_s {
            self.publish_events_until(t);
        }
    }

    /// Publishes the queued events of times up to `t_s`.
    fn publish_events_until(&mut self, t_s: f64) {
        let due = self.pending_events.partition_point(|e| e.t_s <= t_s);
        let events: Vec<RunEvent> = self.pending_events.drain(..due).collect();
        for event in events {
            match &event.what {
                EventWhat::Assignment(a) => self.publish_assignment(event.t_s, a),
                EventWhat::Fault(f) => self.log_line(
                    event.t_s,
                    foxglove::messages::log::Level::Warning,
                    "fault",
                    format!("fault: {}", f.label()),
                ),
            }
        }
    }

    /// The assignment's Log entry, and its legs (start → slot) and slots on `/scene`.
    fn publish_assignment(&mut self, t_s: f64, a: &Assignment) {
        let pairs: Vec<String> = a
            .pairs
            .iter()
            .map(|[vehicle, slot]| format!("{vehicle}->{slot}"))
            .collect();
        let distance = a
            .total_distance_m
            .map_or_else(String::new, |d| format!(", legs {d:.0} m"));
        self.log_line(
            t_s,
            foxglove::messages::log::Level::Info,
            "assignment",
            format!("assignment vehicle->slot {}{distance}", pairs.join(" ")),
        );
        let point = |p: &[f64; 2]| Point3 {
            x: p[0],
            y: p[1],
            z: 0.0,
        };
        let legs: Vec<Point3> = a
            .pairs
            .iter()
            .filter_map(|[v, s]| Some([point(a.positions.get(*v)?), point(a.slots.get(*s)?)]))
            .flatten()
            .collect();
        self.scene.log_with_time(
            &SceneUpdate {
                deletions: Vec::new(),
                entities: vec![SceneEntity {
                    timestamp: Some(timestamp(t_s)),
                    frame_id: "world".into(),
                    id: "assignment".into(),
                    lines: vec![LinePrimitive {
                        r#type: foxglove::messages::line_primitive::Type::LineList as i32,
                        pose: Some(at(0.0, 0.0, 0.0)),
                        thickness: 2.0,
                        scale_invariant: true,
                        points: legs,
                        color: Some(colour(1.0, 0.9, 0.2, 0.9)),
                        ..Default::default()
                    }],
                    spheres: a
                        .slots
                        .iter()
                        .map(|s| SpherePrimitive {
                            pose: Some(at(s[0], s[1], 0.0)),
                            size: Some(vector(40.0, 40.0, 40.0)),
                            color: Some(colour(1.0, 0.9, 0.2, 0.6)),
                        })
                        .collect(),
                    ..Default::default()
                }],
            },
            nanos(t_s),
        );
    }

    /// Publishes what summary.json holds: the assignments and faults not published yet
    /// (`/log`), each fault's outcome (`/log`) and the traffic per rate bin
    /// (`/messages/rate`). `bin_s`: the width of its `message_rate` bins.
    pub fn publish_summary(&mut self, summary: &Summary, bin_s: Option<f64>) {
        self.flush_points();
        for a in &summary.assignments {
            self.queue_assignment(a);
        }
        for f in &summary.faults {
            self.queue_fault(f);
        }
        self.publish_events_until(f64::INFINITY);
        for f in &summary.faults {
            let mut text = format!("{}:", f.label());
            match f.detected_after_ms {
                Some(ms) => text.push_str(&format!(" detected after {ms:.0} ms,")),
                None => text.push_str(" detection not measured,"),
            }
            match f.recovered_after_s {
                Some(s) => text.push_str(&format!(" recovered after {s:.1} s")),
                None => text.push_str(" not recovered before the run ended"),
            }
            if !f.detail.is_empty() {
                text.push_str(&format!(" ({})", f.detail));
            }
            self.log_line(
                f.t_s.unwrap_or(0.0),
                foxglove::messages::log::Level::Info,
                "fault_outcome",
                text,
            );
        }
        for (class, points) in &summary.message_rate {
            let stats = summary.messages.get(class);
            let mean_bytes = stats
                .and_then(|m| Some(m.bytes? / m.count?))
                .filter(|b| b.is_finite());
            let latency = summary.latency_ns.get(class);
            for [t_s, rate] in points {
                self.message_rate.log_with_time(
                    &Json(MessageTraffic {
                        t_s: *t_s,
                        class,
                        messages_per_s: *rate,
                        count: bin_s.map_or(*rate, |b| rate * b),
                        mean_bytes,
                        latency_p50_ns: latency.and_then(|l| l.p50),
                        latency_p99_ns: latency.and_then(|l| l.p99),
                        latency_max_ns: latency.and_then(|l| l.max),
                    }),
                    nanos(*t_s),
                );
            }
        }
    }

    /// Publishes every coordination message of messages.csv on `/messages`, at its delivery
    /// time (its sending time when it was not delivered).
    pub fn publish_messages(&mut self, records: &[MessageRecord]) {
        for r in records {
            let seconds = |tick: u64| tick_seconds(tick, self.dt_s);
            let delivered_s = r.delivered_tick.map(seconds);
            let message = CoordinationMessage {
                sent_s: seconds(r.sent_tick),
                delivered_s,
                latency_s: r
                    .delivered_tick
                    .map(|d| seconds(d.saturating_sub(r.sent_tick))),
                class: "coordination",
                kind: r.kind.name(),
                sender: node_name(r.sender),
                receiver: node_name(r.receiver),
                seq: r.seq,
                bytes: r.bytes,
                wall_latency_ns: r.wall_latency_ns,
                fate: r.fate.name(),
            };
            self.messages
                .log_with_time(&Json(message), nanos(seconds(r.event_tick())));
        }
    }

    /// Closes the sinks: the MCAP file is complete and in place; the server stops.
    pub fn finish(mut self) -> Result<Option<PathBuf>, ReportError> {
        self.flush_points();
        if let Some(server) = self.server.take() {
            if server.client_count() > 0 {
                std::thread::sleep(END_LINGER);
            }
            server.stop().wait_blocking();
        }
        let written = match self.mcap.take() {
            None => None,
            Some((path, handle)) => {
                let io = |source| ReportError::Io {
                    path: path.clone(),
                    source,
                };
                let writer = handle
                    .close()
                    .map_err(|e| foxglove_error(&path.display().to_string(), e))?;
                let file = writer.into_inner().map_err(|e| io(e.into_error()))?;
                file.persist(&path).map_err(|e| io(e.error))?;
                Some(path)
            }
        };
        drop(self.context);
        Ok(written)
    }
}

/// Reads a run directory's config.toml.
fn run_config(run_dir: &Path) -> Result<Config, ReportError> {
    let path = run_dir.join("config.toml");
    let text = std::fs::read_to_string(&path).map_err(|source| ReportError::Io {
        path: path.clone(),
        source,
    })?;
    Ok(
        crate::core::config::parse(&path.display().to_string(), &text)
            .map_err(|e| ReportError::Export(e.to_string()))?
            .config,
    )
}

/// Reads summary.json and the width of its rate bins.
fn run_summary(run_dir: &Path) -> Result<(Summary, Option<f64>), ReportError> {
    let path = run_dir.join("summary.json");
    let text = std::fs::read_to_string(&path).map_err(|source| ReportError::Io {
        path: path.clone(),
        source,
    })?;
    let summary = Summary::from_json(&text).map_err(|(field, message)| ReportError::Summary {
        path: path.clone(),
        field,
        message,
    })?;
    let bin_s = serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v.get("message_rate_bin_s")?.as_f64());
    Ok((summary, bin_s))
}

/// The records of `run_dir`'s messages.csv (none when the run wrote none).
fn run_messages(run_dir: &Path, dt_s: f64) -> Result<Vec<MessageRecord>, ReportError> {
    let path = run_dir.join("messages.csv");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => return Err(ReportError::Io { path, source }),
    };
    text.lines()
        .enumerate()
        .skip(1)
        .filter(|(_, line)| !line.is_empty())
        .map(|(n, line)| {
            parse_csv_line(line, dt_s).map_err(|e| ReportError::BadValue {
                path: path.clone(),
                line: n as u64 + 1,
                column: e.column.to_string(),
                value: e.value,
                expected: e.expected,
            })
        })
        .collect()
}

/// Follows an events.jsonl that may still grow: each call returns the lines completed since
/// the last one (a line that does not parse is skipped with a warning: summary.json has the
/// event too).
#[derive(Debug, Default)]
struct EventFollower {
    offset: u64,
}

impl EventFollower {
    fn read_new(&mut self, path: &Path) -> Vec<JournalLine> {
        let Ok(mut file) = std::fs::File::open(path) else {
            return Vec::new();
        };
        let mut bytes = Vec::new();
        if file.seek(SeekFrom::Start(self.offset)).is_err() || file.read_to_end(&mut bytes).is_err()
        {
            return Vec::new();
        }
        let Some(end) = bytes.iter().rposition(|&b| b == b'\n') else {
            return Vec::new();
        };
        self.offset += end as u64 + 1;
        String::from_utf8_lossy(&bytes[..end])
            .split('\n')
            .filter_map(|line| match serde_json::from_str(line) {
                Ok(event) => Some(event),
                Err(e) => {
                    tracing::warn!(error = %e, path = %path.display(), "an events.jsonl line that does not parse: skipped");
                    None
                }
            })
            .collect()
    }
}

/// Follows a telemetry.csv that may still grow: each call returns the rows completed since
/// the last one.
#[derive(Debug, Default)]
struct TelemetryFollower {
    columns: Option<Columns>,
    /// Bytes consumed (up to the end of the last complete line).
    offset: u64,
    /// Lines consumed, the header included (for errors).
    lines: u64,
}

impl TelemetryFollower {
    fn read_new(&mut self, path: &Path) -> Result<Vec<TelemetryLine>, ReportError> {
        let io = |source| ReportError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut file = match std::fs::File::open(path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(io(e)),
        };
        file.seek(SeekFrom::Start(self.offset)).map_err(io)?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(io)?;
        let Some(end) = bytes.iter().rposition(|&b| b == b'\n') else {
            return Ok(Vec::new());
        };
        self.offset += end as u64 + 1;
        let text = String::from_utf8_lossy(&bytes[..end]);
        let mut rows = Vec::new();
        for line in text.split('\n') {
            self.lines += 1;
            match &self.columns {
                None => self.columns = Some(Columns::from_header(path, line)?),
                Some(columns) => rows.push(columns.parse(path, self.lines, line)?),
            }
        }
        Ok(rows)
    }
}

/// `uavbs export mcap`: the finished run in `run_dir` as an MCAP file at `out`.
pub fn export_mcap(run_dir: &Path, out: &Path) -> Result<PathBuf, ReportError> {
    let config = run_config(run_dir)?;
    let (summary, bin_s) = run_summary(run_dir)?;
    let mut publisher = FoxglovePublisher::open(
        &config,
        &FoxgloveSinks {
            mcap: Some(out.to_path_buf()),
            websocket: None,
        },
    )?;
    let messages = run_messages(run_dir, publisher.dt_s)?;
    // Published in time order with the rows, as while the run went on.
    for a in &summary.assignments {
        publisher.queue_assignment(a);
    }
    for f in &summary.faults {
        publisher.queue_fault(f);
    }
    let mut follower = TelemetryFollower::default();
    for row in follower.read_new(&run_dir.join("telemetry.csv"))? {
        publisher.publish_row(&row);
    }
    publisher.publish_summary(&summary, bin_s);
    publisher.publish_messages(&messages);
    Ok(publisher.finish()?.expect("an MCAP sink was opened"))
}

/// Publishes a run while it goes on: the rows of `run_dir`'s telemetry.csv as they are
/// written, until `stop` is set (the run is over); then the rest of the rows and summary.json.
pub fn follow_run(
    mut publisher: FoxglovePublisher,
    run_dir: &Path,
    stop: &AtomicBool,
) -> Result<Option<PathBuf>, ReportError> {
    let telemetry = run_dir.join("telemetry.csv");
    let journal = run_dir.join("events.jsonl");
    let mut follower = TelemetryFollower::default();
    let mut events = EventFollower::default();
    loop {
        let last = stop.load(Ordering::SeqCst);
        // Events first: an engine journals an event before it writes the rows of its tick.
        for event in events.read_new(&journal) {
            match event {
                JournalLine::Assignment(a) => publisher.queue_assignment(&a),
                JournalLine::Fault(f) => publisher.queue_fault(&f),
            }
        }
        for row in follower.read_new(&telemetry)? {
            publisher.publish_row(&row);
        }
        if last {
            break;
        }
        std::thread::sleep(FOLLOW_POLL);
    }
    match run_summary(run_dir) {
        Ok((summary, bin_s)) => publisher.publish_summary(&summary, bin_s),
        // A run that failed early may have no summary: its rows are still worth keeping.
        Err(e) => tracing::warn!(error = %e, "no summary for the Foxglove channels"),
    }
    match run_messages(run_dir, publisher.dt_s) {
        Ok(messages) => publisher.publish_messages(&messages),
        Err(e) => tracing::warn!(error = %e, "no messages.csv for the Foxglove channels"),
    }
    publisher.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::vec2;

    #[test]
    fn a_thinned_path_keeps_its_ends_and_at_most_the_asked_count() {
        let points: Vec<Vec2> = (0..2000).map(|i| vec2(i as f64, 0.0)).collect();
        let kept = thinned(&points, 256);
        assert!(kept.len() <= 256, "{}", kept.len());
        assert_eq!(kept.first(), points.first());
        assert_eq!(kept.last(), points.last());
        assert_eq!(thinned(&points[..10], 256), points[..10].to_vec());
    }

    #[test]
    fn a_telemetry_line_parses_by_header_names_and_a_bad_cell_is_named() {
        let header = "t_s,vehicle,stage,x_m,y_m,z_m,heading_rad,speed_mps,lat_accel_mps2,\
along_accel_mps2,ref_x_m,ref_y_m,vp_x_m,vp_y_m,tracking_error_m,airspeed_mps,status,flown_lat_accel_mps2";
        let columns = Columns::from_header(Path::new("t.csv"), header).unwrap();
        let line = "1.5,3,transit,10,20,100,0.5,21,0.25,-0.125,0,0,30,40,2.5,21,failsafe,0";
        let row = columns.parse(Path::new("t.csv"), 2, line).unwrap();
        assert_eq!(
            (row.t_s, row.vehicle, row.stage.as_str()),
            (1.5, 3, "transit")
        );
        assert_eq!(
            (row.vp_x_m, row.vp_y_m, row.tracking_error_m),
            (30.0, 40.0, 2.5)
        );
        assert_eq!(row.status, "failsafe");
        let bad = columns
            .parse(Path::new("t.csv"), 7, "1.5,3,transit,oops")
            .unwrap_err()
            .to_string();
        assert!(bad.contains("line 7") && bad.contains("x_m"), "{bad}");
    }
}
