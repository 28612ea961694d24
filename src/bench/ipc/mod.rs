//! `uavbs bench ipc`: ping-pong between two processes, raw iceoryx2 against the project's
//! transport ([`crate::engine::ipc`]) and against the virtual-point channel as the coordinator
//! and the vehicles use it, each with event-driven waiting and with busy polling, all measured
//! in one run.
//!
//! The parent starts its own executable as the child ([`CHILD_ARGS`] `CASE MODE RUN_ID`) once
//! per case; the child echoes every message back. One-way latency is half the round trip
//! measured in the parent. Cases run in ABBA order over the rounds (forward, then backward,
//! ...) so that drifting machine load hits every implementation alike.
//!
//! Raw iceoryx2 runs twice: with a 64-byte payload (against the project's transport carrying
//! the same 64 bytes) and with `size_of::<VirtualPointMsg>()` bytes (against the virtual-point
//! channel), so that every ratio compares equal payload sizes.
mod sides;

use crate::engine::accounting::latency::LatencyRecorder;
use crate::engine::accounting::messages::Ledger;
use crate::engine::ipc::{Capacity, IpcError, RunScope, WaitMode};
use crate::roles::messages::VirtualPointMsg;
use hdrhistogram::Histogram;
use sides::*;
use std::fmt::Debug;
use std::mem::size_of;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Arguments the parent puts before `CASE MODE RUN_ID` when it starts itself as the child: the
/// executable must be `uavbs` (see `bins/uavbs.rs`).
pub const CHILD_ARGS: [&str; 3] = ["bench", "ipc", "--child"];

/// The project's target: the virtual-point channel at most this many times raw iceoryx2.
pub const TARGET_RATIO: f64 = 1.3;

/// Sequence numbers of measured pings start here; handshake pings count up from 0.
const FIRST_MEASURED_SEQ: u64 = 1 << 40;

/// Longest a single reply may take before the run is declared broken.
const REPLY_TIMEOUT: Duration = Duration::from_secs(30);

/// Longest the child waits for the next message before it gives up.
const CHILD_PATIENCE: Duration = Duration::from_secs(120);

/// Highest one-way latency the histograms hold (60 s); longer ones saturate.
const HIGHEST_NS: u64 = 60_000_000_000;

const CAPS: Capacity = Capacity {
    publishers: 1,
    subscribers: 1,
    nodes: 2,
    buffer: 16,
    history: 0,
};

/// Everything that can stop the benchmark.
#[derive(Debug, thiserror::Error)]
pub enum BenchIpcError {
    #[error("{0}")]
    Ipc(#[from] IpcError),
    #[error("raw iceoryx2: {step} failed: {detail}")]
    Raw { step: &'static str, detail: String },
    #[error("cannot start the child process {exe}: {source}")]
    Spawn {
        exe: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Protocol(String),
    #[error("{field} = {value:?} is invalid: {allowed}")]
    BadArgument {
        field: &'static str,
        value: String,
        allowed: &'static str,
    },
}

impl BenchIpcError {
    /// 2 when the command line is wrong, 1 when the measurement failed.
    /// 2 for an argument that cannot work, 1 for a measurement that failed.
    pub fn exit_code(&self) -> u8 {
        match self {
            BenchIpcError::BadArgument { .. } => 2,
            _ => 1,
        }
    }
}

type Result<T> = std::result::Result<T, BenchIpcError>;

fn raw<E: Debug>(step: &'static str) -> impl FnOnce(E) -> BenchIpcError {
    move |e| BenchIpcError::Raw {
        step,
        detail: format!("{e:?}"),
    }
}

/// One transport and payload under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Case {
    /// Raw iceoryx2, 64-byte payload.
    Raw64,
    /// `uavbs::engine::ipc` `Sender`/`Receiver`, 64-byte payload.
    Ours64,
    /// Raw iceoryx2 with a payload the size of [`VirtualPointMsg`].
    RawVirtualPointSize,
    /// `Sender<VirtualPointMsg>`/`Receiver<VirtualPointMsg>` with the header stamp, the
    /// [`Ledger`] count and the [`LatencyRecorder`] record the role processes do per message.
    VirtualPointChannel,
}

impl Case {
    /// Every case, in the forward order of a round.
    pub const ALL: [Case; 4] = [
        Case::Raw64,
        Case::Ours64,
        Case::RawVirtualPointSize,
        Case::VirtualPointChannel,
    ];

    /// The name on the child's command line and in the table.
    pub fn name(self) -> &'static str {
        match self {
            Case::Raw64 => "raw-iceoryx2",
            Case::Ours64 => "ours",
            Case::RawVirtualPointSize => "raw-iceoryx2-vp",
            Case::VirtualPointChannel => "vp-channel",
        }
    }

    /// Payload bytes per message.
    pub fn payload_bytes(self) -> usize {
        match self {
            Case::Raw64 | Case::Ours64 => size_of::<Ping64>(),
            Case::RawVirtualPointSize | Case::VirtualPointChannel => size_of::<VirtualPointMsg>(),
        }
    }

    /// The raw iceoryx2 case of the same payload size: the denominator of this case's ratios.
    pub fn baseline(self) -> Case {
        match self {
            Case::Raw64 | Case::Ours64 => Case::Raw64,
            Case::RawVirtualPointSize | Case::VirtualPointChannel => Case::RawVirtualPointSize,
        }
    }

    pub fn parse(text: &str) -> Result<Case> {
        Case::ALL
            .into_iter()
            .find(|c| c.name() == text)
            .ok_or_else(|| BenchIpcError::BadArgument {
                field: "--child CASE",
                value: text.to_owned(),
                allowed: "raw-iceoryx2, ours, raw-iceoryx2-vp or vp-channel",
            })
    }
}

/// The name of a waiting mode on the child's command line and in the table.
pub fn mode_name(mode: WaitMode) -> &'static str {
    match mode {
        WaitMode::Event => "event",
        WaitMode::Spin => "spin",
    }
}

pub fn parse_mode(text: &str) -> Result<WaitMode> {
    match text {
        "event" => Ok(WaitMode::Event),
        "spin" => Ok(WaitMode::Spin),
        other => Err(BenchIpcError::BadArgument {
            field: "--child MODE",
            value: other.to_owned(),
            allowed: "event or spin",
        }),
    }
}

#[derive(Debug, Clone, Copy)]
enum Implementation {
    Raw,
    Ours,
}

/// The child's work: echo every message until one carries the stop mark.
fn echo<M: Probe>(side: &mut dyn Side<M>) -> Result<()> {
    loop {
        let Some(message) = side.recv(CHILD_PATIENCE)? else {
            return Err(BenchIpcError::Protocol(format!(
                "child: nothing received for {} s",
                CHILD_PATIENCE.as_secs()
            )));
        };
        if message.is_stop() {
            return Ok(());
        }
        side.send(&message)?;
    }
}

/// Runs this process as the child of one case (`CASE MODE RUN_ID` from the parent).
pub fn run_child(case: &str, mode: &str, run_id: &str) -> Result<()> {
    let (case, mode) = (Case::parse(case)?, parse_mode(mode)?);
    on_side(case, mode, run_id, false, &mut |side| side.echo())
}

/// What the parent or the child does with its side, for either payload type.
trait SideTask {
    fn echo(&mut self) -> Result<()>;
    fn measure(&mut self, warmup: u64, iterations: u64, h: &mut Histogram<u64>) -> Result<()>;
    fn stop(&mut self) -> Result<()>;
}

impl<M: Probe> SideTask for &mut dyn Side<M> {
    fn echo(&mut self) -> Result<()> {
        echo(*self)
    }

    fn measure(&mut self, warmup: u64, iterations: u64, h: &mut Histogram<u64>) -> Result<()> {
        measure(*self, warmup, iterations, h)
    }

    fn stop(&mut self) -> Result<()> {
        self.send(&M::probe(0, true))
    }
}

/// Builds this process's side of `case` and lends it to `f`.
fn on_side(
    case: Case,
    mode: WaitMode,
    id: &str,
    parent: bool,
    f: &mut dyn FnMut(&mut dyn SideTask) -> Result<()>,
) -> Result<()> {
    match case {
        Case::Raw64 => with_side::<Ping64>(Implementation::Raw, mode, id, parent, &mut |mut s| {
            f(&mut s)
        }),
        Case::Ours64 => {
            with_side::<Ping64>(Implementation::Ours, mode, id, parent, &mut |mut s| {
                f(&mut s)
            })
        }
        Case::RawVirtualPointSize => {
            with_side::<VirtualPointMsg>(Implementation::Raw, mode, id, parent, &mut |mut s| {
                f(&mut s)
            })
        }
        Case::VirtualPointChannel => {
            let (role, outgoing, incoming) = ends(parent);
            let mut side = VirtualPointSide {
                channel: OurSide::new(id, mode, role, outgoing, incoming)?,
                sent: Ledger::default(),
                latency: LatencyRecorder::default(),
            };
            let mut side: &mut dyn Side<VirtualPointMsg> = &mut side;
            f(&mut side)
        }
    }
}

/// Kills the child if the parent bails out early.
struct ChildGuard(Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn child_failed(e: std::io::Error) -> BenchIpcError {
    BenchIpcError::Protocol(format!("cannot watch the child process: {e}"))
}

/// Runs one case and records one-way latencies (RTT/2, ns) of the measured pings.
fn run_case(
    case: Case,
    mode: WaitMode,
    warmup: u64,
    iterations: u64,
    histogram: &mut Histogram<u64>,
) -> Result<()> {
    let scope = RunScope::fresh();
    let id = scope.run_id().to_owned();
    let result = on_side(case, mode, &id, true, &mut |side| {
        let exe = std::env::current_exe().map_err(|source| BenchIpcError::Spawn {
            exe: PathBuf::from("(current executable)"),
            source,
        })?;
        let child = Command::new(&exe)
            .args(CHILD_ARGS)
            .args([case.name(), mode_name(mode), &id])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .map_err(|source| BenchIpcError::Spawn {
                exe: exe.clone(),
                source,
            })?;
        let mut child = ChildGuard(child);
        side.measure(warmup, iterations, histogram)?;
        side.stop()?;
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Some(status) = child.0.try_wait().map_err(child_failed)? {
                return match status.success() {
                    true => Ok(()),
                    false => Err(BenchIpcError::Protocol(format!(
                        "the {} child ({}) ended with {status}",
                        case.name(),
                        mode_name(mode)
                    ))),
                };
            }
            if Instant::now() > deadline {
                return Err(BenchIpcError::Protocol(
                    "the child did not stop within 30 s of the stop message".into(),
                ));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    });
    let _ = scope.remove_leftovers();
    result
}

fn measure<M: Probe>(
    side: &mut dyn Side<M>,
    warmup: u64,
    iterations: u64,
    histogram: &mut Histogram<u64>,
) -> Result<()> {
    // Handshake: ping until the child's subscriber is connected and answers.
    let mut hello = 0u64;
    'handshake: loop {
        if hello > 3000 {
            return Err(BenchIpcError::Protocol(
                "the child never answered (3000 pings over 30 s)".into(),
            ));
        }
        side.send(&M::probe(hello, false))?;
        hello += 1;
        while let Some(pong) = side.recv(Duration::from_millis(10))? {
            if pong.seq() < FIRST_MEASURED_SEQ {
                break 'handshake;
            }
        }
    }
    for i in 0..warmup + iterations {
        let seq = FIRST_MEASURED_SEQ + i;
        let start = Instant::now();
        side.send(&M::probe(seq, false))?;
        loop {
            match side.recv(REPLY_TIMEOUT)? {
                // Late answers to handshake pings are skipped.
                Some(pong) if pong.seq() == seq => break,
                Some(_) => continue,
                None => {
                    return Err(BenchIpcError::Protocol(format!(
                        "no reply to ping {} within {} s",
                        i,
                        REPLY_TIMEOUT.as_secs()
                    )))
                }
            }
        }
        let rtt = start.elapsed();
        if i >= warmup {
            histogram.saturating_record((rtt.as_nanos() as u64 / 2).clamp(1, HIGHEST_NS));
        }
    }
    Ok(())
}

/// One case's one-way latencies in `mode` over `iterations` pings after `warmup` (one child
/// process), for benchmarks that compare other transports with iceoryx2.
pub fn latency(case: Case, mode: WaitMode, warmup: u64, iterations: u64) -> Result<CaseResult> {
    let mut h = Histogram::new_with_bounds(1, HIGHEST_NS, 3).expect("static bounds are valid");
    run_case(case, mode, warmup, iterations, &mut h)?;
    Ok(CaseResult {
        mode,
        case,
        p50_ns: h.value_at_quantile(0.50),
        p99_ns: h.value_at_quantile(0.99),
        max_ns: h.max(),
        mean_ns: h.mean(),
        samples: h.len(),
    })
}

/// How much to measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BenchIpcOptions {
    /// Measured pings per case and round.
    pub iterations: u64,
    /// Unmeasured pings before them.
    pub warmup: u64,
    /// Rounds; odd rounds run the cases backwards.
    pub rounds: u64,
}

impl Default for BenchIpcOptions {
    fn default() -> Self {
        BenchIpcOptions {
            iterations: 50_000,
            warmup: 2_000,
            rounds: 2,
        }
    }
}

/// One row of the table: one case in one waiting mode, over every round.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaseResult {
    pub mode: WaitMode,
    pub case: Case,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
    pub mean_ns: f64,
    pub samples: u64,
}

/// Runs every case in both waiting modes; rows in mode order, then [`Case::ALL`] order.
pub fn run(options: &BenchIpcOptions) -> Result<Vec<CaseResult>> {
    for (field, value) in [
        ("--iterations", options.iterations),
        ("--rounds", options.rounds),
    ] {
        if value == 0 {
            return Err(BenchIpcError::BadArgument {
                field,
                value: value.to_string(),
                allowed: "at least 1",
            });
        }
    }
    let mut rows = Vec::new();
    for mode in [WaitMode::Event, WaitMode::Spin] {
        let mut histograms: Vec<Histogram<u64>> = Case::ALL
            .iter()
            .map(|_| Histogram::new_with_bounds(1, HIGHEST_NS, 3).expect("static bounds are valid"))
            .collect();
        for round in 0..options.rounds {
            let mut order: Vec<usize> = (0..Case::ALL.len()).collect();
            if round % 2 == 1 {
                order.reverse();
            }
            for i in order {
                run_case(
                    Case::ALL[i],
                    mode,
                    options.warmup,
                    options.iterations,
                    &mut histograms[i],
                )?;
            }
        }
        for (case, h) in Case::ALL.into_iter().zip(&histograms) {
            rows.push(CaseResult {
                mode,
                case,
                p50_ns: h.value_at_quantile(0.50),
                p99_ns: h.value_at_quantile(0.99),
                max_ns: h.max(),
                mean_ns: h.mean(),
                samples: h.len(),
            });
        }
    }
    Ok(rows)
}

/// The table of `rows` (from [`run`]) with each case's ratios to raw iceoryx2 of the same
/// payload size, and whether the virtual-point channel meets [`TARGET_RATIO`].
pub fn table(rows: &[CaseResult]) -> String {
    let mut out = format!(
        "{:<6} {:<16} {:>5} {:>9} {:>9} {:>9} {:>9} {:>8} {:>7} {:>7} {:>7}\n",
        "mode",
        "case",
        "bytes",
        "p50_ns",
        "p99_ns",
        "max_ns",
        "mean_ns",
        "samples",
        "p50/raw",
        "p99/raw",
        "max/raw"
    );
    for row in rows {
        let base = rows
            .iter()
            .find(|b| b.mode == row.mode && b.case == row.case.baseline())
            .unwrap_or(row);
        let ratio = |a: u64, b: u64| a as f64 / b.max(1) as f64;
        out += &format!(
            "{:<6} {:<16} {:>5} {:>9} {:>9} {:>9} {:>9.0} {:>8} {:>7.2} {:>7.2} {:>7.2}\n",
            mode_name(row.mode),
            row.case.name(),
            row.case.payload_bytes(),
            row.p50_ns,
            row.p99_ns,
            row.max_ns,
            row.mean_ns,
            row.samples,
            ratio(row.p50_ns, base.p50_ns),
            ratio(row.p99_ns, base.p99_ns),
            ratio(row.max_ns, base.max_ns),
        );
    }
    for row in rows.iter().filter(|r| r.case == Case::VirtualPointChannel) {
        if let Some(base) = rows
            .iter()
            .find(|b| b.mode == row.mode && b.case == Case::RawVirtualPointSize)
        {
            let p50 = row.p50_ns as f64 / base.p50_ns.max(1) as f64;
            out += &format!(
                "target {}: vp-channel/raw p50 = {p50:.2} (target ≤ {TARGET_RATIO}: {})\n",
                mode_name(row.mode),
                if p50 <= TARGET_RATIO {
                    "met"
                } else {
                    "NOT met"
                }
            );
        }
    }
    out
}

/// The lines printed before the table: what is measured and on what machine.
pub fn preamble(options: &BenchIpcOptions) -> String {
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(0);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    format!(
        "ping-pong between two processes, one-way = RTT/2; {} pings per case after {} warm-up, \
         {} rounds (ABBA)\npayloads: raw-iceoryx2/ours {} B, raw-iceoryx2-vp/vp-channel {} B \
         (size_of VirtualPointMsg); ratios are to raw iceoryx2 of the same size\n\
         cores: {cores}, load average before: {}\n",
        options.iterations,
        options.warmup,
        options.rounds,
        size_of::<Ping64>(),
        size_of::<VirtualPointMsg>(),
        load.trim()
    )
}
