//! `uavbs export geojson RUN_DIR`: a run directory as a GeoJSON FeatureCollection (RFC 7946)
//! that any map tool opens: every vehicle's track (one LineString per stage it flew and per
//! who flew it: its own controller or the failsafe autopilot), the
//! assignment slots of areas A and B, the areas the fleet serves, the group path, and each
//! fault where it happened. Built from the run directory alone (config.toml, telemetry.csv,
//! summary.json), as the report is. Local coordinates become WGS84 through the scenario's
//! geodetic origin ([`crate::core::geodesy`]).
use super::data::Summary;
use super::ReportError;
use crate::core::geodesy::{GeodeticOrigin, LocalPoint};
use crate::core::geometry::Vec2;
use crate::core::mission::{MissionPlan, PlanKind};
use geojson::{Feature, FeatureCollection, Geometry, GeometryValue, JsonObject, Position};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::Path;

/// What the export keeps of a track: a point at most every `min_interval_s` of simulated time
/// (the last point of each stage always), so that a long 10 Hz run stays a file a map opens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoJsonOptions {
    /// The origin to use when config.toml has none (or to override it).
    pub origin: Option<GeodeticOrigin>,
    pub min_interval_s: f64,
}

impl Default for GeoJsonOptions {
    fn default() -> Self {
        GeoJsonOptions {
            origin: None,
            min_interval_s: 1.0,
        }
    }
}

/// Points of a circle drawn as a polygon: finer than a map tool's rendering at any zoom that
/// shows the whole circle.
const CIRCLE_VERTICES: usize = 72;

/// The columns of telemetry.csv that the map needs.
#[derive(Debug, serde::Deserialize)]
struct TrackRow {
    t_s: f64,
    vehicle: usize,
    stage: String,
    x_m: f64,
    y_m: f64,
    z_m: f64,
    status: Option<String>,
}

/// One contiguous stretch of one vehicle's track in one stage.
struct TrackPiece {
    vehicle: usize,
    stage: String,
    /// The `status` column: `ok` (its own controller) or `failsafe` (the plant's autopilot).
    flown_by: String,
    t_start_s: f64,
    t_end_s: f64,
    /// The simulated time of each kept point.
    times_s: Vec<f64>,
    points: Vec<Position>,
    /// The newest row, kept so that a piece always ends where the stage ended.
    pending: Option<(f64, Position)>,
}

impl TrackPiece {
    /// The kept point of this piece at or last before `t_s`.
    fn point_at_or_before(&self, t_s: f64) -> Option<(f64, &Position)> {
        let kept = self.times_s.partition_point(|t| *t <= t_s);
        kept.checked_sub(1)
            .map(|i| (self.times_s[i], &self.points[i]))
    }
}

/// The run directory as a FeatureCollection.
pub fn run_geojson(
    run_dir: &Path,
    options: &GeoJsonOptions,
) -> Result<FeatureCollection, ReportError> {
    let config_path = run_dir.join("config.toml");
    let text = std::fs::read_to_string(&config_path).map_err(|source| ReportError::Io {
        path: config_path.clone(),
        source,
    })?;
    let config = crate::core::config::parse(&config_path.display().to_string(), &text)
        .map_err(|e| ReportError::Export(e.to_string()))?
        .config;
    let origin = options.origin.or(config.scenario.origin).ok_or_else(|| {
        ReportError::Export(format!(
            "{}: [scenario] has no origin, so the run cannot be put on a map: add \
             `origin = {{ lat_deg = …, lon_deg = …, alt_m = … }}` under [scenario] before the run, \
             or pass --origin LAT,LON[,ALT]",
            config_path.display()
        ))
    })?;
    let plan = MissionPlan::from_config(&config).map_err(|e| ReportError::Export(e.to_string()))?;
    let summary_path = run_dir.join("summary.json");
    let summary_text =
        std::fs::read_to_string(&summary_path).map_err(|source| ReportError::Io {
            path: summary_path.clone(),
            source,
        })?;
    let summary =
        Summary::from_json(&summary_text).map_err(|(field, message)| ReportError::Summary {
            path: summary_path.clone(),
            field,
            message,
        })?;
    let to_position = |p: LocalPoint| -> Position {
        let g = origin.to_geodetic(p);
        Position::from([g.lon_deg, g.lat_deg, g.alt_m])
    };
    let flat = |v: Vec2| {
        to_position(LocalPoint {
            east_m: v.x,
            north_m: v.y,
            up_m: 0.0,
        })
    };

    let mut features = Vec::new();
    let tracks = read_tracks(
        &run_dir.join("telemetry.csv"),
        options.min_interval_s,
        &to_position,
    )?;
    for piece in &tracks {
        features.push(feature(
            GeometryValue::new_line_string(piece.points.iter().cloned()),
            json!({
                "kind": "track",
                "vehicle": piece.vehicle,
                "stage": piece.stage,
                "flown_by": piece.flown_by,
                "t_start_s": piece.t_start_s,
                "t_end_s": piece.t_end_s,
            }),
        ));
    }
    if let PlanKind::Formation(f) = &plan.kind {
        for (area, centre, slots, radius) in [
            ("A", f.area_a, f.slots_a(), f.serve_radius_m),
            (
                "B",
                f.group_path.point_at(f.group_path.length_m()).0,
                f.slots_b(),
                f.serve_b_radius_m,
            ),
        ] {
            for (slot, s) in slots.iter().enumerate() {
                features.push(feature(
                    GeometryValue::new_point(flat(*s)),
                    json!({ "kind": "slot", "area": area, "slot": slot }),
                ));
            }
            // The area the fleet serves: every slot's circle lies inside it.
            let reach = slots
                .iter()
                .map(|s| (*s - centre).norm())
                .fold(0.0, f64::max)
                + radius;
            let ring: Vec<Position> = (0..=CIRCLE_VERTICES)
                .map(|k| {
                    let a = std::f64::consts::TAU * (k % CIRCLE_VERTICES) as f64
                        / CIRCLE_VERTICES as f64;
                    flat(centre + crate::core::geometry::vec2(reach * a.cos(), reach * a.sin()))
                })
                .collect();
            features.push(feature(
                GeometryValue::new_polygon([ring]),
                json!({ "kind": "area", "area": area, "radius_m": reach }),
            ));
        }
        features.push(feature(
            GeometryValue::new_line_string(f.group_path.points().iter().map(|p| flat(*p))),
            json!({ "kind": "group_path", "length_m": f.group_path.length_m() }),
        ));
    }
    for fault in &summary.faults {
        // A fault of a vehicle sits where that vehicle was at the fault (its last kept point at
        // or before it); faults of other roles have no place on the map.
        let at = fault.vehicle().zip(fault.t_s).and_then(|(v, t)| {
            tracks
                .iter()
                .filter(|p| p.vehicle == v)
                .filter_map(|p| p.point_at_or_before(t))
                .max_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, p)| p.clone())
        });
        let Some(at) = at else { continue };
        features.push(feature(
            GeometryValue::new_point(at),
            json!({
                "kind": "fault",
                "fault": fault.kind,
                "target": fault.target_text(),
                "t_s": fault.t_s,
                "detected_after_ms": fault.detected_after_ms,
                "recovered_after_s": fault.recovered_after_s,
            }),
        ));
    }
    let mut collection = FeatureCollection {
        bbox: None,
        features,
        foreign_members: None,
    };
    let mut members = JsonObject::new();
    members.insert("uavbs_scenario".into(), json!(config.scenario.name));
    members.insert(
        "uavbs_origin".into(),
        json!({ "lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg, "alt_m": origin.alt_m }),
    );
    collection.foreign_members = Some(members);
    Ok(collection)
}

fn feature(value: GeometryValue, properties: serde_json::Value) -> Feature {
    Feature {
        bbox: None,
        geometry: Some(Geometry::new(value)),
        id: None,
        properties: properties.as_object().cloned(),
        foreign_members: None,
    }
}

/// Reads telemetry.csv into stage pieces per vehicle, in vehicle then time order.
fn read_tracks(
    path: &Path,
    min_interval_s: f64,
    to_position: &dyn Fn(LocalPoint) -> Position,
) -> Result<Vec<TrackPiece>, ReportError> {
    let file = std::fs::File::open(path).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut reader = csv::Reader::from_reader(std::io::BufReader::with_capacity(1 << 20, file));
    let headers = reader
        .headers()
        .map_err(|e| telemetry_error(path, &e))?
        .clone();
    let missing: Vec<&str> = ["t_s", "vehicle", "stage", "x_m", "y_m", "z_m"]
        .into_iter()
        .filter(|c| !headers.iter().any(|h| h == *c))
        .collect();
    if !missing.is_empty() {
        return Err(ReportError::MissingColumns {
            path: path.to_path_buf(),
            columns: missing.join(", "),
        });
    }
    let mut open: BTreeMap<usize, TrackPiece> = BTreeMap::new();
    let mut done: Vec<TrackPiece> = Vec::new();
    for row in reader.deserialize::<TrackRow>() {
        let row = row.map_err(|e| telemetry_error(path, &e))?;
        // A removed airframe's rows repeat its last state: its track ends where it was removed.
        let status = row.status.unwrap_or_else(|| "ok".to_string());
        let removed = status == "lost";
        let position = to_position(LocalPoint {
            east_m: row.x_m,
            north_m: row.y_m,
            up_m: row.z_m,
        });
        let continues = open
            .get(&row.vehicle)
            .is_some_and(|p| p.stage == row.stage && p.flown_by == status);
        if !continues {
            if let Some(finished) = open.remove(&row.vehicle) {
                done.push(finish(finished));
            }
            if removed {
                continue;
            }
            open.insert(
                row.vehicle,
                TrackPiece {
                    vehicle: row.vehicle,
                    stage: row.stage,
                    flown_by: status,
                    t_start_s: row.t_s,
                    t_end_s: row.t_s,
                    times_s: vec![row.t_s],
                    points: vec![position],
                    pending: None,
                },
            );
            continue;
        }
        let piece = open.get_mut(&row.vehicle).expect("checked above");
        piece.t_end_s = row.t_s;
        let last_kept_t_s = *piece.times_s.last().expect("a piece starts with a point");
        if row.t_s - last_kept_t_s >= min_interval_s {
            piece.times_s.push(row.t_s);
            piece.points.push(position);
            piece.pending = None;
        } else {
            piece.pending = Some((row.t_s, position));
        }
    }
    done.extend(open.into_values().map(finish));
    done.sort_by(|a, b| {
        a.vehicle
            .cmp(&b.vehicle)
            .then(a.t_start_s.total_cmp(&b.t_start_s))
    });
    Ok(done)
}

fn finish(mut piece: TrackPiece) -> TrackPiece {
    if let Some((t_s, last)) = piece.pending.take() {
        piece.times_s.push(t_s);
        piece.points.push(last);
    }
    // A LineString needs two positions; a stage of one row is a point repeated.
    if piece.points.len() == 1 {
        piece.times_s.push(piece.times_s[0]);
        piece.points.push(piece.points[0].clone());
    }
    piece
}

fn telemetry_error(path: &Path, e: &csv::Error) -> ReportError {
    ReportError::Telemetry {
        path: path.to_path_buf(),
        line: e.position().map(|p| p.line()).unwrap_or(0),
        message: e.to_string(),
    }
}
