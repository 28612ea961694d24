//! One process's Zenoh session: opened from explicit endpoints, multicast scouting off, with
//! the process's liveliness token declared for as long as the session lives.
use std::sync::{Arc, Mutex};
use std::time::Duration;

use zenoh::liveliness::LivelinessToken;
use zenoh::Wait;

use super::channel::{LatencySink, NetReceiver, NetSender};
use super::error::{zenoh_error, NetError, Result};
use super::liveness::PeerWatch;
use super::wire::Portable;
use crate::core::deployment::{check_endpoint, Deployment, Host};
use crate::engine::accounting::latency::{LatencyBuckets, LatencyRecorder};
use crate::engine::accounting::messages::MessageClass;
use crate::engine::ipc::RunScope;

/// Batches in the transmit queue of each link for data (Zenoh's most: 16).
const TX_QUEUE_BATCHES: usize = 16;

/// Where a session listens and whom it connects to, e.g. `tcp/10.0.0.1:7447`. Nothing else is
/// opened: no default listener on every interface, and no multicast scouting unless
/// `multicast_scouting` says so (`deployment.multicast_scouting`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct NetEndpoints {
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub multicast_scouting: bool,
    /// The one-way delay this host's link adds to what it sends and to what it receives,
    /// applied by the receiving end in wall-clock time (`deployment.hosts.simulated_delay_ms`;
    /// zero: none).
    pub simulated_delay: Duration,
    pub mode: NetMode,
}

/// The Zenoh mode of a session.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum NetMode {
    /// Talks to the sessions it connects to or that connect to it; forwards nothing.
    #[default]
    Peer,
    /// Forwards between the sessions connected to it: the ground host, so that air hosts
    /// that connect only to it hear each other's peer states.
    Router,
    /// Hears everything through the one host it connects to: an air host that only connects.
    Client,
}

impl NetEndpoints {
    /// A host's endpoints as its `[[deployment.hosts]]` entry gives them.
    pub fn of_host(deployment: &Deployment, host: &Host) -> Self {
        Self {
            listen: host.listen.clone(),
            connect: host.connect.clone(),
            multicast_scouting: deployment.multicast_scouting,
            simulated_delay: host.simulated_delay(),
            mode: if host.coordinator {
                NetMode::Router
            } else if host.listen.is_empty() && !host.connect.is_empty() {
                NetMode::Client
            } else {
                NetMode::Peer
            },
        }
    }

    /// The Zenoh mode of a session on these endpoints (a JSON string).
    fn zenoh_mode(&self) -> &'static str {
        match self.mode {
            NetMode::Peer => "\"peer\"",
            NetMode::Router => "\"router\"",
            NetMode::Client => "\"client\"",
        }
    }

    /// Refuses an endpoint of a transport this build does not have, naming it.
    pub fn check(&self) -> Result<()> {
        let fields = [("listen", &self.listen), ("connect", &self.connect)];
        for (field, endpoints) in fields {
            for endpoint in endpoints {
                check_endpoint(endpoint).map_err(|fix| NetError::Endpoint {
                    field,
                    value: endpoint.clone(),
                    fix,
                })?;
            }
        }
        Ok(())
    }
}

/// A role's Zenoh session in one run. Dropping it withdraws the role's liveliness token, and
/// its peers see the role lost; so does a kill, when the operating system closes the links.
pub struct NetSession {
    session: zenoh::Session,
    scope: RunScope,
    role: String,
    link_delay: Duration,
    /// One-way latency of what this session's receivers handed on, by class.
    latency: Arc<Mutex<LatencyRecorder>>,
    _token: LivelinessToken,
}

/// The class a channel's messages are counted under, by the channel's first name segment:
/// `vp/…` carries coordination, `clock/…` and `clock_ack/…` the clock sync.
pub fn class_of_channel(channel: &str) -> Option<MessageClass> {
    match channel.split('/').next() {
        Some("vp") => Some(MessageClass::Coordination),
        Some("clock" | "clock_ack") => Some(MessageClass::Clock),
        _ => None,
    }
}

impl NetSession {
    /// Opens a peer (or router) session on `endpoints` and declares `role`'s liveliness token
    /// (`uavbs/{run}/{role}` in the liveliness space). Connections are retried in the
    /// background, so hosts may start in any order.
    pub fn open(scope: &RunScope, role: &str, endpoints: &NetEndpoints) -> Result<Self> {
        Self::open_with_lease(scope, role, endpoints, None)
    }

    /// [`open`](Self::open) with the link lease `lease` (None: Zenoh's 10 s): a host that
    /// stops answering is lost to its peers after one lease. Every host of a fleet should use
    /// the same, since each side expires the other's link by the lease it announced.
    pub fn open_with_lease(
        scope: &RunScope,
        role: &str,
        endpoints: &NetEndpoints,
        lease: Option<Duration>,
    ) -> Result<Self> {
        endpoints.check()?;
        let token_key = scope.node_name(role)?;
        let mut config = zenoh::Config::default();
        let json = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
        let settings = [
            ("mode", endpoints.zenoh_mode().to_owned()),
            ("listen/endpoints", json(&endpoints.listen)),
            ("connect/endpoints", json(&endpoints.connect)),
            (
                "scouting/multicast/enabled",
                endpoints.multicast_scouting.to_string(),
            ),
            // A client retries its connection in the background as a peer does, instead of
            // failing to open when the host it connects to is not up yet.
            ("connect/timeout_ms", "-1".to_owned()),
            ("connect/exit_on_failure", "false".to_owned()),
            // Room for a tick's burst of express messages (each its own batch) while the
            // transmit task waits for a busy core: with Zenoh's 2 batches and 1 ms wait, a
            // realtime host dropped updates on an ideal link (batches are allocated lazily).
            (
                "transport/link/tx/queue/size/data",
                TX_QUEUE_BATCHES.to_string(),
            ),
        ];
        let lease = lease.map(|l| ("transport/link/tx/lease", l.as_millis().max(1).to_string()));
        for (key, value) in settings.iter().chain(lease.iter()) {
            config
                .insert_json5(key, value)
                .map_err(|e| zenoh_error("configure", &format!("{key} = {value}"), e))?;
        }
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| zenoh_error("open a session for", &token_key, e))?;
        let token = session
            .liveliness()
            .declare_token(token_key.clone())
            .wait()
            .map_err(|e| zenoh_error("declare the liveliness token", &token_key, e))?;
        Ok(Self {
            session,
            scope: scope.clone(),
            role: role.to_owned(),
            link_delay: endpoints.simulated_delay,
            latency: Arc::default(),
            _token: token,
        })
    }

    /// The run this session belongs to.
    pub fn scope(&self) -> &RunScope {
        &self.scope
    }

    /// The Zenoh session itself (benchmarks compare raw pub/sub on it with the channels).
    pub fn zenoh(&self) -> &zenoh::Session {
        &self.session
    }

    /// The role whose liveliness token this session holds.
    pub fn role(&self) -> &str {
        &self.role
    }

    /// A sender on `channel` (key expression `uavbs/{run}/{channel}`, the local service name).
    pub fn sender<T: Portable>(&self, channel: &str) -> Result<NetSender<T>> {
        NetSender::create(
            &self.session,
            self.scope.service_name(channel)?,
            self.link_delay,
            zenoh::qos::CongestionControl::Drop,
        )
    }

    /// A sender on `channel` that never drops: when Zenoh's transmit queue is full it waits
    /// for room. Lockstep needs it: a lost clock, tick end or update would stall every host
    /// until the patience runs out (a busy host's queue can stay full past Zenoh's short wait
    /// before it drops).
    pub fn lockstep_sender<T: Portable>(&self, channel: &str) -> Result<NetSender<T>> {
        NetSender::create(
            &self.session,
            self.scope.service_name(channel)?,
            self.link_delay,
            zenoh::qos::CongestionControl::Block,
        )
    }

    /// A receiver on `channel` that buffers up to `buffer` messages (the oldest is dropped
    /// when full, as on a local channel). It records the one-way latency of what it hands on
    /// under its channel's class ([`class_of_channel`], [`NetSession::latency`]).
    pub fn receiver<T: Portable>(&self, channel: &str, buffer: usize) -> Result<NetReceiver<T>> {
        let latency = class_of_channel(channel).map(|class| LatencySink {
            class,
            recorder: Arc::clone(&self.latency),
        });
        NetReceiver::create(
            &self.session,
            self.scope.service_name(channel)?,
            buffer,
            self.link_delay,
            latency,
        )
    }

    /// One-way wall latency of the messages this session's receivers handed on so far, by
    /// class, from the sender's stamp to the hand-over (simulated delay included). Meaningful
    /// between hosts of one machine only: the stamps are CLOCK_MONOTONIC.
    pub fn latency(&self) -> LatencyBuckets {
        match self.latency.lock() {
            Ok(recorder) => recorder.buckets(),
            Err(poisoned) => poisoned.into_inner().buckets(),
        }
    }

    /// Watches the liveliness tokens of every role of the run.
    pub fn watch_peers(&self) -> Result<PeerWatch> {
        PeerWatch::create(&self.session, &self.scope)
    }

    /// Waits until at least `peers` other sessions are connected, or `timeout` passes; returns
    /// how many are.
    pub fn wait_for_peers(&self, peers: usize, timeout: Duration) -> usize {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let connected = self.connected_peers();
            if connected >= peers || std::time::Instant::now() >= deadline {
                return connected;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Other sessions connected right now.
    pub fn connected_peers(&self) -> usize {
        self.session.info().peers_zid().wait().count()
    }
}

impl std::fmt::Debug for NetSession {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NetSession")
            .field("run", &self.scope.run_id())
            .field("role", &self.role)
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_of_other_transports_are_refused_by_field() {
        let ok = NetEndpoints {
            listen: vec!["tcp/127.0.0.1:7447".into()],
            connect: vec!["udp/127.0.0.1:7448".into()],
            ..NetEndpoints::default()
        };
        ok.check().unwrap();
        let err = NetEndpoints {
            connect: vec!["quic/127.0.0.1:7447".into()],
            ..ok.clone()
        }
        .check()
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("connect endpoint \"quic/127.0.0.1:7447\"") && err.contains("tcp/"),
            "{err}"
        );
        let err = NetEndpoints {
            listen: vec!["tcp/".into()],
            ..ok
        }
        .check()
        .unwrap_err()
        .to_string();
        assert!(err.contains("listen endpoint"), "{err}");
    }

    /// One session with no endpoints at all (no network): its own publisher reaches its own
    /// subscriber, and frames that are not valid are counted by reason and never handed on.
    #[test]
    fn a_receiver_hands_on_valid_frames_only() {
        use crate::engine::accounting::messages::{Ledger, MessageClass};
        use crate::roles::messages::{ClockMsg, Header, PLANT_ID};
        use zenoh::Wait;

        let scope = RunScope::new(format!("unit-{}", std::process::id())).unwrap();
        let session = NetSession::open(&scope, "plant", &NetEndpoints::default()).unwrap();
        let mut rx = session.receiver::<ClockMsg>("clock", 16).unwrap();
        let mut tx = session.sender::<ClockMsg>("clock").unwrap();
        assert_eq!(tx.key(), format!("uavbs/{}/clock", scope.run_id()));
        let clock = |tick| ClockMsg {
            header: Header::new(PLANT_ID, tick, tick),
            t_s: tick as f64 * 0.1,
            flags: 0,
        };
        let mut ledger = Ledger::default();
        tx.send_counted(&clock(0), &mut ledger, MessageClass::Clock)
            .unwrap();
        let key = tx.key().to_owned();
        session.session.put(&key, b"junk".to_vec()).wait().unwrap();
        let mut wrong_format = Vec::new();
        let header = super::super::wire::FrameHeader {
            magic: super::super::wire::FRAME_MAGIC,
            format: 99,
            sender_pid: 1,
            payload_len: 0,
            sender_created_ns: 0,
            seq: 0,
            sent_at_ns: 0,
            sender_delay_ns: 0,
        };
        super::super::wire::encode_frame(header, &clock(1), &mut wrong_format);
        session.session.put(&key, wrong_format).wait().unwrap();
        tx.send_counted(&clock(1), &mut ledger, MessageClass::Clock)
            .unwrap();

        let first = rx.recv_timeout(Duration::from_secs(10)).unwrap().unwrap();
        let second = rx.recv_timeout(Duration::from_secs(10)).unwrap().unwrap();
        assert_eq!((first.value, first.seq), (clock(0), 0));
        assert_eq!((second.value, second.seq), (clock(1), 1));
        assert_eq!(second.sender_pid, std::process::id());
        assert!(rx.try_recv_stamped().unwrap().is_none());
        let stats = rx.stats();
        assert_eq!((stats.received, stats.lost), (2, 0));
        assert_eq!(stats.rejected.get("frame_truncated"), 1);
        assert_eq!(stats.rejected.get("frame_format"), 1);
        let counted = ledger.get(MessageClass::Clock);
        let frame = (super::super::wire::FRAME_HEADER_LEN + size_of::<ClockMsg>()) as u64;
        assert_eq!(
            (counted.count, counted.bytes),
            (2, 2 * size_of::<ClockMsg>() as u64)
        );
        assert_eq!(counted.wire_bytes, 2 * frame);
        assert_eq!(stats.wire_bytes, 2 * frame + 4 + frame);
    }

    /// A session whose link adds 20 ms each way: a message to itself crosses its uplink and
    /// its downlink, so it is handed on no sooner than 40 ms after it was sent, and the
    /// recorded latency says so.
    #[test]
    fn a_simulated_link_delay_holds_each_message_for_the_path_delay() {
        use crate::engine::ipc::monotonic_ns;
        use crate::roles::messages::{ClockMsg, Header, PLANT_ID};

        let scope = RunScope::new(format!("unit-delay-{}", std::process::id())).unwrap();
        let delay = Duration::from_millis(20);
        let endpoints = NetEndpoints {
            simulated_delay: delay,
            ..NetEndpoints::default()
        };
        let session = NetSession::open(&scope, "plant", &endpoints).unwrap();
        let mut rx = session.receiver::<ClockMsg>("clock/air-1", 16).unwrap();
        let mut tx = session.sender::<ClockMsg>("clock/air-1").unwrap();
        let path_ns = 2 * delay.as_nanos() as u64;
        for tick in 0..3 {
            let clock = ClockMsg {
                header: Header::new(PLANT_ID, tick, tick),
                t_s: tick as f64,
                flags: 0,
            };
            tx.send(&clock).unwrap();
            let got = rx.recv_timeout(Duration::from_secs(10)).unwrap().unwrap();
            let handed_on = monotonic_ns();
            assert_eq!(got.value, clock);
            assert!(
                handed_on - got.sent_at_ns >= path_ns,
                "handed on {} ns after sending, path {path_ns} ns",
                handed_on - got.sent_at_ns
            );
        }
        let latency = session.latency();
        let clocks = &latency.0["clock"];
        assert_eq!(clocks.iter().map(|(_, n)| n).sum::<u64>(), 3);
        // HDR buckets keep 3 significant digits: within 0.1 % below the true value.
        assert!(clocks
            .iter()
            .all(|&(ns, _)| ns as f64 >= path_ns as f64 * 0.999));
        assert!(latency.0["coordination"].is_empty());
    }
}
