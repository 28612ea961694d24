//! `uavbs bench net`: the cross-host transport, measured in one run.
//!
//! - **Latency**: ping-pong of a [`VirtualPointMsg`] between two processes through
//!   [`NetSender`]/[`NetReceiver`] (the virtual-point channel: wire encoding, frame checks,
//!   sequence tracking) against raw Zenoh pub/sub of the same frame bytes on the same sessions
//!   and publisher settings, so the ratio is what this project's layer adds. One-way latency is
//!   half the round trip, measured on the pinging side. It runs between two network
//!   namespaces of a [`Testbed`] (each end a child process in its own host) and on loopback;
//!   the same message over iceoryx2 on one host comes from [`crate::bench::ipc`]. Cases
//!   alternate in ABBA order over the rounds so that drifting load hits each alike.
//! - **Lockstep**: the paper scenario at 10 Hz control on a ground host and six air hosts
//!   (`uavbs run --engine net` on loopback), loose coupling and the tight virtual structure:
//!   ticks per second of the slowest host's loop and the multiple of real time.
//!
//! Every loop is bounded in count (pings, rounds, ticks) and in time (each wait).
use crate::core::config::{self, Config};
use crate::core::geometry::{vec2, Turn};
use crate::core::mission::VpLaw;
use crate::core::testbed::LinkConditions;
use crate::engine::ipc::{RunScope, WaitMode};
use crate::engine::net::wire::{encode_frame, FrameHeader, FORMAT_VERSION, FRAME_MAGIC};
use crate::engine::net::{NetEndpoints, NetError, NetReceiver, NetSender, NetSession};
use crate::fleet::net::launcher::{run_net, Loopback, NetLaunchOptions};
use crate::fleet::testbed::{Testbed, TestbedSpec};
use crate::roles::messages::{Header, VirtualPointMsg, COORDINATOR_ID};
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use zenoh::handlers::{RingChannel, RingChannelHandler};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::Wait;

/// Arguments the parent puts before `ROLE RUN_ID ENDPOINT ITERATIONS WARMUP ROUNDS` when it
/// starts itself as one end of a latency link (the executable must be `uavbs`).
pub const CHILD_ARGS: [&str; 3] = ["bench", "net", "--child"];

/// The project's target: the virtual-point channel at most this many times raw Zenoh at p50.
pub const TARGET_RATIO: f64 = 1.3;

/// The mark for loose coupling across hosts: at least this many times real time.
pub const LOOSE_COUPLING_MARK: f64 = 300.0;

/// Set to 1 to make a testbed that cannot be made an error instead of a skipped row.
pub const REQUIRE_TESTBED_ENV: &str = "UAVBS_REQUIRE_TESTBED";

/// A ping with this sequence number ends a case.
const STOP_SEQ: u64 = u64::MAX;
/// Sequence numbers of measured pings start here; handshake pings count up from 0.
const FIRST_MEASURED_SEQ: u64 = 1 << 40;
/// Longest a reply may take before the run is declared broken.
const REPLY_TIMEOUT: Duration = Duration::from_secs(30);
/// Longest the handshake of a case may take (the other end's subscriber must appear).
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(30);
/// Longest the echoing end waits for the next ping.
const ECHO_PATIENCE: Duration = Duration::from_secs(120);
/// Longest a child may run in all.
const CHILD_DEADLINE: Duration = Duration::from_secs(900);
/// Highest one-way latency the histograms hold (60 s).
const HIGHEST_NS: u64 = 60_000_000_000;
/// Offset of the frame header's sequence number in a frame.
const FRAME_SEQ_AT: usize = 24;

/// Everything that can stop the benchmark.
#[derive(Debug, thiserror::Error)]
pub enum BenchNetError {
    #[error("{0}")]
    Net(#[from] NetError),
    #[error("zenoh: {step} failed: {detail}")]
    Zenoh { step: &'static str, detail: String },
    #[error("{0}")]
    Protocol(String),
    #[error("{0}")]
    Testbed(#[from] crate::fleet::testbed::TestbedError),
    #[error("{0}")]
    Ipc(#[from] crate::bench::ipc::BenchIpcError),
    #[error("{0}")]
    Run(#[from] crate::fleet::run::RunError),
    #[error("{0}")]
    Config(#[from] config::ConfigError),
    #[error("{}: {source} (check that the folder exists and is writable)", .path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{field} = {value:?} is invalid: {allowed}")]
    BadArgument {
        field: &'static str,
        value: String,
        allowed: &'static str,
    },
}

impl BenchNetError {
    /// 2 for an argument that cannot work, 1 for a measurement that failed.
    pub fn exit_code(&self) -> u8 {
        match self {
            BenchNetError::BadArgument { .. } => 2,
            _ => 1,
        }
    }
}

type Result<T> = std::result::Result<T, BenchNetError>;

fn zenoh_failed<E: std::fmt::Display>(step: &'static str) -> impl FnOnce(E) -> BenchNetError {
    move |e| BenchNetError::Zenoh {
        step,
        detail: e.to_string(),
    }
}

/// How much to measure.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchNetOptions {
    /// Measured pings per case and round.
    pub iterations: u64,
    /// Unmeasured pings before them.
    pub warmup: u64,
    /// Rounds; odd rounds run the cases backwards.
    pub rounds: u64,
    /// Ticks of the lockstep runs (None: the whole paper mission at 10 Hz).
    pub ticks: Option<u64>,
    /// Where the JSON goes.
    pub json: PathBuf,
}

impl Default for BenchNetOptions {
    fn default() -> Self {
        Self {
            iterations: 5_000,
            warmup: 500,
            rounds: 4,
            ticks: None,
            json: PathBuf::from("runs/bench-net.json"),
        }
    }
}

/// A transport and message under test on one latency link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LatencyCase {
    /// Raw Zenoh pub/sub of a virtual-point frame's bytes.
    ZenohRaw,
    /// [`NetSender<VirtualPointMsg>`]/[`NetReceiver<VirtualPointMsg>`].
    VpChannel,
    /// Raw iceoryx2 with a payload the size of [`VirtualPointMsg`], one host.
    Iceoryx2Raw,
    /// The iceoryx2 virtual-point channel, one host.
    Iceoryx2Vp,
}

impl LatencyCase {
    pub fn name(self) -> &'static str {
        match self {
            LatencyCase::ZenohRaw => "zenoh-raw",
            LatencyCase::VpChannel => "vp-channel",
            LatencyCase::Iceoryx2Raw => "iceoryx2-raw",
            LatencyCase::Iceoryx2Vp => "iceoryx2-vp",
        }
    }

    /// The raw case of the same transport: the denominator of this case's ratio.
    pub fn baseline(self) -> LatencyCase {
        match self {
            LatencyCase::ZenohRaw | LatencyCase::VpChannel => LatencyCase::ZenohRaw,
            LatencyCase::Iceoryx2Raw | LatencyCase::Iceoryx2Vp => LatencyCase::Iceoryx2Raw,
        }
    }
}

/// The Zenoh cases, in the forward order of a round.
const ZENOH_CASES: [LatencyCase; 2] = [LatencyCase::ZenohRaw, LatencyCase::VpChannel];

/// One-way latencies of one case on one link, over every round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatencyRow {
    /// `netns` (two network namespaces), `loopback` (127.0.0.1) or `shm` (iceoryx2).
    pub link: String,
    pub case: LatencyCase,
    /// Bytes each message puts on the link (the frame; the message for iceoryx2).
    pub bytes: usize,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
    pub mean_ns: f64,
    pub samples: u64,
}

/// A latency link that was not measured, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkippedLink {
    pub link: String,
    pub reason: String,
}

/// One lockstep run across hosts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LockstepRow {
    pub strategy: String,
    pub hosts: usize,
    pub ticks: u64,
    pub dt_s: f64,
    /// The slowest host's lockstep loop.
    pub wall_time_s: f64,
    pub ticks_per_s: f64,
    pub real_time_factor: f64,
    /// Ticks at which the ground host synced every shard (round trips).
    pub syncs: u64,
    pub coordination_messages: u64,
    pub coordination_wire_bytes: u64,
    /// Processes started to run directory written.
    pub launch_wall_time_s: f64,
}

/// Everything `uavbs bench net` measured (its JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchNetReport {
    pub iterations: u64,
    pub warmup: u64,
    pub rounds: u64,
    pub cores: usize,
    pub load_before: String,
    pub latency: Vec<LatencyRow>,
    pub skipped: Vec<SkippedLink>,
    pub lockstep: Vec<LockstepRow>,
}

/// What a pinging child prints: its histograms' figures per case.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct ChildFigures {
    cases: Vec<(LatencyCase, Figures)>,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct Figures {
    p50_ns: u64,
    p99_ns: u64,
    max_ns: u64,
    mean_ns: f64,
    samples: u64,
}

impl Figures {
    fn of(h: &Histogram<u64>) -> Figures {
        Figures {
            p50_ns: h.value_at_quantile(0.50),
            p99_ns: h.value_at_quantile(0.99),
            max_ns: h.max(),
            mean_ns: h.mean(),
            samples: h.len(),
        }
    }
}

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, HIGHEST_NS, 3).expect("static bounds are valid")
}

/// The virtual-point message every ping carries, with `seq` in its header.
fn probe(seq: u64) -> VirtualPointMsg {
    let law = VpLaw::GoTo {
        from: vec2(-5.0, 3.0),
        centre: vec2(1.0, 2.0),
        radius_m: 400.0,
        turn: Turn::Cw,
    };
    VirtualPointMsg::encode(Header::new(COORDINATOR_ID, seq, 0), 0, &law)
}

/// The frame of [`probe`]: the bytes raw Zenoh carries (its sequence number patched in).
fn probe_frame() -> Vec<u8> {
    let header = FrameHeader {
        magic: FRAME_MAGIC,
        format: FORMAT_VERSION,
        sender_pid: std::process::id(),
        payload_len: 0,
        sender_created_ns: 0,
        seq: 0,
        sent_at_ns: 0,
        sender_delay_ns: 0,
    };
    let mut out = Vec::new();
    encode_frame(header, &probe(0), &mut out);
    out
}

fn frame_seq(bytes: &[u8]) -> Option<u64> {
    let seq = bytes.get(FRAME_SEQ_AT..FRAME_SEQ_AT + 8)?;
    Some(u64::from_le_bytes(seq.try_into().ok()?))
}

/// The order of the cases in round `round` (ABBA).
fn round_order(round: u64) -> Vec<LatencyCase> {
    let mut order = ZENOH_CASES.to_vec();
    if round % 2 == 1 {
        order.reverse();
    }
    order
}

/// One side of a case: sends a ping or pong, receives the other.
trait Side {
    fn send(&mut self, seq: u64) -> Result<()>;
    /// The next message's sequence number, waiting up to `timeout`.
    fn recv(&mut self, timeout: Duration) -> Result<Option<u64>>;
}

struct RawSide {
    publisher: Publisher<'static>,
    subscriber: Subscriber<RingChannelHandler<Sample>>,
    frame: Vec<u8>,
}

impl Side for RawSide {
    fn send(&mut self, seq: u64) -> Result<()> {
        self.frame[FRAME_SEQ_AT..FRAME_SEQ_AT + 8].copy_from_slice(&seq.to_le_bytes());
        self.publisher
            .put(self.frame.clone())
            .wait()
            .map_err(zenoh_failed("put"))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<u64>> {
        let sample = self
            .subscriber
            .recv_timeout(timeout)
            .map_err(zenoh_failed("receive"))?;
        Ok(sample.and_then(|s| frame_seq(&s.payload().to_bytes())))
    }
}

struct VpSide {
    sender: NetSender<VirtualPointMsg>,
    receiver: NetReceiver<VirtualPointMsg>,
}

impl Side for VpSide {
    fn send(&mut self, seq: u64) -> Result<()> {
        self.sender.send(&probe(seq))?;
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<u64>> {
        let stamped = self.receiver.recv_timeout(timeout)?;
        Ok(stamped.map(|s| s.value.header.seq))
    }
}

/// This process's side of `case` in `round`: it sends on `outgoing`, receives on `incoming`.
fn side(
    session: &NetSession,
    case: LatencyCase,
    round: u64,
    pinging: bool,
) -> Result<Box<dyn Side>> {
    let channel = |dir: &str| format!("bench/{}/{round}/{dir}", case.name());
    let (outgoing, incoming) = match pinging {
        true => (channel("ping"), channel("pong")),
        false => (channel("pong"), channel("ping")),
    };
    match case {
        LatencyCase::VpChannel => Ok(Box::new(VpSide {
            sender: session.sender(&outgoing)?,
            receiver: session.receiver(&incoming, 16)?,
        })),
        _ => {
            let scope = session.scope();
            let out_key = scope.service_name(&outgoing).map_err(NetError::from)?;
            let in_key = scope.service_name(&incoming).map_err(NetError::from)?;
            // The publisher settings of NetSender, so that only this project's layer differs.
            let publisher = session
                .zenoh()
                .declare_publisher(out_key)
                .congestion_control(CongestionControl::Drop)
                .express(true)
                .wait()
                .map_err(zenoh_failed("declare a publisher"))?;
            let subscriber = session
                .zenoh()
                .declare_subscriber(in_key)
                .with(RingChannel::new(16))
                .wait()
                .map_err(zenoh_failed("declare a subscriber"))?;
            Ok(Box::new(RawSide {
                publisher,
                subscriber,
                frame: probe_frame(),
            }))
        }
    }
}

/// Pings until the other end answers, then measures `iterations` round trips after `warmup`.
fn measure(
    side: &mut dyn Side,
    warmup: u64,
    iterations: u64,
    h: &mut Histogram<u64>,
) -> Result<()> {
    let started = Instant::now();
    let mut hello = 0u64;
    'handshake: loop {
        if started.elapsed() > HANDSHAKE_TIMEOUT {
            return Err(BenchNetError::Protocol(format!(
                "the echoing end never answered ({hello} pings over {} s)",
                HANDSHAKE_TIMEOUT.as_secs()
            )));
        }
        side.send(hello)?;
        hello += 1;
        while let Some(seq) = side.recv(Duration::from_millis(10))? {
            if seq < FIRST_MEASURED_SEQ {
                break 'handshake;
            }
        }
    }
    for i in 0..warmup + iterations {
        let seq = FIRST_MEASURED_SEQ + i;
        let start = Instant::now();
        side.send(seq)?;
        loop {
            match side.recv(REPLY_TIMEOUT)? {
                Some(got) if got == seq => break,
                // Late answers to handshake pings.
                Some(_) => continue,
                None => {
                    return Err(BenchNetError::Protocol(format!(
                        "no reply to ping {i} within {} s",
                        REPLY_TIMEOUT.as_secs()
                    )))
                }
            }
        }
        if i >= warmup {
            let one_way = (start.elapsed().as_nanos() as u64 / 2).clamp(1, HIGHEST_NS);
            h.saturating_record(one_way);
        }
    }
    side.send(STOP_SEQ)
}

/// Echoes every ping until the stop.
fn echo(side: &mut dyn Side) -> Result<()> {
    loop {
        let Some(seq) = side.recv(ECHO_PATIENCE)? else {
            return Err(BenchNetError::Protocol(format!(
                "echo: nothing received for {} s",
                ECHO_PATIENCE.as_secs()
            )));
        };
        if seq == STOP_SEQ {
            return Ok(());
        }
        side.send(seq)?;
    }
}

/// What one end of a latency link does: `ping` listens on the endpoint and measures, `echo`
/// connects to it and answers.
#[derive(Debug, Clone)]
pub struct ChildArgs {
    pub role: String,
    pub run_id: String,
    pub endpoint: String,
    pub iterations: u64,
    pub warmup: u64,
    pub rounds: u64,
}

impl ChildArgs {
    /// From the hidden command line's words.
    pub fn parse(words: &[String]) -> Result<ChildArgs> {
        let word = |i: usize| words.get(i).cloned().unwrap_or_default();
        let number = |i: usize, field: &'static str| {
            word(i)
                .parse::<u64>()
                .map_err(|_| BenchNetError::BadArgument {
                    field,
                    value: word(i),
                    allowed: "a whole number",
                })
        };
        let args = ChildArgs {
            role: word(0),
            run_id: word(1),
            endpoint: word(2),
            iterations: number(3, "--child ITERATIONS")?,
            warmup: number(4, "--child WARMUP")?,
            rounds: number(5, "--child ROUNDS")?,
        };
        if args.role != "ping" && args.role != "echo" {
            return Err(BenchNetError::BadArgument {
                field: "--child ROLE",
                value: args.role,
                allowed: "ping or echo",
            });
        }
        Ok(args)
    }

    fn words(&self) -> Vec<String> {
        vec![
            self.role.clone(),
            self.run_id.clone(),
            self.endpoint.clone(),
            self.iterations.to_string(),
            self.warmup.to_string(),
            self.rounds.to_string(),
        ]
    }
}

/// Runs this process as one end of a latency link; the pinging end prints its figures as JSON.
pub fn run_child(args: &ChildArgs) -> Result<()> {
    let pinging = args.role == "ping";
    let scope = RunScope::new(&args.run_id).map_err(NetError::from)?;
    let endpoints = match pinging {
        true => NetEndpoints {
            listen: vec![args.endpoint.clone()],
            ..NetEndpoints::default()
        },
        false => NetEndpoints {
            connect: vec![args.endpoint.clone()],
            ..NetEndpoints::default()
        },
    };
    let session = NetSession::open(&scope, &args.role, &endpoints)?;
    let mut histograms: Vec<Histogram<u64>> = ZENOH_CASES.iter().map(|_| histogram()).collect();
    for round in 0..args.rounds {
        for case in round_order(round) {
            let mut side = side(&session, case, round, pinging)?;
            if pinging {
                let index = ZENOH_CASES.iter().position(|c| *c == case).unwrap_or(0);
                measure(
                    side.as_mut(),
                    args.warmup,
                    args.iterations,
                    &mut histograms[index],
                )?;
            } else {
                echo(side.as_mut())?;
            }
        }
    }
    if pinging {
        let figures = ChildFigures {
            cases: ZENOH_CASES
                .iter()
                .zip(&histograms)
                .map(|(c, h)| (*c, Figures::of(h)))
                .collect(),
        };
        println!(
            "{}",
            serde_json::to_string(&figures).expect("figures serialise")
        );
        // Let the last stop reach the echoing end before the session closes.
        std::thread::sleep(Duration::from_millis(200));
    }
    Ok(())
}

/// A child that is killed if the parent bails out early.
struct ChildGuard(std::process::Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// Waits for `child` up to `deadline`; its stdout if it succeeded.
fn finish(mut child: ChildGuard, what: &str, deadline: Instant) -> Result<String> {
    use std::io::Read;
    loop {
        if let Some(status) = child
            .0
            .try_wait()
            .map_err(|e| BenchNetError::Protocol(format!("cannot watch the {what} process: {e}")))?
        {
            let mut out = String::new();
            if let Some(stdout) = child.0.stdout.as_mut() {
                let _ = stdout.read_to_string(&mut out);
            }
            let mut err = String::new();
            if let Some(stderr) = child.0.stderr.as_mut() {
                let _ = stderr.read_to_string(&mut err);
            }
            return match status.success() {
                true => Ok(out),
                false => Err(BenchNetError::Protocol(format!(
                    "the {what} process ended with {status}: {}",
                    err.trim()
                ))),
            };
        }
        if Instant::now() > deadline {
            return Err(BenchNetError::Protocol(format!(
                "the {what} process did not finish within {} s",
                CHILD_DEADLINE.as_secs()
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Runs the two ends of a latency link, each through `command(exe, pinging)` (a host's `ip
/// netns exec`, or plain), and returns the pinging end's rows.
fn run_link(
    link: &'static str,
    endpoint: &str,
    options: &BenchNetOptions,
    command: &dyn Fn(&Path, bool) -> Command,
) -> Result<Vec<LatencyRow>> {
    let exe = std::env::current_exe().map_err(|source| BenchNetError::Io {
        path: PathBuf::from("(current executable)"),
        source,
    })?;
    let run_id = RunScope::fresh().run_id().to_owned();
    let args = |role: &str| ChildArgs {
        role: role.to_owned(),
        run_id: run_id.clone(),
        endpoint: endpoint.to_owned(),
        iterations: options.iterations,
        warmup: options.warmup,
        rounds: options.rounds,
    };
    let spawn = |role: &str| -> Result<ChildGuard> {
        let mut c = command(&exe, role == "ping");
        c.args(CHILD_ARGS)
            .args(args(role).words())
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        c.spawn()
            .map(ChildGuard)
            .map_err(|source| BenchNetError::Io {
                path: exe.clone(),
                source,
            })
    };
    let deadline = Instant::now() + CHILD_DEADLINE;
    let ping = spawn("ping")?;
    let echo = spawn("echo")?;
    let figures = finish(ping, "pinging", deadline)?;
    finish(echo, "echoing", deadline)?;
    let figures: ChildFigures = serde_json::from_str(figures.trim()).map_err(|e| {
        BenchNetError::Protocol(format!(
            "the pinging process printed no figures ({e}): {figures}"
        ))
    })?;
    let bytes = probe_frame().len();
    Ok(figures
        .cases
        .into_iter()
        .map(|(case, f)| LatencyRow {
            link: link.to_owned(),
            case,
            bytes,
            p50_ns: f.p50_ns,
            p99_ns: f.p99_ns,
            max_ns: f.max_ns,
            mean_ns: f.mean_ns,
            samples: f.samples,
        })
        .collect())
}

/// A free TCP port on 127.0.0.1 (the listening end takes it a moment later).
fn free_loopback_port() -> Result<u16> {
    let listener =
        std::net::TcpListener::bind("127.0.0.1:0").map_err(|source| BenchNetError::Io {
            path: PathBuf::from("127.0.0.1:0"),
            source,
        })?;
    let port = listener
        .local_addr()
        .map_err(|source| BenchNetError::Io {
            path: PathBuf::from("127.0.0.1:0"),
            source,
        })?
        .port();
    Ok(port)
}

/// The latency link between two network namespaces, or why it cannot be made.
fn netns_link(options: &BenchNetOptions) -> Result<std::result::Result<Vec<LatencyRow>, String>> {
    let testbed = match Testbed::new(&TestbedSpec::uniform(2, LinkConditions::default())) {
        Ok(testbed) => testbed,
        Err(e) => {
            if std::env::var(REQUIRE_TESTBED_ENV).as_deref() == Ok("1") {
                return Err(e.into());
            }
            return Ok(Err(e.to_string()));
        }
    };
    let (near, far) = (testbed.host(0).clone(), testbed.host(1).clone());
    let endpoint = near.endpoint("tcp", 7447);
    // The pinging end listens on the near host, the echoing one connects from the far one.
    let rows = run_link("netns", &endpoint, options, &|exe, pinging| match pinging {
        true => near.command(exe),
        false => far.command(exe),
    });
    testbed.remove()?;
    rows.map(Ok)
}

/// The paper scenario at 10 Hz control (`ticks` ticks, or the whole mission) with `strategy`.
fn lockstep_config(strategy: &str, ticks: Option<u64>) -> Result<Config> {
    let mut overrides = vec![
        "control.dt_s=0.1".to_owned(),
        format!("strategy.kind={strategy}"),
        format!("scenario.name=bench-net-{strategy}"),
        "output.messages_max_rows=0".to_owned(),
    ];
    if let Some(ticks) = ticks {
        overrides.push(format!("scenario.duration_s={}", ticks as f64 * 0.1));
    }
    Ok(config::parse_with_overrides("bench net", config::PAPER_HEXAGON_TOML, &overrides)?.config)
}

/// One lockstep run of `strategy` on a ground host and six air hosts over loopback.
fn lockstep_row(strategy: &str, ticks: Option<u64>, work: &Path) -> Result<LockstepRow> {
    let config = lockstep_config(strategy, ticks)?;
    let dir = work.join(strategy);
    let run = run_net(&config, &dir, &NetLaunchOptions::default(), &Loopback)?;
    let s = &run.summary;
    let ground = std::fs::read_to_string(
        crate::fleet::net::launcher::host_dir(&dir, "ground").join(crate::fleet::net::NODE_JSON),
    )
    .ok()
    .and_then(|t| serde_json::from_str::<crate::fleet::net::NodeReport>(&t).ok());
    let coordination = s.messages.get("coordination");
    let (coordination_messages, coordination_wire_bytes) =
        coordination.map_or((0, 0), |c| (c.count, c.wire_bytes));
    Ok(LockstepRow {
        strategy: strategy.to_owned(),
        hosts: run.deployment.hosts.len(),
        ticks: s.ticks,
        dt_s: config.control.dt_s,
        wall_time_s: s.wall_time_s,
        ticks_per_s: s.ticks as f64 / s.wall_time_s.max(1e-9),
        real_time_factor: s.real_time_factor,
        syncs: ground.map_or(0, |g| g.syncs),
        coordination_messages,
        coordination_wire_bytes,
        launch_wall_time_s: run.launch_wall_time_s,
    })
}

/// Measures everything and writes the JSON to `options.json`.
pub fn run(options: &BenchNetOptions) -> Result<BenchNetReport> {
    for (field, value) in [
        ("--iterations", options.iterations),
        ("--rounds", options.rounds),
    ] {
        if value == 0 {
            return Err(BenchNetError::BadArgument {
                field,
                value: value.to_string(),
                allowed: "at least 1",
            });
        }
    }
    let mut report = BenchNetReport {
        iterations: options.iterations,
        warmup: options.warmup,
        rounds: options.rounds,
        cores: std::thread::available_parallelism().map_or(0, |n| n.get()),
        load_before: std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .trim()
            .to_owned(),
        latency: Vec::new(),
        skipped: Vec::new(),
        lockstep: Vec::new(),
    };
    match netns_link(options)? {
        Ok(rows) => report.latency.extend(rows),
        Err(reason) => report.skipped.push(SkippedLink {
            link: "netns".to_owned(),
            reason,
        }),
    }
    let endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port()?);
    report
        .latency
        .extend(run_link("loopback", &endpoint, options, &|exe, _| {
            Command::new(exe)
        })?);
    for (case, ipc) in [
        (
            LatencyCase::Iceoryx2Raw,
            crate::bench::ipc::Case::RawVirtualPointSize,
        ),
        (
            LatencyCase::Iceoryx2Vp,
            crate::bench::ipc::Case::VirtualPointChannel,
        ),
    ] {
        let r = crate::bench::ipc::latency(
            ipc,
            WaitMode::Event,
            options.warmup,
            options.iterations * options.rounds,
        )?;
        report.latency.push(LatencyRow {
            link: "shm".to_owned(),
            case,
            bytes: ipc.payload_bytes(),
            p50_ns: r.p50_ns,
            p99_ns: r.p99_ns,
            max_ns: r.max_ns,
            mean_ns: r.mean_ns,
            samples: r.samples,
        });
    }
    let work = std::env::temp_dir().join(format!("uavbs-bench-net-{}", std::process::id()));
    let rows = ["loose_coupling", "tight_virtual_structure"]
        .into_iter()
        .map(|strategy| lockstep_row(strategy, options.ticks, &work))
        .collect::<Result<Vec<_>>>();
    let _ = std::fs::remove_dir_all(&work);
    report.lockstep = rows?;
    write_json(&options.json, &report)?;
    Ok(report)
}

fn write_json(path: &Path, report: &BenchNetReport) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|source| BenchNetError::Io {
            path: parent.to_path_buf(),
            source,
        })?;
    }
    let json = serde_json::to_string_pretty(report).expect("the report serialises");
    std::fs::write(path, json).map_err(|source| BenchNetError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// The tables of `report`: latency with each case's ratio to the raw case of its link and
/// transport, the target line, skipped links, and the lockstep runs.
pub fn table(report: &BenchNetReport) -> String {
    let mut out = format!(
        "{:<9} {:<13} {:>5} {:>9} {:>9} {:>10} {:>9} {:>8} {:>7}\n",
        "link", "case", "bytes", "p50_ns", "p99_ns", "max_ns", "mean_ns", "samples", "p50/raw"
    );
    let base = |row: &LatencyRow| {
        report
            .latency
            .iter()
            .find(|b| b.link == row.link && b.case == row.case.baseline())
            .map_or(row.p50_ns, |b| b.p50_ns)
    };
    for row in &report.latency {
        out += &format!(
            "{:<9} {:<13} {:>5} {:>9} {:>9} {:>10} {:>9.0} {:>8} {:>7.2}\n",
            row.link,
            row.case.name(),
            row.bytes,
            row.p50_ns,
            row.p99_ns,
            row.max_ns,
            row.mean_ns,
            row.samples,
            row.p50_ns as f64 / base(row).max(1) as f64
        );
    }
    for row in report
        .latency
        .iter()
        .filter(|r| r.case == LatencyCase::VpChannel)
    {
        let ratio = row.p50_ns as f64 / base(row).max(1) as f64;
        out += &format!(
            "target {}: vp-channel/zenoh-raw p50 = {ratio:.2} (target ≤ {TARGET_RATIO}: {})\n",
            row.link,
            if ratio <= TARGET_RATIO {
                "met"
            } else {
                "NOT met"
            }
        );
    }
    for skipped in &report.skipped {
        out += &format!(
            "{}: skipped: {} ({REQUIRE_TESTBED_ENV}=1 makes it an error)\n",
            skipped.link, skipped.reason
        );
    }
    out += &format!(
        "\n{:<24} {:>5} {:>7} {:>6} {:>9} {:>10} {:>12} {:>7} {:>12} {:>10}\n",
        "lockstep strategy",
        "hosts",
        "ticks",
        "dt_s",
        "wall_s",
        "ticks/s",
        "× real time",
        "syncs",
        "coord msgs",
        "wire B"
    );
    for row in &report.lockstep {
        out += &format!(
            "{:<24} {:>5} {:>7} {:>6} {:>9.3} {:>10.0} {:>12.0} {:>7} {:>12} {:>10}\n",
            row.strategy,
            row.hosts,
            row.ticks,
            row.dt_s,
            row.wall_time_s,
            row.ticks_per_s,
            row.real_time_factor,
            row.syncs,
            row.coordination_messages,
            row.coordination_wire_bytes
        );
    }
    if let Some(loose) = report
        .lockstep
        .iter()
        .find(|r| r.strategy == "loose_coupling")
    {
        out += &format!(
            "mark: loose coupling {:.0}× real time (mark ≥ {LOOSE_COUPLING_MARK}×: {})\n",
            loose.real_time_factor,
            if loose.real_time_factor >= LOOSE_COUPLING_MARK {
                "met"
            } else {
                "NOT met"
            }
        );
    }
    out
}
