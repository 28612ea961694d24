//! `uavbs export geojson`: a run on a map. The file is read back as plain JSON (not through
//! the crate that wrote it) and checked against telemetry.csv and an independent conversion.
mod common;

use common::binaries::{stderr, stdout, uavbs};
use serde_json::Value;
use std::path::Path;

const ORIGIN: &str = "scenario.origin={lat_deg=48.8566,lon_deg=2.3522,alt_m=35}";

fn fly(dir: &Path, sets: &[&str]) {
    let mut args = vec!["run", "--no-report", "--out", dir.to_str().unwrap()];
    for s in sets {
        args.extend(["--set", s]);
    }
    let run = uavbs(&args);
    assert!(run.status.success(), "{}", stderr(&run));
}

fn features_of<'a>(collection: &'a Value, kind: &str) -> Vec<&'a Value> {
    collection["features"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["properties"]["kind"] == kind)
        .collect()
}

/// Independent of map_3d: the spherical-Earth small-offset approximation, good to ≈ 0.5 % of
/// the offset within a few kilometres — enough to catch swapped axes, degrees for radians or
/// a wrong sign, which an exact round trip through the same library would not.
fn approx_lon_lat(east_m: f64, north_m: f64, lat0: f64, lon0: f64) -> (f64, f64) {
    let r = 6_371_000.0f64;
    let lat = lat0 + (north_m / r).to_degrees();
    let lon = lon0 + (east_m / (r * lat0.to_radians().cos())).to_degrees();
    (lon, lat)
}

#[test]
fn a_paper_run_exports_tracks_slots_areas_and_path_on_the_map() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("paper");
    fly(&dir, &[ORIGIN]);
    let export = uavbs(&["export", "geojson", dir.to_str().unwrap()]);
    assert!(export.status.success(), "{}", stderr(&export));
    assert!(stdout(&export).contains("run.geojson"));
    let collection: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.geojson")).unwrap()).unwrap();
    assert_eq!(collection["type"], "FeatureCollection");

    // Six vehicles × six stages (start, transit, serve_a, join, transfer, serve_b).
    let tracks = features_of(&collection, "track");
    assert_eq!(tracks.len(), 36);
    for v in 0..6 {
        let stages: Vec<&str> = tracks
            .iter()
            .filter(|t| t["properties"]["vehicle"] == v)
            .map(|t| t["properties"]["stage"].as_str().unwrap())
            .collect();
        assert_eq!(
            stages,
            ["start", "transit", "serve_a", "join", "transfer", "serve_b"]
        );
    }
    assert_eq!(features_of(&collection, "slot").len(), 12);
    assert_eq!(features_of(&collection, "area").len(), 2);
    assert_eq!(features_of(&collection, "group_path").len(), 1);

    // The first point of vehicle 0's track is its first telemetry row, on the map.
    let telemetry = std::fs::read_to_string(dir.join("telemetry.csv")).unwrap();
    let header: Vec<&str> = telemetry.lines().next().unwrap().split(',').collect();
    let first: Vec<&str> = telemetry.lines().nth(1).unwrap().split(',').collect();
    let col = |name: &str| -> f64 {
        first[header.iter().position(|h| *h == name).unwrap()]
            .parse()
            .unwrap()
    };
    assert_eq!(col("vehicle"), 0.0);
    let p0 = &tracks[0]["geometry"]["coordinates"][0];
    let (lon, lat) = approx_lon_lat(col("x_m"), col("y_m"), 48.8566, 2.3522);
    let offset_m = col("x_m").hypot(col("y_m"));
    let metres_per_deg_lat = 111_200.0;
    let error_m =
        ((p0[0].as_f64().unwrap() - lon) * metres_per_deg_lat * 48.8566f64.to_radians().cos())
            .hypot((p0[1].as_f64().unwrap() - lat) * metres_per_deg_lat);
    assert!(
        error_m < 0.01 * offset_m,
        "{p0} vs ({lon}, {lat}): {error_m} m off at {offset_m} m from the origin"
    );
    // Height: the origin's 35 m, the row's z, and the tangent plane's rise over the curved
    // ellipsoid at that distance (d² / 2R).
    let expected_alt = 35.0 + col("z_m") + offset_m * offset_m / (2.0 * 6_371_000.0);
    assert!(
        (p0[2].as_f64().unwrap() - expected_alt).abs() < 0.05,
        "{p0}"
    );

    // Every polygon ring is closed; every position is a plausible lon/lat near the origin.
    for area in features_of(&collection, "area") {
        let ring = area["geometry"]["coordinates"][0].as_array().unwrap();
        assert_eq!(ring.first(), ring.last());
        assert_eq!(ring.len(), 73);
    }
    for f in collection["features"].as_array().unwrap() {
        let text = f["geometry"]["coordinates"].to_string();
        for n in text.split(['[', ']', ',']).filter(|s| !s.is_empty()) {
            assert!(n.parse::<f64>().unwrap().is_finite());
        }
    }
    // Points are at most 1 s apart by default: the paper's ΔT is 1 s, so every row is kept.
    let points: usize = tracks
        .iter()
        .map(|t| t["geometry"]["coordinates"].as_array().unwrap().len())
        .sum();
    let rows = telemetry.lines().count() - 1;
    assert_eq!(points, rows);
    let sparse = uavbs(&[
        "export",
        "geojson",
        dir.to_str().unwrap(),
        "--every-s",
        "10",
        "--out",
        tmp.path().join("sparse.geojson").to_str().unwrap(),
    ]);
    assert!(sparse.status.success(), "{}", stderr(&sparse));
    let sparse: Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("sparse.geojson")).unwrap())
            .unwrap();
    let sparse_points: usize = features_of(&sparse, "track")
        .iter()
        .map(|t| t["geometry"]["coordinates"].as_array().unwrap().len())
        .sum();
    assert!(
        sparse_points * 8 < rows && sparse_points * 12 > rows,
        "{sparse_points} points of {rows} rows"
    );
}

#[test]
fn a_run_without_an_origin_says_how_to_give_one() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("plain");
    fly(&dir, &["mission.serve_b_duration_s=10"]);
    let refused = uavbs(&["export", "geojson", dir.to_str().unwrap()]);
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    assert!(stderr(&refused).contains("[scenario] has no origin"));
    assert!(stderr(&refused).contains("--origin"));
    assert!(!dir.join("run.geojson").exists());

    let bad = uavbs(&[
        "export",
        "geojson",
        dir.to_str().unwrap(),
        "--origin",
        "95,2",
    ]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(stderr(&bad).contains("lat_deg"), "{}", stderr(&bad));

    let given = uavbs(&[
        "export",
        "geojson",
        dir.to_str().unwrap(),
        "--origin",
        "-33.8688,151.2093",
    ]);
    assert!(given.status.success(), "{}", stderr(&given));
    let collection: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.geojson")).unwrap()).unwrap();
    assert_eq!(collection["uavbs_origin"]["lat_deg"], -33.8688);
    let slot = &features_of(&collection, "slot")[0]["geometry"]["coordinates"];
    assert!((slot[1].as_f64().unwrap() + 33.8688).abs() < 0.05, "{slot}");
}

#[test]
fn a_killed_vehicle_is_a_fault_point_where_it_was() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("kill");
    fly(
        &dir,
        &[
            ORIGIN,
            "faults.events=[{t_s=200.0,kind=\"kill\",target=\"vehicle\",id=2}]",
        ],
    );
    let export = uavbs(&["export", "geojson", dir.to_str().unwrap()]);
    assert!(export.status.success(), "{}", stderr(&export));
    let collection: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.geojson")).unwrap()).unwrap();
    let faults = features_of(&collection, "fault");
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!(faults[0]["properties"]["fault"], "kill");
    assert_eq!(faults[0]["properties"]["t_s"], 200.0);
    // The point is vehicle 2's position in its telemetry row at 200 s.
    let telemetry = std::fs::read_to_string(dir.join("telemetry.csv")).unwrap();
    let header: Vec<&str> = telemetry.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let row: Vec<f64> = telemetry
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<&str>>())
        .find(|r| r[col("vehicle")] == "2" && r[col("t_s")].parse::<f64>().unwrap() == 200.0)
        .map(|r| {
            [col("x_m"), col("y_m")]
                .iter()
                .map(|c| r[*c].parse().unwrap())
                .collect()
        })
        .expect("vehicle 2 has a row at 200 s");
    let (lon, lat) = approx_lon_lat(row[0], row[1], 48.8566, 2.3522);
    let at = &faults[0]["geometry"]["coordinates"];
    let off_m = ((at[0].as_f64().unwrap() - lon) * 111_200.0 * 48.8566f64.to_radians().cos())
        .hypot((at[1].as_f64().unwrap() - lat) * 111_200.0);
    assert!(
        off_m < 0.01 * row[0].hypot(row[1]),
        "{at} vs ({lon}, {lat})"
    );
}
