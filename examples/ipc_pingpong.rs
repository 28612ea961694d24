//! 64-byte ping-pong between two processes: raw iceoryx2 against `uavbs::engine::ipc`, each
//! with event-driven waiting and with busy polling, all measured in one run.
//!
//! ```text
//! cargo run --release --example ipc_pingpong [-- --iterations 50000 --warmup 2000 --rounds 2]
//! ```
//!
//! The parent starts itself as the child (`--child IMPL MODE ID`) once per case. One-way latency
//! is half the round trip measured in the parent. Cases run in ABBA order over the rounds
//! (raw, ours, ours, raw, ...) so that drifting machine load hits both implementations alike.

use std::error::Error;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use uavbs::engine::ipc::{Capacity, Endpoint, Receiver, RunScope, Sender, WaitMode, WaitOutcome};

type AnyResult<T> = Result<T, Box<dyn Error>>;

/// Exactly 64 bytes of payload.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
struct Ping64 {
    seq: u64,
    stop: u64,
    pad: [u64; 6],
}

/// Sequence numbers of measured pings start here; handshake pings count up from 0.
const FIRST_MEASURED_SEQ: u64 = 1 << 40;
/// Longest a single reply may take before the run is declared broken.
const REPLY_TIMEOUT: Duration = Duration::from_secs(30);
const CAPS: Capacity = Capacity {
    publishers: 1,
    subscribers: 1,
    nodes: 2,
    buffer: 16,
    history: 0,
};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Impl {
    Raw,
    Ours,
}

impl Impl {
    fn name(self) -> &'static str {
        match self {
            Impl::Raw => "raw",
            Impl::Ours => "ours",
        }
    }
}

fn mode_name(mode: WaitMode) -> &'static str {
    match mode {
        WaitMode::Event => "event",
        WaitMode::Spin => "spin",
    }
}

/// One side of the ping-pong, whichever implementation carries it.
trait Side {
    fn send(&mut self, ping: &Ping64) -> AnyResult<()>;
    /// Blocks (by the side's waiting mode) until a message arrives; `None` on timeout.
    fn recv(&mut self, timeout: Duration) -> AnyResult<Option<Ping64>>;
}

/// Raw iceoryx2 ports; the listener stays attached to the WaitSet for the whole run, the way a
/// hand-written single-purpose loop would do it.
struct RawSide<'a, 'g> {
    publisher: &'a Publisher<ipc::Service, Ping64, ()>,
    subscriber: &'a Subscriber<ipc::Service, Ping64, ()>,
    /// Event mode only.
    event: Option<RawEvent<'a, 'g>>,
}

struct RawEvent<'a, 'g> {
    notifier: &'a Notifier<ipc::Service>,
    listener: &'a Listener<ipc::Service>,
    waitset: &'a WaitSet<ipc::Service>,
    guard: &'g WaitSetGuard<'a, 'a, ipc::Service>,
}

/// Builds the raw ports and lends them to `f`.
fn with_raw_side(
    id: &str,
    mode: WaitMode,
    outgoing: &str,
    incoming: &str,
    f: &mut dyn FnMut(&mut dyn Side) -> AnyResult<()>,
) -> AnyResult<()> {
    let node = NodeBuilder::new().create::<ipc::Service>()?;
    let out_name = ServiceName::new(&format!("uavbs-raw/{id}/{outgoing}"))?;
    let in_name = ServiceName::new(&format!("uavbs-raw/{id}/{incoming}"))?;
    let pubsub = |name: &ServiceName| {
        node.service_builder(name)
            .publish_subscribe::<Ping64>()
            .max_publishers(1)
            .max_subscribers(1)
            .subscriber_max_buffer_size(CAPS.buffer)
            .open_or_create()
    };
    let publisher = pubsub(&out_name)?.publisher_builder().create()?;
    let subscriber = pubsub(&in_name)?
        .subscriber_builder()
        .buffer_size(CAPS.buffer)
        .create()?;
    match mode {
        WaitMode::Spin => f(&mut RawSide {
            publisher: &publisher,
            subscriber: &subscriber,
            event: None,
        }),
        WaitMode::Event => {
            // The same event-id range as `uavbs::engine::ipc` (iceoryx2's default of 255 makes
            // every listener drain walk 256 counters), so that the comparison isolates the layer.
            let event = |name: &ServiceName| {
                node.service_builder(name)
                    .event()
                    .event_id_max_value(7)
                    .open_or_create()
            };
            let notifier = event(&out_name)?.notifier_builder().create()?;
            let listener = event(&in_name)?.listener_builder().create()?;
            let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
            let guard = waitset.attach_notification(&listener)?;
            let event = RawEvent {
                notifier: &notifier,
                listener: &listener,
                waitset: &waitset,
                guard: &guard,
            };
            f(&mut RawSide {
                publisher: &publisher,
                subscriber: &subscriber,
                event: Some(event),
            })
        }
    }
}

impl Side for RawSide<'_, '_> {
    fn send(&mut self, ping: &Ping64) -> AnyResult<()> {
        self.publisher.loan_uninit()?.write_payload(*ping).send()?;
        if let Some(event) = &self.event {
            event.notifier.notify()?;
        }
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> AnyResult<Option<Ping64>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(sample) = self.subscriber.receive()? {
                return Ok(Some(*sample));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            match &self.event {
                None => std::hint::spin_loop(),
                Some(event) => {
                    let run = event.waitset.wait_and_process_once_with_timeout(
                        |attachment| {
                            if attachment.has_event_from(event.guard) {
                                let _ = event.listener.try_wait(|_| {});
                            }
                            CallbackProgression::Continue
                        },
                        deadline - now,
                    )?;
                    if matches!(
                        run,
                        WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
                    ) {
                        return Err("terminated by a signal".into());
                    }
                }
            }
        }
    }
}

struct OurSide {
    endpoint: Endpoint,
    tx: Sender<Ping64>,
    rx: Receiver<Ping64>,
}

impl OurSide {
    fn new(
        id: &str,
        mode: WaitMode,
        role: &str,
        outgoing: &str,
        incoming: &str,
    ) -> AnyResult<Self> {
        let scope = RunScope::new(id)?;
        let endpoint = Endpoint::with_wait_mode(&scope, role, mode)?;
        let rx = endpoint.subscriber::<Ping64>(incoming, CAPS)?;
        let tx = endpoint.publisher::<Ping64>(outgoing, CAPS)?;
        Ok(Self { endpoint, tx, rx })
    }
}

impl Side for OurSide {
    fn send(&mut self, ping: &Ping64) -> AnyResult<()> {
        self.tx.send(ping)?;
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> AnyResult<Option<Ping64>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(value) = self.rx.try_recv()? {
                return Ok(Some(value));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            match self.endpoint.wait_any(&[&self.rx], left)? {
                WaitOutcome::Ready(_) => {}
                WaitOutcome::Timeout => return Ok(None),
                WaitOutcome::Terminated => return Err("terminated by a signal".into()),
            }
        }
    }
}

/// Builds this process's side of a case and lends it to `f`.
fn with_side(
    implementation: Impl,
    mode: WaitMode,
    id: &str,
    parent: bool,
    f: &mut dyn FnMut(&mut dyn Side) -> AnyResult<()>,
) -> AnyResult<()> {
    let (role, outgoing, incoming) = if parent {
        ("parent", "ping", "pong")
    } else {
        ("child", "pong", "ping")
    };
    match implementation {
        Impl::Raw => with_raw_side(id, mode, outgoing, incoming, f),
        Impl::Ours => f(&mut OurSide::new(id, mode, role, outgoing, incoming)?),
    }
}

/// The child echoes every ping until it gets one with `stop` set.
fn run_child(implementation: Impl, mode: WaitMode, id: &str) -> AnyResult<()> {
    with_side(implementation, mode, id, false, &mut |side| loop {
        let Some(ping) = side.recv(Duration::from_secs(120))? else {
            return Err("child: no ping for 120 s".into());
        };
        if ping.stop != 0 {
            return Ok(());
        }
        side.send(&ping)?;
    })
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

/// Runs one case and records one-way latencies (RTT/2, ns) of the measured pings.
fn run_case(
    implementation: Impl,
    mode: WaitMode,
    warmup: u64,
    iterations: u64,
    histogram: &mut Histogram<u64>,
) -> AnyResult<()> {
    let scope = RunScope::fresh();
    let id = scope.run_id().to_owned();
    let result = with_side(implementation, mode, &id, true, &mut |side| {
        let child = Command::new(std::env::current_exe()?)
            .args(["--child", implementation.name(), mode_name(mode), &id])
            .stdin(Stdio::null())
            .spawn()?;
        let mut child = ChildGuard(child);
        measure(side, warmup, iterations, histogram)?;
        side.send(&Ping64 {
            stop: 1,
            ..Ping64::default()
        })?;
        let deadline = Instant::now() + Duration::from_secs(30);
        while child.0.try_wait()?.is_none() {
            if Instant::now() > deadline {
                return Err("child did not stop".into());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(())
    });
    let _ = scope.remove_leftovers();
    result
}

fn measure(
    side: &mut dyn Side,
    warmup: u64,
    iterations: u64,
    histogram: &mut Histogram<u64>,
) -> AnyResult<()> {
    // Handshake: ping until the child's subscriber is connected and answers.
    let mut hello = 0u64;
    'handshake: loop {
        if hello > 3000 {
            return Err("child never answered".into());
        }
        side.send(&Ping64 {
            seq: hello,
            ..Ping64::default()
        })?;
        hello += 1;
        while let Some(pong) = side.recv(Duration::from_millis(10))? {
            if pong.seq < FIRST_MEASURED_SEQ {
                break 'handshake;
            }
        }
    }
    for i in 0..warmup + iterations {
        let seq = FIRST_MEASURED_SEQ + i;
        let start = Instant::now();
        side.send(&Ping64 {
            seq,
            ..Ping64::default()
        })?;
        loop {
            match side.recv(REPLY_TIMEOUT)? {
                // Late answers to handshake pings are skipped.
                Some(pong) if pong.seq == seq => break,
                Some(_) => continue,
                None => return Err(format!("no reply to ping {seq}").into()),
            }
        }
        let rtt = start.elapsed();
        if i >= warmup {
            histogram.record((rtt.as_nanos() as u64 / 2).max(1))?;
        }
    }
    Ok(())
}

fn arg_value(args: &[String], name: &str, default: u64) -> AnyResult<u64> {
    match args.iter().position(|a| a == name) {
        None => Ok(default),
        Some(i) => Ok(args
            .get(i + 1)
            .ok_or(format!("{name} needs a value"))?
            .parse()?),
    }
}

fn parse_impl(text: &str) -> AnyResult<Impl> {
    match text {
        "raw" => Ok(Impl::Raw),
        "ours" => Ok(Impl::Ours),
        other => Err(format!("unknown implementation {other:?} (raw|ours)").into()),
    }
}

fn parse_mode(text: &str) -> AnyResult<WaitMode> {
    match text {
        "event" => Ok(WaitMode::Event),
        "spin" => Ok(WaitMode::Spin),
        other => Err(format!("unknown waiting mode {other:?} (event|spin)").into()),
    }
}

fn main() -> AnyResult<()> {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--child") {
        let get = |k: usize| args.get(i + k).map(String::as_str).unwrap_or("");
        return run_child(parse_impl(get(1))?, parse_mode(get(2))?, get(3));
    }
    let iterations = arg_value(&args, "--iterations", 50_000)?;
    let warmup = arg_value(&args, "--warmup", 2_000)?;
    let rounds = arg_value(&args, "--rounds", 2)?;

    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(0);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("64 B ping-pong, one-way = RTT/2; {iterations} pings per case after {warmup} warm-up, {rounds} rounds (ABBA)");
    println!("cores: {cores}, load average before: {}", load.trim());

    let mut results = Vec::new();
    for mode in [WaitMode::Event, WaitMode::Spin] {
        let mut raw = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)?;
        let mut ours = raw.clone();
        for round in 0..rounds {
            let order = if round % 2 == 0 {
                [Impl::Raw, Impl::Ours]
            } else {
                [Impl::Ours, Impl::Raw]
            };
            for implementation in order {
                let histogram = if implementation == Impl::Raw {
                    &mut raw
                } else {
                    &mut ours
                };
                run_case(implementation, mode, warmup, iterations, histogram)?;
            }
        }
        results.push((mode, raw, ours));
    }

    println!();
    println!(
        "{:<6} {:<9} {:>10} {:>10} {:>10} {:>10} {:>9}",
        "mode", "impl", "p50 ns", "p99 ns", "max ns", "mean ns", "samples"
    );
    for (mode, raw, ours) in &results {
        for (name, h) in [("raw", raw), ("ours", ours)] {
            println!(
                "{:<6} {:<9} {:>10} {:>10} {:>10} {:>10.0} {:>9}",
                mode_name(*mode),
                name,
                h.value_at_quantile(0.50),
                h.value_at_quantile(0.99),
                h.max(),
                h.mean(),
                h.len()
            );
        }
        let ratio = |q: f64| ours.value_at_quantile(q) as f64 / raw.value_at_quantile(q) as f64;
        println!(
            "{:<6} {:<9} {:>10.2} {:>10.2} {:>10.2} {:>10.2}",
            mode_name(*mode),
            "ours/raw",
            ratio(0.50),
            ratio(0.99),
            ours.max() as f64 / raw.max() as f64,
            ours.mean() / raw.mean()
        );
    }
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average after: {}", load.trim());
    Ok(())
}
