//! `uavbs bench ipc` end to end: every case in both waiting modes reaches the table with
//! positive, ordered figures and ratios that match them. No timing is asserted.
use std::process::Command;

/// `(mode, case, bytes, p50, p99, max, samples, p50 ratio)` of one table row.
type Row = (String, String, usize, u64, u64, u64, u64, f64);

fn parse_rows(stdout: &str) -> Vec<Row> {
    stdout
        .lines()
        .skip_while(|l| !l.starts_with("mode "))
        .skip(1)
        .take_while(|l| !l.starts_with("target "))
        .map(|line| {
            let f: Vec<&str> = line.split_whitespace().collect();
            assert_eq!(f.len(), 11, "row {line:?}");
            let n = |i: usize| {
                f[i].parse::<u64>()
                    .unwrap_or_else(|e| panic!("{line:?}: {e}"))
            };
            (
                f[0].to_owned(),
                f[1].to_owned(),
                n(2) as usize,
                n(3),
                n(4),
                n(5),
                n(7),
                f[8].parse().unwrap(),
            )
        })
        .collect()
}

#[test]
fn bench_ipc_prints_every_case_with_ordered_figures() {
    let out = Command::new(env!("CARGO_BIN_EXE_uavbs"))
        .args([
            "bench",
            "ipc",
            "--iterations",
            "2000",
            "--warmup",
            "200",
            "--rounds",
            "1",
        ])
        .output()
        .expect("uavbs starts");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "exit {:?}\nstdout:\n{stdout}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = parse_rows(&stdout);
    let vp_bytes = std::mem::size_of::<uavbs::roles::messages::VirtualPointMsg>();
    let expected = [
        ("raw-iceoryx2", 64),
        ("ours", 64),
        ("raw-iceoryx2-vp", vp_bytes),
        ("vp-channel", vp_bytes),
    ];
    assert_eq!(rows.len(), 8, "{stdout}");
    for (i, mode) in ["event", "spin"].iter().enumerate() {
        for (j, (case, bytes)) in expected.iter().enumerate() {
            let (m, c, b, p50, p99, max, samples, p50_ratio) = &rows[i * 4 + j];
            assert_eq!((m.as_str(), c.as_str(), *b), (*mode, *case, *bytes));
            assert!(
                *p50 > 0 && p50 <= p99 && p99 <= max,
                "{:?}",
                rows[i * 4 + j]
            );
            assert_eq!(*samples, 2000);
            // The ratio column is this row's p50 over its same-size raw row's p50.
            let raw_p50 = rows[i * 4 + (j / 2) * 2].3 as f64;
            assert!(
                (p50_ratio - *p50 as f64 / raw_p50).abs() < 0.006,
                "{stdout}"
            );
        }
    }
    let verdicts = stdout.lines().filter(|l| l.starts_with("target ")).count();
    assert_eq!(verdicts, 2, "{stdout}");
}

#[test]
fn bench_ipc_rejects_zero_iterations_with_exit_code_2() {
    let out = Command::new(env!("CARGO_BIN_EXE_uavbs"))
        .args(["bench", "ipc", "--iterations", "0"])
        .output()
        .expect("uavbs starts");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--iterations = \"0\""));
}
