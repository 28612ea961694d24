//! The Foxglove channels of a run: `uavbs export mcap`, `uavbs run --mcap` and `uavbs run
//! --foxglove`. The MCAP files are read back by an independent reader (Python's `mcap`
//! package, tests/mcap_read.py, in the venv that .ci/run makes) and checked against
//! telemetry.csv; the live server is read by a WebSocket client speaking the Foxglove protocol.
mod common;

use common::binaries::{stderr, stdout, uavbs};
use serde_json::Value;
use std::collections::BTreeMap;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const ORIGIN: &str = "scenario.origin={lat_deg=48.8566,lon_deg=2.3522,alt_m=35}";
const KILL_VEHICLE_2: &str = "faults.events=[{t_s=200.0,kind=\"kill\",target=\"vehicle\",id=2}]";

/// The venv python with `mcap`: $UAVBS_MCAP_PYTHON (set by .ci/run), else target/mcap-venv,
/// made here from PyPI when it is missing so that `cargo test` alone works on a fresh machine.
fn mcap_python() -> PathBuf {
    static MAKING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let has_reader = |python: &Path| {
        Command::new(python)
            .args(["-c", "import mcap, zstandard"])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if let Some(path) = std::env::var_os("UAVBS_MCAP_PYTHON").map(PathBuf::from) {
        assert!(
            has_reader(&path),
            "UAVBS_MCAP_PYTHON={} has no `mcap` and `zstandard`: install them into it, or unset \
             it to let this test make target/mcap-venv",
            path.display()
        );
        return path;
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/mcap-venv");
    let path = venv.join("bin/python");
    let _one_at_a_time = MAKING.lock().unwrap_or_else(|e| e.into_inner());
    if !has_reader(&path) {
        let made = Command::new("python3")
            .args(["-m", "venv"])
            .arg(&venv)
            .status()
            .is_ok_and(|s| s.success())
            && Command::new(&path)
                .args(["-m", "pip", "install", "-q", "mcap", "zstandard"])
                .status()
                .is_ok_and(|s| s.success());
        assert!(
            made && has_reader(&path),
            "could not make {} with `mcap` and `zstandard` (python3 -m venv, then pip from \
             PyPI): on Debian install python3-venv, or point UAVBS_MCAP_PYTHON at a python \
             that has both",
            venv.display()
        );
    }
    path
}

/// What tests/mcap_read.py makes of a recording (with the messages.csv beside `telemetry`).
fn read_back(mcap: &Path, telemetry: &Path) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/mcap_read.py");
    let messages = telemetry.with_file_name("messages.csv");
    let out = Command::new(mcap_python())
        .arg(script)
        .arg(mcap)
        .arg(telemetry)
        .arg(&messages)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "mcap_read.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Rows per vehicle in telemetry.csv.
fn rows_per_vehicle(telemetry: &Path) -> BTreeMap<u64, u64> {
    let mut reader = csv::Reader::from_path(telemetry).unwrap();
    let column = reader
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == "vehicle")
        .unwrap();
    let mut counts = BTreeMap::new();
    for record in reader.records() {
        *counts
            .entry(record.unwrap()[column].parse().unwrap())
            .or_insert(0) += 1;
    }
    counts
}

/// Data rows of messages.csv.
fn message_rows(dir: &Path) -> u64 {
    let text = std::fs::read_to_string(dir.join("messages.csv")).unwrap();
    text.lines().count() as u64 - 1
}

fn topic<'a>(report: &'a Value, name: &str) -> &'a Value {
    &report["topics"][name]
}

/// Every channel of a recording of `dir`: counts per vehicle equal to its telemetry rows, the
/// standard schemas, values equal to telemetry.csv's.
fn check_recording(report: &Value, dir: &Path, with_fix: bool) {
    let telemetry = dir.join("telemetry.csv");
    assert_eq!(
        report["mismatch_count"], 0,
        "values differ from telemetry.csv: {}",
        report["mismatches"]
    );
    let per_vehicle = rows_per_vehicle(&telemetry);
    assert_eq!(per_vehicle.len(), 6);
    for (v, rows) in &per_vehicle {
        for (kind, schema) in [
            ("transform", "foxglove.FrameTransform"),
            ("pose", "foxglove.PoseInFrame"),
            ("series", "uavbs.VehicleSeries"),
        ] {
            let t = topic(report, &format!("/vehicle_{v}/{kind}"));
            assert_eq!(t["count"], *rows, "/vehicle_{v}/{kind}: {t}");
            assert_eq!(t["schema"], schema);
        }
        let fix = topic(report, &format!("/vehicle_{v}/fix"));
        if with_fix {
            assert_eq!(fix["count"], *rows);
            assert_eq!(fix["schema"], "foxglove.LocationFix");
        } else {
            assert!(fix.is_null(), "no origin, no fix: {fix}");
        }
    }
    assert_eq!(topic(report, "/vehicle_0/series")["encoding"], "json");
    assert_eq!(
        topic(report, "/vehicle_0/transform")["encoding"],
        "protobuf"
    );
    // One scene update per logged tick (the virtual points), one per assignment (its legs),
    // plus the static scene every 10 s.
    let ticks = per_vehicle[&0];
    let scene = topic(report, "/scene");
    assert_eq!(scene["schema"], "foxglove.SceneUpdate");
    let summary = common::binaries::summary(dir);
    let assignments = summary["assignments"].as_array().unwrap().len() as u64;
    let extra = scene["count"].as_u64().unwrap() - ticks - assignments;
    let sim_time_s = summary["sim_time_s"].as_f64().unwrap();
    assert!(
        extra >= (sim_time_s / 10.0) as u64 && extra <= (sim_time_s / 10.0) as u64 + 2,
        "{extra} static scenes over {sim_time_s} s"
    );
    // The log: a stage change per vehicle per stage, every assignment, every fault.
    let log = &report["log_names"];
    assert_eq!(
        log["assignment"],
        summary["assignments"].as_array().unwrap().len()
    );
    assert_eq!(
        log["fault"].as_u64().unwrap_or(0),
        summary["faults"].as_array().map_or(0, |f| f.len() as u64)
    );
    assert_eq!(log["fault_outcome"], log["fault"]);
    assert!(log["stage"].as_u64().unwrap() >= 6 * 5, "{log}");
    // The traffic: one message per rate bin of each class.
    for (class, points) in summary["message_rate"].as_object().unwrap() {
        assert_eq!(
            report["message_classes"][class],
            points.as_array().unwrap().len(),
            "{class}"
        );
    }
    // Every coordination message, one MCAP message per row of messages.csv (the reader
    // compared their fields), and the summary counts as many.
    let messages = &report["messages"];
    assert_eq!(
        topic(report, "/messages")["schema"],
        "uavbs.CoordinationMessage"
    );
    assert_eq!(messages["count"], message_rows(dir), "{messages}");
    assert_eq!(
        summary["message_log"]["rows"], messages["count"],
        "{}",
        summary["message_log"]
    );
    assert_eq!(summary["message_log"]["left_out"], 0);
}

/// The paper scenario with loose coupling: 3 law changes × 6 vehicles, every one delivered;
/// the first six are the start circles of t = 0, one per vehicle, in vehicle order.
fn check_paper_messages(report: &Value, dir: &Path) {
    let summary = common::binaries::summary(dir);
    let messages = &report["messages"];
    assert_eq!(messages["count"], 18, "{messages}");
    assert_eq!(summary["messages"]["coordination"]["count"], 18);
    assert_eq!(messages["fates"], serde_json::json!({"delivered": 18}));
    assert_eq!(messages["kinds"], serde_json::json!({"virtual_point": 18}));
    for (v, first) in messages["first"].as_array().unwrap().iter().enumerate() {
        // (sent_s, delivered_s, kind, sender, receiver, seq, bytes, wall ns, fate)
        assert_eq!(first[0], 0.0, "{first}");
        assert_eq!(first[1], 0.0, "{first}");
        assert_eq!(first[3], "coordinator");
        assert_eq!(first[4], format!("vehicle_{v}"));
        assert_eq!(
            first[6],
            std::mem::size_of::<uavbs::roles::messages::VirtualPointMsg>(),
            "{first}"
        );
    }
}

#[test]
fn a_recorded_run_and_its_export_read_back_the_same_in_the_mcap_reader() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("paper");
    let run = uavbs(&[
        "run",
        "--no-report",
        "--mcap",
        "--set",
        ORIGIN,
        "--set",
        KILL_VEHICLE_2,
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(stdout(&run).contains("run.mcap"), "{}", stdout(&run));
    let exported = tmp.path().join("exported.mcap");
    let export = uavbs(&[
        "export",
        "mcap",
        dir.to_str().unwrap(),
        "--out",
        exported.to_str().unwrap(),
    ]);
    assert!(export.status.success(), "{}", stderr(&export));
    assert!(
        stdout(&export).contains("exported.mcap"),
        "{}",
        stdout(&export)
    );
    let telemetry = dir.join("telemetry.csv");
    let recorded = read_back(&dir.join("run.mcap"), &telemetry);
    check_recording(&recorded, &dir, true);
    assert_eq!(recorded["log_names"]["fault"], 1);
    // The in-process engine has no transport: no wall-clock latency.
    assert_eq!(recorded["messages"]["with_wall_latency"], 0);
    let exported = read_back(&exported, &telemetry);
    assert_eq!(
        recorded["topics"], exported["topics"],
        "recorded while flying and exported afterwards"
    );
    // Nothing half-written is left beside the file.
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            name.ends_with(".tmp").then_some(name)
        })
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn each_coordination_message_of_the_paper_scenario_is_on_messages_at_its_delivery() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("paper");
    let run = uavbs(&["run", "--no-report", "--out", dir.to_str().unwrap()]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert_eq!(message_rows(&dir), 18);
    let export = uavbs(&["export", "mcap", dir.to_str().unwrap()]);
    assert!(export.status.success(), "{}", stderr(&export));
    let report = read_back(&dir.join("run.mcap"), &dir.join("telemetry.csv"));
    check_recording(&report, &dir, false);
    check_paper_messages(&report, &dir);
}

#[test]
fn export_of_a_directory_that_is_no_run_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let export = uavbs(&["export", "mcap", tmp.path().to_str().unwrap()]);
    assert!(!export.status.success());
    assert!(
        stderr(&export).contains("config.toml"),
        "{}",
        stderr(&export)
    );
    assert!(!tmp.path().join("run.mcap").exists());
}

/// The Foxglove WebSocket protocol, client side: subscribes to `topics` and hands each
/// message received on them, in the order received, to `keep_going` (topic, payload) until it
/// says stop, the server closes the connection or 120 s passed; returns them all.
fn receive_in_order(
    port: u16,
    topics: &[&str],
    mut keep_going: impl FnMut(&str, &[u8]) -> bool,
) -> Vec<(String, Vec<u8>)> {
    use tungstenite::client::IntoClientRequest;
    use tungstenite::Message;
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let stream = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let (mut socket, _) = tungstenite::client(request, stream).unwrap();
    let mut subscriptions: BTreeMap<u32, String> = BTreeMap::new();
    let mut received = Vec::new();
    let give_up = Instant::now() + Duration::from_secs(120);
    while Instant::now() < give_up {
        let Ok(message) = socket.read() else {
            break;
        };
        match message {
            Message::Text(text) => {
                let op: Value = serde_json::from_str(&text).unwrap();
                if op["op"] != "advertise" {
                    continue;
                }
                let mut subscribe = Vec::new();
                for channel in op["channels"].as_array().unwrap() {
                    let name = channel["topic"].as_str().unwrap();
                    if topics.contains(&name) {
                        let id = subscriptions.len() as u32 + 1;
                        subscriptions.insert(id, name.to_string());
                        subscribe.push(serde_json::json!({"id": id, "channelId": channel["id"]}));
                    }
                }
                if !subscribe.is_empty() {
                    let message =
                        serde_json::json!({"op": "subscribe", "subscriptions": subscribe});
                    socket.send(Message::text(message.to_string())).unwrap();
                }
            }
            // Opcode 1 (message data): subscription id u32, log time u64, payload (LE).
            Message::Binary(data) if data.first() == Some(&1) => {
                let id = u32::from_le_bytes(data[1..5].try_into().unwrap());
                let topic = subscriptions[&id].clone();
                let payload = data[13..].to_vec();
                let more = keep_going(&topic, &payload);
                received.push((topic, payload));
                if !more {
                    break;
                }
            }
            Message::Close(_) => break,
            _ => {}
        }
    }
    let _ = socket.close(None);
    received
}

/// Subscribes to `topics` and returns the payloads received on each, until `wanted` messages
/// arrived on every one.
fn receive_live(port: u16, topics: &[&str], wanted: usize) -> BTreeMap<String, Vec<Vec<u8>>> {
    let mut received: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    receive_in_order(port, topics, |topic, payload| {
        received
            .entry(topic.to_string())
            .or_default()
            .push(payload.to_vec());
        !topics
            .iter()
            .all(|t| received.get(*t).is_some_and(|m| m.len() >= wanted))
    });
    received
}

/// The `name` and `message` of a foxglove.Log (protobuf fields 4 and 3).
fn log_entry(payload: &[u8]) -> (String, String) {
    let varint = |i: &mut usize| {
        let (mut value, mut shift) = (0u64, 0);
        loop {
            let b = payload[*i];
            *i += 1;
            value |= u64::from(b & 0x7f) << shift;
            if b < 0x80 {
                return value;
            }
            shift += 7;
        }
    };
    let (mut name, mut message) = (String::new(), String::new());
    let mut i = 0;
    while i < payload.len() {
        let key = varint(&mut i);
        match key & 7 {
            0 => {
                varint(&mut i);
            }
            1 => i += 8,
            5 => i += 4,
            2 => {
                let len = varint(&mut i) as usize;
                let text = String::from_utf8_lossy(&payload[i..i + len]).into_owned();
                match key >> 3 {
                    3 => message = text,
                    4 => name = text,
                    _ => {}
                }
                i += len;
            }
            wire => panic!("wire type {wire} in a Log"),
        }
    }
    (name, message)
}

/// The port a `uavbs run --foxglove=127.0.0.1:0` serves on, from its stdout.
fn served_port(lines: &mut impl Iterator<Item = std::io::Result<String>>) -> u16 {
    loop {
        let line = lines
            .next()
            .expect("uavbs prints the server's address before the fleet flies")
            .unwrap();
        if let Some(rest) = line.strip_prefix("foxglove: serving on ws://127.0.0.1:") {
            break rest.split_whitespace().next().unwrap().parse().unwrap();
        }
    }
}

/// A vehicle killed at t = 600 s of a realtime fleet: the fault's Log entry, and the
/// assignment the survivors re-form by (with its legs on the scene), reach a client while the
/// vehicles still fly (telemetry of later times follows them) and before the end-of-run
/// channels (the fault's outcome, the rate series).
#[test]
fn a_live_client_sees_a_fault_and_the_reassignment_while_the_fleet_flies() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("fault-live");
    let mut run = common::process::launch_realtime(
        "100",
        &[
            "--no-report",
            "--set",
            "faults.events=[{t_s=600.0,kind=\"kill\",target=\"vehicle\",id=2}]",
            "--foxglove=127.0.0.1:0",
            "--out",
            dir.to_str().unwrap(),
        ],
    );
    let mut lines = std::io::BufReader::new(run.take_stdout()).lines();
    let port = served_port(&mut lines);
    let rest = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>());
    let received = receive_in_order(
        port,
        &["/log", "/vehicle_0/series", "/scene", "/messages/rate"],
        |topic, _| topic != "/messages/rate",
    );
    let out = run.wait_output(Duration::from_secs(240));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    rest.join().unwrap();
    // What arrived, in order: the log's names, and the series' times.
    let position = |wanted: &dyn Fn(&str, &[u8]) -> bool| {
        received
            .iter()
            .position(|(topic, payload)| wanted(topic, payload))
    };
    let is_log = |name: &'static str| {
        move |topic: &str, payload: &[u8]| topic == "/log" && log_entry(payload).0 == name
    };
    let fault = position(&is_log("fault")).expect("the fault's Log entry arrives");
    let (_, text) = log_entry(&received[fault].1);
    assert_eq!(text, "fault: kill vehicle 2");
    let reassigned = received[fault..]
        .iter()
        .position(|(t, p)| t == "/log" && log_entry(p).0 == "assignment")
        .map(|k| fault + k)
        .expect("the survivors re-form by a new assignment");
    let legs = received[fault..]
        .iter()
        .position(|(t, p)| t == "/scene" && p.windows(10).any(|w| w == b"assignment"))
        .map(|k| fault + k)
        .expect("the reassignment's legs are drawn");
    let later_series = received[reassigned.max(legs)..]
        .iter()
        .filter(|(t, p)| {
            t == "/vehicle_0/series"
                && serde_json::from_slice::<Value>(p).unwrap()["t_s"]
                    .as_f64()
                    .unwrap()
                    > 600.0
        })
        .count();
    assert!(
        later_series > 10,
        "the vehicles fly on after the fault and the reassignment reached the client ({later_series} rows later)"
    );
    let end = position(&|t, _| t == "/messages/rate").expect("the run's end reaches the client");
    let outcome = position(&is_log("fault_outcome")).expect("the fault's outcome at the end");
    assert!(fault < reassigned && reassigned < end && fault < outcome);
}

#[test]
fn a_fleet_of_processes_is_served_live_to_a_foxglove_client_and_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("live");
    let mut run = common::process::launch_realtime(
        "100",
        &[
            "--no-report",
            "--mcap",
            "--foxglove=127.0.0.1:0",
            "--out",
            dir.to_str().unwrap(),
        ],
    );
    let mut lines = std::io::BufReader::new(run.take_stdout()).lines();
    let port = served_port(&mut lines);
    let received = receive_live(port, &["/vehicle_3/series", "/vehicle_3/transform"], 20);
    let series = &received["/vehicle_3/series"];
    assert!(series.len() >= 20, "{} series messages", series.len());
    let mut last_t_s = f64::NEG_INFINITY;
    for payload in series {
        let m: Value = serde_json::from_slice(payload).unwrap();
        assert_eq!(m["vehicle"], 3);
        let t_s = m["t_s"].as_f64().unwrap();
        assert!(t_s > last_t_s, "in time order: {t_s} after {last_t_s}");
        last_t_s = t_s;
    }
    assert!(received["/vehicle_3/transform"].len() >= 20);
    // Read the rest of stdout so the launcher never blocks on a full pipe.
    let rest = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>());
    let out = run.wait_output(Duration::from_secs(240));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rest = rest.join().unwrap().join("\n");
    assert!(rest.contains("run.mcap"), "{rest}");
    // No origin in this scenario: no LocationFix channel.
    let report = read_back(&dir.join("run.mcap"), &dir.join("telemetry.csv"));
    check_recording(&report, &dir, false);
    check_paper_messages(&report, &dir);
    // Measured over iceoryx2, each one.
    assert_eq!(report["messages"]["with_wall_latency"], 18);
}
