//! Test hosts in network namespaces, really made: reachability across the bridge and nothing
//! in the root namespace, the tbf rate cap, nftables loss within the binomial spread, a
//! partition and its restore, cleanup after SIGTERM and after SIGKILL, two testbeds side by
//! side. Traffic runs in children of this very binary (re-invoked with `UAVBS_TESTBED_CHILD`)
//! started inside the hosts through `TestHost::command`.
//!
//! Where namespaces cannot be made (not root) each test prints SKIP and passes, unless
//! `UAVBS_REQUIRE_TESTBED` is set (CI sets it): then it fails.
mod common;

use common::process::{sigkill, signal, Guard};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use uavbs::core::testbed::{path_loss, ConditionKind, LinkConditions, LinkSpecs, Mechanism};
use uavbs::fleet::testbed::{
    sweep_leftovers, testbed_namespaces, Partition, TestHost, Testbed, TestbedSpec,
};

const CHILD_ENV: &str = "UAVBS_TESTBED_CHILD";
/// Every line a child reports holds this (libtest writes its own lines too).
const REPORT: &str = "CHILD ";

/// Makes a testbed, or `None` (with a SKIP line) where namespaces are unavailable.
fn testbed(spec: &TestbedSpec) -> Option<Testbed> {
    common::testbeds::testbed_or_skip(spec)
}

fn conditions(text: &str) -> LinkConditions {
    LinkConditions::parse(text).unwrap()
}

/// A child of this binary and the report lines it prints.
struct Child {
    guard: Guard,
    lines: mpsc::Receiver<String>,
}

impl Child {
    /// This binary in `role` (`tcp-sink 7000`, ...), inside `host`, or in the root namespace.
    fn start(host: Option<&TestHost>, role: &str) -> Child {
        let exe = std::env::current_exe().unwrap();
        let mut command = match host {
            Some(h) => h.command(&exe),
            None => Command::new(&exe),
        };
        command
            .args(["--exact", "child_entry", "--nocapture", "--test-threads=1"])
            .env(CHILD_ENV, role)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        let mut guard = Guard::spawn(&mut command);
        let stdout = guard.take_stdout();
        let (send, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                // libtest may have begun the line with `test child_entry ... `.
                if let Some(at) = line.find(REPORT) {
                    if send.send(line[at + REPORT.len()..].to_string()).is_err() {
                        return;
                    }
                }
            }
        });
        Child { guard, lines }
    }

    /// The next report line, which must start with `word`, within `timeout`.
    fn expect(&self, word: &str, timeout: Duration) -> Vec<String> {
        let line = self
            .lines
            .recv_timeout(timeout)
            .unwrap_or_else(|e| panic!("no `{word}` line from the child within {timeout:?}: {e}"));
        let fields: Vec<String> = line.split_whitespace().map(String::from).collect();
        assert_eq!(fields[0], word, "child said {line:?}");
        fields
    }
}

fn number<T: std::str::FromStr>(text: &str) -> T
where
    T::Err: std::fmt::Debug,
{
    text.parse().unwrap()
}

/// `count` datagrams from `from` to `to`'s address; how many arrived.
fn udp_received(from: &TestHost, to: &TestHost, port: u16, count: u32) -> u32 {
    let sink = Child::start(Some(to), &format!("udp-sink {port}"));
    sink.expect("listening", Duration::from_secs(20));
    let source = Child::start(
        Some(from),
        &format!("udp-source {}:{port} {count}", to.address),
    );
    source.expect("sent", Duration::from_secs(60));
    let received = sink.expect("received", Duration::from_secs(60));
    number(&received[1])
}

/// Whether a TCP connection from `from` to `to`'s sink on `port` carries `bytes`.
fn tcp_transfer(from: &TestHost, to: &TestHost, port: u16, bytes: u64) -> (u64, f64) {
    let sink = Child::start(Some(to), &format!("tcp-sink {port}"));
    sink.expect("listening", Duration::from_secs(20));
    let source = Child::start(
        Some(from),
        &format!("tcp-source {}:{port} {bytes}", to.address),
    );
    source.expect("sent", Duration::from_secs(90));
    let received = sink.expect("received", Duration::from_secs(90));
    (number(&received[1]), number(&received[2]))
}

/// `ip ARGS` in the root namespace, its stdout.
fn ip_root(args: &[&str]) -> String {
    let out = Command::new("ip").args(args).output().unwrap();
    assert!(out.status.success(), "ip {args:?}");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `ip -n NAMESPACE ARGS`, its stdout.
fn ip_in(namespace: &str, args: &[&str]) -> String {
    let mut all = vec!["-n", namespace];
    all.extend_from_slice(args);
    ip_root(&all)
}

/// Interface names of the root namespace.
fn root_links() -> Vec<String> {
    let mut names: Vec<String> = ip_root(&["-o", "link", "show"])
        .lines()
        .filter_map(|l| l.split(':').nth(1))
        .map(|n| n.trim().to_string())
        .collect();
    names.sort();
    names
}

fn nft_root_tables() -> String {
    match Command::new("nft").args(["list", "tables"]).output() {
        Ok(out) => String::from_utf8_lossy(&out.stdout).into_owned(),
        Err(_) => String::new(),
    }
}

fn process_running(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|stat| {
        stat.rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state != "Z" && state != "X")
    })
}

#[test]
fn three_hosts_talk_across_the_bridge_and_the_root_namespace_has_none_of_it() {
    let links_before = root_links();
    let Some(testbed) = testbed(&TestbedSpec::uniform(3, LinkConditions::default())) else {
        return;
    };
    let tag = testbed.tag();
    assert_eq!(testbed.hosts().len(), 3);
    for (i, host) in testbed.hosts().iter().enumerate() {
        assert_eq!(
            host.namespace,
            format!("uavbs-{}-{}-h{i}", std::process::id(), tag.subnet)
        );
        assert_eq!(host.address.octets(), [10, 231, tag.subnet, i as u8 + 1]);
        let links = ip_in(&host.namespace, &["-o", "link", "show"]);
        assert_eq!(links.lines().count(), 2, "lo and eth0 only: {links}");
        assert!(links.contains("lo:") && links.contains("eth0@"), "{links}");
        let addresses = ip_in(
            &host.namespace,
            &["-o", "-4", "addr", "show", "dev", "eth0"],
        );
        assert!(
            addresses.contains(&format!("{}/24", host.address)),
            "{addresses}"
        );
    }
    // Host 1 → host 2 over TCP, 100 kB in full.
    let (received, _) = tcp_transfer(testbed.host(1), testbed.host(2), 7447, 100_000);
    assert_eq!(received, 100_000);
    // The root namespace has neither the addresses nor any new interface.
    let root_addresses = ip_root(&["-o", "-4", "addr", "show"]);
    assert!(
        !root_addresses.contains(&format!("10.231.{}.", tag.subnet)),
        "{root_addresses}"
    );
    assert_eq!(root_links(), links_before);
    assert!(!nft_root_tables().contains(&tag.nft_table()));
    let namespaces: Vec<String> = testbed
        .hosts()
        .iter()
        .map(|h| h.namespace.clone())
        .collect();
    let teardown = testbed.remove().unwrap();
    eprintln!("3 hosts: teardown {teardown:?}");
    let left = testbed_namespaces().unwrap();
    for namespace in namespaces {
        assert!(!left.contains(&namespace), "{namespace} is left");
    }
}

#[test]
fn tbf_caps_a_one_megabit_link() {
    let Some(testbed) = testbed(&TestbedSpec::uniform(2, conditions("rate=1mbit"))) else {
        return;
    };
    let report = testbed.report();
    assert!(report.hosts.iter().all(|h| h.applied.len() == 1
        && h.applied[0].condition == ConditionKind::Rate
        && h.applied[0].mechanism == Mechanism::Tbf));
    // 1 MB at 1 Mbit/s: ≈ 8.4 s, long enough that the bucket's 3 kB burst is < 0.5 % of it.
    let bytes = 1_000_000;
    let (received, seconds) = tcp_transfer(testbed.host(0), testbed.host(1), 7000, bytes);
    assert_eq!(received, bytes);
    let bit_s = received as f64 * 8.0 / seconds;
    eprintln!(
        "rate=1mbit: {received} B in {seconds:.2} s = {:.0} kbit/s",
        bit_s / 1e3
    );
    assert!(
        bit_s <= 1.1e6,
        "{bit_s} bit/s exceeds the 1 Mbit/s cap by more than 10 %"
    );
    assert!(
        bit_s >= 0.5e6,
        "{bit_s} bit/s: the link carries far less than its cap"
    );
}

#[test]
fn nftables_drops_the_configured_fraction_each_way() {
    let names = ["lossy-a", "clean", "lossy-b"];
    let links = LinkSpecs::parse(&["lossy-a:loss=20%", "lossy-b:loss=20%"]).unwrap();
    let Some(testbed) = testbed(&TestbedSpec::named(&names, &links).unwrap()) else {
        return;
    };
    let netem = testbed.report().netem_available;
    let loss_mechanism = testbed.report().hosts[0].applied[0].mechanism;
    assert_eq!(
        loss_mechanism,
        if netem {
            Mechanism::Netem
        } else {
            Mechanism::Nftables
        }
    );
    assert!(testbed.report().hosts[1].applied.is_empty());
    let count = 2000u32;
    // The lossy host's uplink, its downlink, and a path through two lossy links.
    for (from, to, port) in [(0, 1, 7100), (1, 0, 7101), (0, 2, 7102)] {
        let (a, b) = (testbed.host(from), testbed.host(to));
        let p = 1.0 - path_loss(&a.link, &b.link);
        let expected = count as f64 * p;
        let sigma = (count as f64 * p * (1.0 - p)).sqrt();
        let received = udp_received(a, b, port, count);
        eprintln!(
            "{} → {}: {received} of {count} received, expected {expected:.0} ± {sigma:.1}",
            a.name, b.name
        );
        assert!(
            (received as f64 - expected).abs() <= 4.0 * sigma,
            "{} → {}: {received} of {count}, expected {expected:.0} ± 4 × {sigma:.1}",
            a.name,
            b.name
        );
    }
}

#[test]
fn a_partition_stops_traffic_and_its_restore_lets_it_flow() {
    let Some(testbed) = testbed(&TestbedSpec::uniform(2, LinkConditions::default())) else {
        return;
    };
    let (a, b) = (testbed.host(0), testbed.host(1));
    let count = 200;
    assert_eq!(udp_received(a, b, 7200, count), count);
    for (kind, port) in [(Partition::Drop, 7201), (Partition::LinkDown, 7203)] {
        testbed.partition(1, kind).unwrap();
        assert_eq!(testbed.partitioned(1), Some(kind));
        assert!(testbed.partition(1, kind).is_err(), "partitioned twice");
        assert_eq!(
            udp_received(a, b, port, count),
            0,
            "{kind:?}: traffic got through"
        );
        assert_eq!(
            udp_received(b, a, port, count),
            0,
            "{kind:?}: traffic got out"
        );
        testbed.restore(1).unwrap();
        assert_eq!(testbed.partitioned(1), None);
        // The link comes back at once, but give the neighbour tables a few tries.
        let mut received = 0;
        for _ in 0..5 {
            received = udp_received(a, b, port + 1, count);
            if received == count {
                break;
            }
            std::thread::sleep(Duration::from_millis(500));
        }
        assert_eq!(
            received, count,
            "{kind:?}: traffic does not flow after the restore"
        );
    }
}

/// A child that holds a 3-host testbed (and a `sleep` inside its host 0); its tag and the
/// sleeper's pid, once it exists.
fn holder() -> (Child, String, u32) {
    let child = Child::start(None, "hold 3");
    let fields = child.expect("holding", Duration::from_secs(60));
    let tag = fields[1].clone();
    let sleeper: u32 = number(&fields[2]);
    assert!(
        tag.starts_with(&format!("uavbs-{}-", child.guard.pid())),
        "{tag}"
    );
    let namespaces: Vec<String> = testbed_namespaces()
        .unwrap()
        .into_iter()
        .filter(|n| n.starts_with(&format!("{tag}-")))
        .collect();
    assert_eq!(
        namespaces.len(),
        4,
        "the bridge and 3 hosts: {namespaces:?}"
    );
    assert!(process_running(sleeper));
    (child, tag, sleeper)
}

fn assert_nothing_left_of(tag: &str, sleeper: u32) {
    let prefix = format!("{tag}-");
    let left: Vec<String> = testbed_namespaces()
        .unwrap()
        .into_iter()
        .filter(|n| n.starts_with(&prefix))
        .collect();
    assert!(left.is_empty(), "namespaces left: {left:?}");
    assert!(!ip_root(&["-o", "link", "show"]).contains(tag));
    let nft_name = tag.replace('-', "_");
    assert!(!nft_root_tables().contains(&nft_name));
    // The kill is asynchronous; the sleeper must be gone within a few seconds.
    let deadline = Instant::now() + Duration::from_secs(10);
    while process_running(sleeper) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        !process_running(sleeper),
        "the process inside host 0 survived"
    );
}

#[test]
fn after_kill_9_of_its_owner_the_next_testbed_removes_the_leftovers() {
    if testbed(&TestbedSpec::uniform(1, LinkConditions::default())).is_none() {
        return;
    }
    let (child, tag, sleeper) = holder();
    sigkill(child.guard.pid());
    let status = child.guard.wait_output(Duration::from_secs(20)).status;
    assert!(!status.success());
    // The owner is gone; its namespaces and the sleeper stay until a testbed run sweeps them.
    let next = testbed(&TestbedSpec::uniform(1, LinkConditions::default())).unwrap();
    assert_nothing_left_of(&tag, sleeper);
    drop(next);
    assert_eq!(sweep_leftovers().unwrap().namespaces, 0);
}

#[test]
fn sigterm_of_the_owner_removes_its_testbed() {
    if testbed(&TestbedSpec::uniform(1, LinkConditions::default())).is_none() {
        return;
    }
    let (child, tag, sleeper) = holder();
    signal(child.guard.pid(), libc::SIGTERM);
    let status = child.guard.wait_output(Duration::from_secs(30)).status;
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(status.signal(), Some(libc::SIGTERM), "{status}");
    assert_nothing_left_of(&tag, sleeper);
}

#[test]
fn two_testbeds_at_once_do_not_see_each_other() {
    let Some(first) = testbed(&TestbedSpec::uniform(2, LinkConditions::default())) else {
        return;
    };
    let second = testbed(&TestbedSpec::uniform(2, LinkConditions::default())).unwrap();
    assert_ne!(first.tag().subnet, second.tag().subnet);
    let names =
        |t: &Testbed| -> Vec<String> { t.hosts().iter().map(|h| h.namespace.clone()).collect() };
    assert!(names(&first).iter().all(|n| !names(&second).contains(n)));
    for (one, other) in [(&first, &second), (&second, &first)] {
        let seen = ip_in(&one.host(0).namespace, &["-o", "-4", "addr", "show"]);
        for host in other.hosts() {
            assert!(!seen.contains(&host.address.to_string()), "{seen}");
        }
    }
    // A listener in the second testbed is reachable from its own hosts only.
    let sink = Child::start(Some(second.host(1)), "tcp-sink-many 7300");
    sink.expect("listening", Duration::from_secs(20));
    let probe = |from: &TestHost| {
        let child = Child::start(
            Some(from),
            &format!("tcp-probe {}:7300", second.host(1).address),
        );
        child.expect("probe", Duration::from_secs(30))[1].clone()
    };
    assert_eq!(probe(second.host(0)), "connected");
    assert_ne!(probe(first.host(0)), "connected");
    assert_ne!(probe(first.host(1)), "connected");
}

#[test]
fn seven_hosts_reach_the_ground_host() {
    let Some(testbed) = testbed(&TestbedSpec::uniform(7, LinkConditions::default())) else {
        return;
    };
    let setup = testbed.timings().setup;
    let ground = testbed.host(0);
    let sink = Child::start(Some(ground), "udp-sink 7400");
    sink.expect("listening", Duration::from_secs(20));
    let per_host = 100;
    for host in &testbed.hosts()[1..] {
        let source = Child::start(
            Some(host),
            &format!("udp-source {}:7400 {per_host}", ground.address),
        );
        source.expect("sent", Duration::from_secs(30));
    }
    let received: u32 = number(&sink.expect("received", Duration::from_secs(60))[1]);
    assert_eq!(received, 6 * per_host);
    drop(sink);
    let teardown = testbed.remove().unwrap();
    eprintln!("7 hosts: setup {setup:?}, teardown {teardown:?}");
}

/// Not a test: the entry point of this binary re-invoked as a child with `UAVBS_TESTBED_CHILD`
/// set (a traffic source or sink inside a host, or the owner of a testbed); without it, it
/// returns at once.
#[test]
fn child_entry() {
    let Ok(role) = std::env::var(CHILD_ENV) else {
        return;
    };
    let args: Vec<&str> = role.split_whitespace().collect();
    let report = |line: String| {
        let mut out = std::io::stdout().lock();
        writeln!(out, "{REPORT}{line}").unwrap();
        out.flush().unwrap();
    };
    match args[..] {
        ["tcp-sink", port] => {
            let listener = TcpListener::bind(format!("0.0.0.0:{port}")).unwrap();
            report("listening".into());
            let (mut stream, _) = listener.accept().unwrap();
            let mut buffer = vec![0u8; 64 * 1024];
            let mut total = 0u64;
            let mut first = None;
            loop {
                let n = stream.read(&mut buffer).unwrap();
                if n == 0 {
                    break;
                }
                first.get_or_insert_with(Instant::now);
                total += n as u64;
            }
            let seconds = first.map_or(0.0, |t| t.elapsed().as_secs_f64());
            report(format!("received {total} {seconds}"));
        }
        ["tcp-sink-many", port] => {
            let listener = TcpListener::bind(format!("0.0.0.0:{port}")).unwrap();
            report("listening".into());
            for stream in listener.incoming().take(1000) {
                drop(stream);
            }
        }
        ["tcp-source", to, bytes] => {
            let to: SocketAddr = to.parse().unwrap();
            let bytes: u64 = number(bytes);
            let mut stream = TcpStream::connect_timeout(&to, Duration::from_secs(10)).unwrap();
            let chunk = vec![0x5au8; 16 * 1024];
            let mut sent = 0u64;
            while sent < bytes {
                let n = chunk.len().min((bytes - sent) as usize);
                stream.write_all(&chunk[..n]).unwrap();
                sent += n as u64;
            }
            stream.shutdown(std::net::Shutdown::Write).unwrap();
            // Wait for the sink to close, so that everything was delivered.
            let _ = stream.read(&mut [0u8; 1]);
            report(format!("sent {sent}"));
        }
        ["tcp-probe", to] => {
            let to: SocketAddr = to.parse().unwrap();
            match TcpStream::connect_timeout(&to, Duration::from_secs(3)) {
                Ok(_) => report("probe connected".into()),
                Err(e) => report(format!("probe failed:{:?}", e.kind())),
            }
        }
        ["udp-sink", port] => {
            let socket = UdpSocket::bind(format!("0.0.0.0:{port}")).unwrap();
            report("listening".into());
            // Until 1 s of silence after the first datagram (or 5 s with none at all).
            let mut received = 0u32;
            let mut buffer = [0u8; 2048];
            socket
                .set_read_timeout(Some(Duration::from_secs(5)))
                .unwrap();
            let deadline = Instant::now() + Duration::from_secs(60);
            while Instant::now() < deadline {
                match socket.recv(&mut buffer) {
                    Ok(_) => {
                        received += 1;
                        socket
                            .set_read_timeout(Some(Duration::from_secs(1)))
                            .unwrap();
                    }
                    Err(_) => break,
                }
            }
            report(format!("received {received}"));
        }
        ["udp-source", to, count] => {
            let socket = UdpSocket::bind("0.0.0.0:0").unwrap();
            let count: u32 = number(count);
            for i in 0..count {
                // A partitioned link may refuse sends (no carrier); the datagram is lost then.
                let _ = socket.send_to(&i.to_le_bytes().repeat(16), to);
                // Paced (about 4,000 a second), so that a sink descheduled for a while on a
                // loaded machine does not overflow its socket buffer: the count measures the
                // link, not the receiver.
                if i % 4 == 3 {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
            report(format!("sent {count}"));
        }
        ["hold", hosts] => {
            let testbed = Testbed::new(&TestbedSpec::uniform(
                number(hosts),
                LinkConditions::parse("rate=10mbit,loss=1%").unwrap(),
            ))
            .unwrap();
            let mut sleeper = testbed
                .host(0)
                .command("sleep")
                .arg("600")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap();
            report(format!("holding {} {}", testbed.tag(), sleeper.id()));
            // Held until the test kills this process (or the sleeper ends, in 600 s).
            let _ = sleeper.wait();
            // A signal's removal of the testbed kills the sleeper too; the watcher thread then
            // ends this process by the signal, which an exit(0) right here would pre-empt.
            std::thread::sleep(Duration::from_secs(30));
        }
        _ => panic!("unknown child role {role:?}"),
    }
    std::process::exit(0);
}
