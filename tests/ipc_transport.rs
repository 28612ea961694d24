//! The iceoryx2 transport with real endpoints and real processes.
//!
//! Child processes are this test binary run again with `UAVBS_IPC_CHILD` set: the ignored test
//! `child_entry` then plays the child's part. Timeouts are generous deadlines against hangs on a
//! loaded machine, never measurements.

use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::ZeroCopySend;
use uavbs::engine::ipc::{
    Capacity, Endpoint, IpcError, Receiver, RunScope, WaitMode, WaitOutcome, Waitable,
};

/// Deadline for anything that should happen "soon" on a loaded 2-core machine.
const PATIENCE: Duration = Duration::from_secs(60);
/// Exit code of a child that saw `WaitOutcome::Terminated` (libtest itself exits 0 or 101).
const EXIT_TERMINATED: i32 = 42;

#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
struct Msg {
    index: u64,
    check: u64,
}

impl Msg {
    fn new(index: u64) -> Self {
        Self {
            index,
            check: index.wrapping_mul(0x9E37_79B9_7F4A_7C15),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
struct Ack {
    received: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
struct Beat {
    pid: u32,
    count: u32,
}

/// Removes the run's iceoryx2 files when a test ends, pass or fail.
struct ScopeGuard(RunScope);

impl Drop for ScopeGuard {
    fn drop(&mut self) {
        let _ = self.0.remove_leftovers();
    }
}

fn fresh_scope() -> (RunScope, ScopeGuard) {
    let scope = RunScope::fresh();
    (scope.clone(), ScopeGuard(scope))
}

/// Waits on `rx` until it yields a value or `PATIENCE` passes.
fn recv_within<T>(endpoint: &Endpoint, rx: &mut Receiver<T>) -> Option<T>
where
    T: ZeroCopySend + Copy + std::fmt::Debug + 'static,
{
    let deadline = Instant::now() + PATIENCE;
    while Instant::now() < deadline {
        if let Some(value) = rx.try_recv().unwrap() {
            return Some(value);
        }
        match endpoint
            .wait_any(&[&*rx], Duration::from_millis(200))
            .unwrap()
        {
            WaitOutcome::Terminated => panic!("test process got a termination signal"),
            WaitOutcome::Ready(_) | WaitOutcome::Timeout => {}
        }
    }
    None
}

#[test]
fn two_endpoints_exchange_ten_thousand_messages_in_order() {
    const TOTAL: u64 = 10_000;
    const WINDOW: u64 = 64;
    let (scope, _cleanup) = fresh_scope();
    let caps = Capacity {
        publishers: 1,
        subscribers: 1,
        nodes: 2,
        buffer: 128,
        history: 0,
    };

    let consumer_scope = scope.clone();
    let consumer = std::thread::spawn(move || {
        let endpoint = Endpoint::new(&consumer_scope, "consumer").unwrap();
        let mut data = endpoint.subscriber::<Msg>("data", caps).unwrap();
        let mut ack = endpoint.publisher::<Ack>("ack", caps).unwrap();
        let mut expected = 0u64;
        let deadline = Instant::now() + PATIENCE;
        while expected < TOTAL {
            assert!(Instant::now() < deadline, "consumer stalled at {expected}");
            // Until the first message arrives the producer may not be listening yet: repeat.
            if expected == 0 {
                ack.send(&Ack { received: 0 }).unwrap();
            }
            match endpoint
                .wait_any(&[&data], Duration::from_millis(10))
                .unwrap()
            {
                WaitOutcome::Ready(mask) => assert!(mask.contains(0)),
                WaitOutcome::Timeout => continue,
                WaitOutcome::Terminated => panic!("terminated"),
            }
            let before = expected;
            data.drain(|msg| {
                assert_eq!(msg, Msg::new(expected), "out of order or corrupted");
                expected += 1;
            })
            .unwrap();
            if expected / 32 != before / 32 || expected == TOTAL {
                ack.send(&Ack { received: expected }).unwrap();
            }
        }
        (data.stats(), ack.stats())
    });

    let endpoint = Endpoint::new(&scope, "producer").unwrap();
    let mut acks = endpoint.subscriber::<Ack>("ack", caps).unwrap();
    let mut data = endpoint.publisher::<Msg>("data", caps).unwrap();
    let mut acked = 0u64;
    let mut got_first_ack = false;
    let mut sent = 0u64;
    let deadline = Instant::now() + PATIENCE;
    while acked < TOTAL {
        assert!(
            Instant::now() < deadline,
            "producer stalled at sent={sent} acked={acked}"
        );
        while got_first_ack && sent < TOTAL && sent - acked < WINDOW {
            assert_eq!(
                data.send(&Msg::new(sent)).unwrap(),
                1,
                "the consumer must be reached"
            );
            sent += 1;
        }
        if let WaitOutcome::Terminated = endpoint
            .wait_any(&[&acks], Duration::from_millis(200))
            .unwrap()
        {
            panic!("terminated");
        }
        acks.drain(|ack| {
            got_first_ack = true;
            acked = acked.max(ack.received);
        })
        .unwrap();
    }
    let (consumer_rx, _consumer_tx) = consumer.join().expect("consumer thread");

    assert_eq!(sent, TOTAL);
    assert_eq!(data.stats().sent, TOTAL);
    assert_eq!(data.stats().deliveries, TOTAL);
    assert_eq!(consumer_rx.received, TOTAL);
    assert_eq!(consumer_rx.lost, 0);
    assert_eq!(consumer_rx.peer_deaths, 0);
}

#[test]
fn different_run_ids_on_the_same_channel_do_not_see_each_other() {
    let (scope_a, _cleanup_a) = fresh_scope();
    let (scope_b, _cleanup_b) = fresh_scope();
    assert_ne!(
        scope_a.service_name("vp").unwrap(),
        scope_b.service_name("vp").unwrap()
    );
    let caps = Capacity::all_to_all(2, 32);

    let a_tx_end = Endpoint::new(&scope_a, "tx").unwrap();
    let a_rx_end = Endpoint::new(&scope_a, "rx").unwrap();
    let b_end = Endpoint::new(&scope_b, "rx").unwrap();
    let mut a_rx = a_rx_end.subscriber::<Msg>("vp", caps).unwrap();
    let mut b_rx = b_end.subscriber::<Msg>("vp", caps).unwrap();
    let mut a_tx = a_tx_end.publisher::<Msg>("vp", caps).unwrap();
    let mut b_tx = b_end.publisher::<Msg>("vp", caps).unwrap();

    for i in 0..10 {
        assert_eq!(
            a_tx.send(&Msg::new(i)).unwrap(),
            1,
            "only run A's receiver is reachable"
        );
    }
    for i in 100..105 {
        assert_eq!(
            b_tx.send(&Msg::new(i)).unwrap(),
            1,
            "only run B's receiver is reachable"
        );
    }
    let mut got_a = Vec::new();
    a_rx.drain(|m| got_a.push(m.index)).unwrap();
    let mut got_b = Vec::new();
    b_rx.drain(|m| got_b.push(m.index)).unwrap();
    assert_eq!(got_a, (0..10).collect::<Vec<_>>());
    assert_eq!(got_b, (100..105).collect::<Vec<_>>());

    // Each run sees exactly its own nodes.
    let scan_a = a_rx_end.scan_peers().unwrap();
    assert_eq!(
        scan_a.alive,
        vec![
            a_rx_end.node_name().to_owned(),
            a_tx_end.node_name().to_owned()
        ]
    );
    assert!(scan_a.dead.is_empty());
    assert_eq!(
        b_end.scan_peers().unwrap().alive,
        vec![b_end.node_name().to_owned()]
    );
}

#[test]
fn overflow_never_blocks_and_counts_what_was_overwritten() {
    // In a thread, so that a send that blocks fails the test instead of hanging it.
    let (scope, _cleanup) = fresh_scope();
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let caps = Capacity {
            publishers: 1,
            subscribers: 2,
            nodes: 3,
            buffer: 16,
            history: 0,
        };
        let endpoint = Endpoint::new(&scope, "overflow").unwrap();
        // Created before the sender: every sample is meant for it, so its loss count is exact.
        let mut early = endpoint.subscriber::<Msg>("burst", caps).unwrap();
        let mut tx = endpoint.publisher::<Msg>("burst", caps).unwrap();
        let reached: Vec<usize> = (0..1000).map(|i| tx.send(&Msg::new(i)).unwrap()).collect();
        let mut first = Vec::new();
        early.drain(|m| first.push(m.index)).unwrap();
        let after_first = early.stats();

        // A receiver that joins late cannot know what it missed before its first sample.
        let late_end = Endpoint::new(&scope, "late").unwrap();
        let mut late = late_end.subscriber::<Msg>("burst", caps).unwrap();
        for i in 1000..1100 {
            assert_eq!(tx.send(&Msg::new(i)).unwrap(), 2);
        }
        let mut second = Vec::new();
        early.drain(|m| second.push(m.index)).unwrap();
        let mut late_got = Vec::new();
        late.drain(|m| late_got.push(m.index)).unwrap();
        done_tx
            .send((
                reached,
                first,
                after_first,
                second,
                early.stats(),
                late_got,
                late.stats(),
                tx.stats(),
            ))
            .unwrap();
    });
    let (reached, first, after_first, second, early_stats, late_got, late_stats, tx_stats) =
        done_rx
            .recv_timeout(PATIENCE)
            .expect("a send blocked or the thread panicked");

    assert!(
        reached.iter().all(|&n| n == 1),
        "safe overflow still delivers every sample"
    );
    assert_eq!(
        first,
        (984..1000).collect::<Vec<_>>(),
        "the newest 16 survive, oldest first"
    );
    assert_eq!(after_first.received, 16);
    assert_eq!(after_first.lost, 984);
    assert_eq!(after_first.received + after_first.lost, 1000);

    assert_eq!(second, (1084..1100).collect::<Vec<_>>());
    assert_eq!(early_stats.received, 32);
    assert_eq!(early_stats.lost, 984 + 84);
    assert_eq!(early_stats.received + early_stats.lost, 1100);

    assert_eq!(late_got, (1084..1100).collect::<Vec<_>>());
    assert_eq!(late_stats.received, 16);
    assert_eq!(
        late_stats.lost, 0,
        "losses before a late receiver's first sample are not counted"
    );

    assert_eq!(tx_stats.sent, 1100);
    assert_eq!(tx_stats.deliveries, 1000 + 2 * 100);
}

#[test]
fn capacity_is_fixed_by_the_first_opener_and_errors_say_what_to_do() {
    let (scope, _cleanup) = fresh_scope();
    let small = Capacity {
        publishers: 1,
        subscribers: 2,
        nodes: 2,
        buffer: 4,
        history: 0,
    };
    let first = Endpoint::new(&scope, "first").unwrap();
    let second = Endpoint::new(&scope, "second").unwrap();
    let _tx = first.publisher::<Msg>("c", small).unwrap();

    let err = second.publisher::<Msg>("c", small).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, IpcError::Port { .. }), "{err:?}");
    assert!(text.contains(&scope.service_name("c").unwrap()), "{text}");
    assert!(text.contains("Capacity.publishers"), "{text}");

    let bigger = Capacity { buffer: 8, ..small };
    let err = second.subscriber::<Msg>("c", bigger).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, IpcError::Service { .. }), "{err:?}");
    assert!(text.contains("same Capacity"), "{text}");

    let err = second
        .subscriber::<Ack>("c", small)
        .unwrap_err()
        .to_string();
    assert!(err.contains("same message type"), "{err}");

    let err = first
        .subscriber::<Msg>(
            "c",
            Capacity {
                history: 5,
                ..small
            },
        )
        .unwrap_err()
        .to_string();
    assert!(err.contains("capacity.history = 5"), "{err}");
}

#[test]
fn wait_any_reports_which_receivers_are_ready_and_times_out_when_none_is() {
    let (scope, _cleanup) = fresh_scope();
    let caps = Capacity::all_to_all(1, 8);
    for mode in [WaitMode::Event, WaitMode::Spin] {
        let endpoint = Endpoint::with_wait_mode(&scope, &format!("waiter-{mode:?}"), mode).unwrap();
        let a_name = format!("a-{mode:?}");
        let b_name = format!("b-{mode:?}");
        let mut a = endpoint.subscriber::<Msg>(&a_name, caps).unwrap();
        let mut b = endpoint.subscriber::<Ack>(&b_name, caps).unwrap();
        let mut b_tx = endpoint.publisher::<Ack>(&b_name, caps).unwrap();

        let receivers: [&dyn Waitable; 2] = [&a, &b];
        assert_eq!(
            endpoint
                .wait_any(&receivers, Duration::from_millis(20))
                .unwrap(),
            WaitOutcome::Timeout
        );
        assert_eq!(
            endpoint.wait_any(&[], Duration::from_millis(5)).unwrap(),
            WaitOutcome::Timeout
        );

        b_tx.send(&Ack { received: 7 }).unwrap();
        let receivers: [&dyn Waitable; 2] = [&a, &b];
        match endpoint.wait_any(&receivers, PATIENCE).unwrap() {
            WaitOutcome::Ready(mask) => {
                assert!(mask.contains(1) && !mask.contains(0), "{mask:?}");
                assert_eq!(mask.count(), 1);
            }
            other => panic!("{mode:?}: expected Ready, got {other:?}"),
        }
        assert_eq!(b.try_recv().unwrap(), Some(Ack { received: 7 }));
        assert_eq!(a.try_recv().unwrap(), None);
        // Nothing left: back to timing out (the consumed notification does not wake it again).
        let receivers: [&dyn Waitable; 2] = [&a, &b];
        assert_eq!(
            endpoint
                .wait_any(&receivers, Duration::from_millis(20))
                .unwrap(),
            WaitOutcome::Timeout
        );
    }
}

#[test]
fn event_wait_wakes_for_data_that_arrives_during_the_wait() {
    let (scope, _cleanup) = fresh_scope();
    let caps = Capacity::all_to_all(2, 8);
    let endpoint = Endpoint::new(&scope, "sleeper").unwrap();

    // A receiver that was waited on and dropped: its registration must not linger.
    let old = endpoint.subscriber::<Msg>("gone", caps).unwrap();
    assert_eq!(
        endpoint
            .wait_any(&[&old], Duration::from_millis(5))
            .unwrap(),
        WaitOutcome::Timeout
    );
    drop(old);

    // A receiver with a pending notification that is not waited on must not wake the wait.
    let mut other = endpoint.subscriber::<Msg>("other", caps).unwrap();
    assert_eq!(
        endpoint
            .wait_any(&[&other], Duration::from_millis(5))
            .unwrap(),
        WaitOutcome::Timeout
    );
    let mut other_tx = endpoint.publisher::<Msg>("other", caps).unwrap();
    other_tx.send(&Msg::new(1)).unwrap();

    let mut rx = endpoint.subscriber::<Msg>("late", caps).unwrap();
    assert_eq!(
        endpoint
            .wait_any(&[&rx], Duration::from_millis(20))
            .unwrap(),
        WaitOutcome::Timeout
    );

    let (go_tx, go_rx) = std::sync::mpsc::channel::<()>();
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let sender_scope = scope.clone();
    let sender = std::thread::spawn(move || {
        let endpoint = Endpoint::new(&sender_scope, "sender").unwrap();
        let mut tx = endpoint.publisher::<Msg>("late", caps).unwrap();
        go_rx.recv().unwrap();
        // Let the main thread get into epoll_wait; if it is not there yet the data is simply
        // found before it sleeps.
        std::thread::sleep(Duration::from_millis(50));
        let reached = tx.send(&Msg::new(7)).unwrap();
        // Samples of a publisher that is gone cannot be read any more: stay until they are.
        done_rx.recv_timeout(PATIENCE).unwrap();
        reached
    });
    go_tx.send(()).unwrap();
    match endpoint.wait_any(&[&rx], PATIENCE).unwrap() {
        WaitOutcome::Ready(mask) => assert_eq!(mask.iter().collect::<Vec<_>>(), vec![0]),
        other => panic!("expected Ready, got {other:?}"),
    }
    assert_eq!(rx.try_recv().unwrap(), Some(Msg::new(7)));
    done_tx.send(()).unwrap();
    assert_eq!(sender.join().unwrap(), 1);
    // The other receiver's data was left alone.
    assert_eq!(other.try_recv().unwrap(), Some(Msg::new(1)));
}

/// Asking whether data is pending takes the oldest sample out of shared memory (one pass
/// instead of two on the way to its use); asking again, or waiting, must neither lose nor
/// repeat it, and the order stays.
#[test]
fn pending_checks_neither_lose_nor_repeat_samples() {
    let (scope, _cleanup) = fresh_scope();
    let caps = Capacity::all_to_all(2, 8);
    let endpoint = Endpoint::new(&scope, "both").unwrap();
    let mut rx = endpoint.subscriber::<Msg>("p", caps).unwrap();
    let mut tx = endpoint.publisher::<Msg>("p", caps).unwrap();
    assert!(!rx.has_pending());
    for i in 0..3 {
        tx.send(&Msg::new(i)).unwrap();
    }
    assert!(rx.has_pending());
    assert!(rx.has_pending());
    assert!(matches!(
        endpoint
            .wait_any(&[&rx], Duration::from_millis(10))
            .unwrap(),
        WaitOutcome::Ready(_)
    ));
    let got: Vec<u64> = std::iter::from_fn(|| rx.try_recv().unwrap().map(|m| m.index)).collect();
    assert_eq!(got, vec![0, 1, 2]);
    assert!(!rx.has_pending());
    let stats = rx.stats();
    assert_eq!((stats.received, stats.lost), (3, 0));
}

/// `wait_any_yielding` returns data that is there or arrives while it yields, and otherwise
/// waits like `wait_any` (here: times out).
#[test]
fn yielding_wait_takes_ready_data_and_otherwise_times_out() {
    let (scope, _cleanup) = fresh_scope();
    let caps = Capacity::all_to_all(2, 8);
    let endpoint = Endpoint::new(&scope, "both").unwrap();
    let mut rx = endpoint.subscriber::<Msg>("y", caps).unwrap();
    let mut tx = endpoint.publisher::<Msg>("y", caps).unwrap();
    let spin = Duration::from_micros(50);
    assert_eq!(
        endpoint
            .wait_any_yielding(&[&rx], Duration::from_millis(20), spin)
            .unwrap(),
        WaitOutcome::Timeout
    );
    tx.send(&Msg::new(5)).unwrap();
    match endpoint
        .wait_any_yielding(&[&rx], Duration::from_millis(20), spin)
        .unwrap()
    {
        WaitOutcome::Ready(mask) => assert_eq!(mask.iter().collect::<Vec<_>>(), vec![0]),
        other => panic!("expected Ready, got {other:?}"),
    }
    assert_eq!(rx.try_recv().unwrap(), Some(Msg::new(5)));
    assert_eq!(rx.stats().missed_wakeups, 0);
}

/// Data that arrives without a wake-up (here: from a sender that never notifies, as iceoryx2
/// 0.10 sometimes leaves a listener) is found at the end of the wait slice, reported Ready, and
/// counted as a missed wake-up, instead of reported as a timeout.
#[test]
fn data_without_a_wake_up_is_found_when_the_wait_slice_ends() {
    let (scope, _cleanup) = fresh_scope();
    let caps = Capacity::all_to_all(2, 8);
    let endpoint = Endpoint::new(&scope, "receiver").unwrap();
    let mut rx = endpoint.subscriber::<Msg>("silent", caps).unwrap();
    let (created_tx, created_rx) = std::sync::mpsc::channel::<()>();
    let (waiting_tx, waiting_rx) = std::sync::mpsc::channel::<()>();
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let sender_scope = scope.clone();
    let sender = std::thread::spawn(move || {
        let endpoint = Endpoint::with_wait_mode(&sender_scope, "sender", WaitMode::Spin).unwrap();
        let mut tx = endpoint.publisher::<Msg>("silent", caps).unwrap();
        created_tx.send(()).unwrap();
        waiting_rx.recv_timeout(PATIENCE).unwrap();
        // Long enough for the receiver to be blocked in epoll by then.
        std::thread::sleep(Duration::from_millis(300));
        assert_eq!(tx.send(&Msg::new(3)).unwrap(), 1);
        done_rx.recv_timeout(PATIENCE).unwrap();
    });
    created_rx.recv_timeout(PATIENCE).unwrap();
    // Polling connects the receiver to the sender (samples of a sender it never polled are not
    // readable); then one wait slice that no notification can end early.
    assert_eq!(rx.try_recv().unwrap(), None);
    waiting_tx.send(()).unwrap();
    match endpoint.wait_any(&[&rx], Duration::from_secs(2)).unwrap() {
        WaitOutcome::Ready(mask) => assert_eq!(mask.iter().collect::<Vec<_>>(), vec![0]),
        other => panic!("the sample was there at the end of the slice, got {other:?}"),
    }
    assert_eq!(rx.try_recv().unwrap(), Some(Msg::new(3)));
    assert_eq!(rx.stats().missed_wakeups, 1);
    done_tx.send(()).unwrap();
    sender.join().unwrap();
}

/// A sender created while its receiver is being created must still wake that receiver:
/// iceoryx2 0.10 connects a notifier to a listener once, when it sees the listener list
/// change, and would skip for good a listener caught half-built. Many senders are created
/// here while a receiver is being created; every delivery must come with a wake-up.
#[test]
fn senders_created_during_their_receivers_creation_still_wake_it() {
    const SENDERS: usize = 60;
    const ROUNDS: usize = 20;
    let caps = Capacity::all_to_all(SENDERS + 1, 2 * SENDERS);
    let mut missed = 0;
    for round in 0..ROUNDS {
        let (scope, _cleanup) = fresh_scope();
        let receiver_scope = scope.clone();
        let (go_tx, go_rx) = std::sync::mpsc::channel::<()>();
        let (made_tx, made_rx) = std::sync::mpsc::channel::<()>();
        let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
        let receiver = std::thread::spawn(move || {
            let endpoint = Endpoint::new(&receiver_scope, "receiver").unwrap();
            go_rx.recv().unwrap();
            // Somewhere inside the senders' burst of creations.
            std::thread::sleep(Duration::from_micros(200 + 100 * round as u64));
            let mut rx = endpoint.subscriber::<Msg>("race", caps).unwrap();
            made_tx.send(()).unwrap();
            let mut got = 0;
            while got < SENDERS {
                if recv_within(&endpoint, &mut rx).is_none() {
                    break;
                }
                got += 1;
            }
            done_rx.recv().unwrap();
            got
        });
        let endpoint = Endpoint::new(&scope, "sender").unwrap();
        go_tx.send(()).unwrap();
        let mut senders: Vec<_> = (0..SENDERS)
            .map(|_| endpoint.publisher::<Msg>("race", caps).unwrap())
            .collect();
        made_rx.recv_timeout(PATIENCE).unwrap();
        // The receiver's listener is complete once its creation returned.
        for (i, tx) in senders.iter_mut().enumerate() {
            assert_eq!(tx.send(&Msg::new(i as u64)).unwrap(), 1);
            let stats = tx.stats();
            missed += stats.deliveries - stats.wakeups;
        }
        done_tx.send(()).unwrap();
        assert_eq!(receiver.join().unwrap(), SENDERS, "round {round}");
    }
    assert_eq!(missed, 0, "deliveries without a wake-up");
}

/// iceoryx2 behaviour that senders must know: a receiver reads a sample through its connection
/// to the publisher, which it makes when it polls. `send` counts a receiver as reached as soon
/// as the sample is in its queue, but if the publisher disappears before the receiver ever
/// connected to it, the sample is gone; once connected, samples outlive their publisher.
#[test]
fn samples_of_a_departed_sender_are_readable_only_if_the_receiver_had_connected() {
    let (scope, _cleanup) = fresh_scope();
    let caps = Capacity::all_to_all(2, 8);
    let endpoint = Endpoint::new(&scope, "reader").unwrap();
    let mut rx = endpoint.subscriber::<Msg>("brief", caps).unwrap();

    // Receiver not polled while the sender exists.
    let reached = send_and_leave(&scope, caps, 1, None);
    assert_eq!(reached, 1, "send reports the receiver as reached");
    assert_eq!(
        rx.try_recv().unwrap(),
        None,
        "but the sample left with its publisher"
    );

    // Receiver polled (and so connected) before the sender left.
    let reached = send_and_leave(&scope, caps, 2, Some(&rx));
    assert_eq!(reached, 1);
    assert_eq!(
        rx.try_recv().unwrap(),
        Some(Msg::new(2)),
        "a connected receiver keeps it"
    );
}

/// Creates a sender on "brief", optionally lets `poll_first` connect, sends once and leaves.
fn send_and_leave(
    scope: &RunScope,
    caps: Capacity,
    index: u64,
    poll_first: Option<&Receiver<Msg>>,
) -> usize {
    let sender_end = Endpoint::new(scope, "brief-sender").unwrap();
    let mut tx = sender_end.publisher::<Msg>("brief", caps).unwrap();
    if let Some(rx) = poll_first {
        assert!(!rx.has_pending());
    }
    tx.send(&Msg::new(index)).unwrap()
}

#[test]
fn wait_any_takes_at_most_64_receivers() {
    let (scope, _cleanup) = fresh_scope();
    let endpoint = Endpoint::new(&scope, "many").unwrap();
    let caps = Capacity {
        publishers: 1,
        subscribers: 65,
        nodes: 1,
        buffer: 1,
        history: 0,
    };
    let receivers: Vec<Receiver<Msg>> = (0..65)
        .map(|_| endpoint.subscriber::<Msg>("m", caps).unwrap())
        .collect();
    let refs: Vec<&dyn Waitable> = receivers.iter().map(|r| r as &dyn Waitable).collect();
    let err = endpoint.wait_any(&refs, Duration::ZERO).unwrap_err();
    assert!(
        matches!(err, IpcError::TooManyReceivers { count: 65, max: 64 }),
        "{err:?}"
    );
    assert_eq!(
        endpoint.wait_any(&refs[..64], Duration::ZERO).unwrap(),
        WaitOutcome::Timeout
    );
}

#[test]
fn a_fan_in_wakes_on_any_awaited_lane_names_the_sender_and_admits_one_publisher_per_lane() {
    let (scope, _cleanup) = fresh_scope();
    let endpoint = Endpoint::new(&scope, "plant").unwrap();
    let lane_caps = Capacity {
        publishers: 1,
        subscribers: 2,
        nodes: 4,
        buffer: 4,
        history: 0,
    };
    let wake_caps = Capacity {
        publishers: 100,
        subscribers: 2,
        nodes: 4,
        buffer: 1,
        history: 0,
    };
    // More lanes than a wait could watch as receivers of their own (64).
    let lanes: Vec<String> = (0..100).map(|i| format!("lane/{i}")).collect();
    let mut fan_in = endpoint
        .fan_in::<Msg>(&lanes, lane_caps, "wake", wake_caps)
        .unwrap();
    let mut senders: Vec<_> = lanes
        .iter()
        .map(|lane| {
            endpoint
                .lane_publisher::<Msg>(lane, lane_caps, "wake", wake_caps)
                .unwrap()
        })
        .collect();
    assert!(
        endpoint
            .lane_publisher::<Msg>(&lanes[1], lane_caps, "wake", wake_caps)
            .is_err(),
        "a second publisher on a lane must be refused"
    );
    // Nothing awaited: a sample on lane 7 does not make the fan-in ready.
    senders[7].send(&Msg::new(7)).unwrap();
    assert_eq!(
        endpoint
            .wait_any(&[&fan_in], Duration::from_millis(20))
            .unwrap(),
        WaitOutcome::Timeout
    );
    fan_in.await_lane(7, true);
    fan_in.await_lane(93, true);
    assert!(matches!(
        endpoint.wait_any(&[&fan_in], PATIENCE).unwrap(),
        WaitOutcome::Ready(mask) if mask.contains(0)
    ));
    let got = fan_in.try_recv_from(7).unwrap().unwrap();
    assert_eq!(got.value, Msg::new(7));
    assert_eq!(got.sender_pid, std::process::id());
    assert_eq!(fan_in.try_recv_from(7).unwrap(), None);
    // Lane 93's notification wakes the one listener of the fan-in.
    senders[93].send(&Msg::new(93)).unwrap();
    assert!(matches!(
        endpoint.wait_any(&[&fan_in], PATIENCE).unwrap(),
        WaitOutcome::Ready(_)
    ));
    assert_eq!(
        fan_in.try_recv_from(93).unwrap().unwrap().value,
        Msg::new(93)
    );
    assert_eq!(fan_in.stats().received, 2);
    assert_eq!(fan_in.lanes(), 100);
}

/// Kills the child on drop, so that a failed assertion leaves no process behind.
struct ChildGuard {
    child: Child,
}

impl ChildGuard {
    fn spawn(mode: &str, scope: &RunScope, role: &str, extra: &[(&str, &str)]) -> Self {
        let mut command = Command::new(std::env::current_exe().unwrap());
        command
            .args([
                "child_entry",
                "--exact",
                "--ignored",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("UAVBS_IPC_CHILD", mode)
            .env("UAVBS_IPC_RUN", scope.run_id())
            .env("UAVBS_IPC_ROLE", role)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        for (key, value) in extra {
            command.env(key, value);
        }
        Self {
            child: command.spawn().expect("spawn child"),
        }
    }

    fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    fn signal(&self, signal: i32) {
        // SAFETY: plain syscall on our own child, which has not been reaped yet.
        assert_eq!(unsafe { libc::kill(self.pid(), signal) }, 0);
    }

    fn wait_exit(&mut self) -> ExitStatus {
        let deadline = Instant::now() + PATIENCE;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            assert!(
                Instant::now() < deadline,
                "child {} did not exit",
                self.pid()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

const HEARTBEAT_CAPS: Capacity = Capacity {
    publishers: 4,
    subscribers: 4,
    nodes: 4,
    buffer: 16,
    history: 0,
};

/// Receives beats until one from `pid` arrives.
fn wait_for_beat_from(endpoint: &Endpoint, rx: &mut Receiver<Beat>, pid: i32) -> Beat {
    let deadline = Instant::now() + PATIENCE;
    while Instant::now() < deadline {
        if let Some(beat) = recv_within(endpoint, rx) {
            if beat.pid as i32 == pid {
                return beat;
            }
        }
    }
    panic!("no heartbeat from child {pid}");
}

#[test]
fn killed_child_is_reported_dead_and_the_survivors_keep_working() {
    let (scope, _cleanup) = fresh_scope();
    let parent = Endpoint::new(&scope, "parent").unwrap();
    let mut up = parent.subscriber::<Beat>("up", HEARTBEAT_CAPS).unwrap();
    let mut down = parent.publisher::<Beat>("down", HEARTBEAT_CAPS).unwrap();
    let mut down_local = parent.subscriber::<Beat>("down", HEARTBEAT_CAPS).unwrap();
    let victim_name = scope.node_name("victim").unwrap();

    let mut victim = ChildGuard::spawn("heartbeat", &scope, "victim", &[]);
    wait_for_beat_from(&parent, &mut up, victim.pid());
    assert!(parent.scan_peers().unwrap().alive.contains(&victim_name));
    // The victim also subscribes to "down": it is reached, and its full buffer must not matter.
    assert_eq!(down.send(&Beat { pid: 0, count: 0 }).unwrap(), 2);

    victim.signal(libc::SIGKILL);
    let status = victim.wait_exit();
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&status),
        Some(libc::SIGKILL)
    );

    let deadline = Instant::now() + PATIENCE;
    let dead = loop {
        let dead = parent.dead_peers().unwrap();
        if !dead.is_empty() || Instant::now() > deadline {
            break dead;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(dead, vec![victim_name.clone()]);
    let scan = parent.scan_peers().unwrap();
    assert_eq!(
        scan.alive,
        vec![parent.node_name().to_owned()],
        "cleaned up and gone"
    );
    assert!(scan.dead.is_empty(), "a dead node is reported once");

    // The cleanup told the listeners of the victim's channel.
    up.drain(|_| {}).unwrap();
    let deadline = Instant::now() + PATIENCE;
    while up.stats().peer_deaths == 0 && Instant::now() < deadline {
        let _ = parent.wait_any(&[&up], Duration::from_millis(100)).unwrap();
    }
    assert_eq!(up.stats().peer_deaths, 1);

    // The parent's own ports still work, and the dead subscriber is no longer counted.
    down_local.drain(|_| {}).unwrap();
    for count in 1..=10 {
        assert_eq!(down.send(&Beat { pid: 0, count }).unwrap(), 1);
    }
    let mut counts = Vec::new();
    down_local.drain(|beat| counts.push(beat.count)).unwrap();
    assert_eq!(counts, (1..=10).collect::<Vec<_>>());

    // A restart under the same name works without manual cleanup, and stops on SIGTERM.
    let mut restarted = ChildGuard::spawn("heartbeat", &scope, "victim", &[]);
    let beat = wait_for_beat_from(&parent, &mut up, restarted.pid());
    assert!(beat.count >= 1);
    assert_eq!(
        parent.scan_peers().unwrap().alive,
        vec![parent.node_name().to_owned(), victim_name.clone()]
    );
    restarted.signal(libc::SIGTERM);
    assert_eq!(
        restarted.wait_exit().code(),
        Some(EXIT_TERMINATED),
        "graceful stop on SIGTERM"
    );
    assert_eq!(
        parent.scan_peers().unwrap().alive,
        vec![parent.node_name().to_owned()],
        "graceful exit removes the node"
    );
    assert!(parent.dead_peers().unwrap().is_empty());
}

#[test]
fn termination_signals_end_every_kind_of_wait() {
    let (scope, _cleanup) = fresh_scope();
    let parent = Endpoint::new(&scope, "parent").unwrap();
    let mut up = parent.subscriber::<Beat>("up", HEARTBEAT_CAPS).unwrap();
    let cases = [
        ("event", libc::SIGINT),
        ("event", libc::SIGTERM),
        ("spin", libc::SIGTERM),
        ("sleep", libc::SIGINT),
    ];
    for (index, (wait, signal)) in cases.into_iter().enumerate() {
        let role = format!("waiter-{index}");
        let mut child = ChildGuard::spawn("wait", &scope, &role, &[("UAVBS_IPC_WAIT", wait)]);
        // The child sends its beat after creating its endpoint, i.e. after the handlers exist.
        wait_for_beat_from(&parent, &mut up, child.pid());
        child.signal(signal);
        let status = child.wait_exit();
        assert_eq!(
            status.code(),
            Some(EXIT_TERMINATED),
            "wait={wait} signal={signal}: {status:?}"
        );
    }
}

#[test]
fn run_files_are_owner_only_the_management_segment_included() {
    use std::os::unix::fs::PermissionsExt;
    let (scope, _cleanup) = fresh_scope();
    let endpoint = Endpoint::new(&scope, "perm").unwrap();
    let _rx = endpoint
        .subscriber::<Msg>("p", Capacity::all_to_all(1, 4))
        .unwrap();
    let _tx = endpoint
        .publisher::<Msg>("p", Capacity::all_to_all(1, 4))
        .unwrap();

    let prefix = scope.iceoryx_prefix();
    let mut files = Vec::new();
    collect_prefixed(std::path::Path::new("/dev/shm"), &prefix, &mut files);
    collect_prefixed(&uavbs::engine::ipc::private_root(), &prefix, &mut files);
    assert!(
        files.len() >= 5,
        "expected shm segments, sockets and static configs: {files:?}"
    );
    let mut world_accessible = Vec::new();
    for file in &files {
        let mode = std::fs::metadata(file).unwrap().permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            world_accessible.push(format!("{} {mode:o}", file.display()));
        }
    }
    assert!(world_accessible.is_empty(), "{world_accessible:?}");
    assert!(
        files
            .iter()
            .any(|f| f.to_string_lossy().ends_with(".global_mgmt")),
        "{files:?}"
    );
    let root = std::fs::metadata(uavbs::engine::ipc::private_root()).unwrap();
    assert_eq!(root.permissions().mode() & 0o777, 0o700);
}

fn collect_prefixed(dir: &std::path::Path, prefix: &str, out: &mut Vec<std::path::PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            collect_prefixed(&path, prefix, out);
        } else if entry.file_name().to_string_lossy().starts_with(prefix) {
            out.push(path);
        }
    }
}

#[test]
fn remove_leftovers_clears_a_killed_run() {
    let (scope, _cleanup) = fresh_scope();
    {
        let parent = Endpoint::new(&scope, "parent").unwrap();
        let mut up = parent.subscriber::<Beat>("up", HEARTBEAT_CAPS).unwrap();
        let victim = ChildGuard::spawn("heartbeat", &scope, "victim", &[]);
        wait_for_beat_from(&parent, &mut up, victim.pid());
        // Dropping the guard SIGKILLs the child; nobody cleans up after it.
    }
    let prefix = scope.iceoryx_prefix();
    let mut before = Vec::new();
    collect_prefixed(std::path::Path::new("/dev/shm"), &prefix, &mut before);
    collect_prefixed(&uavbs::engine::ipc::private_root(), &prefix, &mut before);
    assert!(
        !before.is_empty(),
        "a SIGKILLed process leaves files behind"
    );
    let removed = scope.remove_leftovers().unwrap();
    assert!(removed >= before.len(), "removed {removed} of {before:?}");
    let mut after = Vec::new();
    collect_prefixed(std::path::Path::new("/dev/shm"), &prefix, &mut after);
    collect_prefixed(&uavbs::engine::ipc::private_root(), &prefix, &mut after);
    assert!(after.is_empty(), "{after:?}");
    // The run's name can be used again from scratch.
    let again = Endpoint::new(&scope, "parent").unwrap();
    let mut rx = again.subscriber::<Beat>("up", HEARTBEAT_CAPS).unwrap();
    let mut tx = again.publisher::<Beat>("up", HEARTBEAT_CAPS).unwrap();
    assert_eq!(tx.send(&Beat { pid: 1, count: 2 }).unwrap(), 1);
    assert_eq!(rx.try_recv().unwrap(), Some(Beat { pid: 1, count: 2 }));
}

/// The child's side; does nothing unless started by a test above.
#[test]
#[ignore = "entry point of child processes"]
fn child_entry() {
    let Ok(mode) = std::env::var("UAVBS_IPC_CHILD") else {
        return;
    };
    let scope = RunScope::new(std::env::var("UAVBS_IPC_RUN").unwrap()).unwrap();
    let role = std::env::var("UAVBS_IPC_ROLE").unwrap();
    let pid = std::process::id();
    let outcome = match mode.as_str() {
        "heartbeat" => {
            let endpoint = Endpoint::new(&scope, &role).unwrap();
            let mut up = endpoint.publisher::<Beat>("up", HEARTBEAT_CAPS).unwrap();
            // Subscribed but never read: its buffer fills up.
            let _down = endpoint.subscriber::<Beat>("down", HEARTBEAT_CAPS).unwrap();
            let mut count = 0;
            loop {
                count += 1;
                up.send(&Beat { pid, count }).unwrap();
                match endpoint.wait_any(&[], Duration::from_millis(5)).unwrap() {
                    WaitOutcome::Terminated => break WaitOutcome::Terminated,
                    _ => continue,
                }
            }
        }
        "wait" => {
            let wait = std::env::var("UAVBS_IPC_WAIT").unwrap();
            let mode = if wait == "spin" {
                WaitMode::Spin
            } else {
                WaitMode::Event
            };
            let endpoint = Endpoint::with_wait_mode(&scope, &role, mode).unwrap();
            let idle = endpoint
                .subscriber::<Beat>(&format!("idle-{role}"), HEARTBEAT_CAPS)
                .unwrap();
            let mut up = endpoint.publisher::<Beat>("up", HEARTBEAT_CAPS).unwrap();
            // Repeat the beat until the parent's signal ends the wait, in case the first one
            // went out before the parent's subscriber connected.
            loop {
                up.send(&Beat { pid, count: 1 }).unwrap();
                let waitables: &[&dyn Waitable] = if wait == "sleep" { &[] } else { &[&idle] };
                match endpoint
                    .wait_any(waitables, Duration::from_millis(500))
                    .unwrap()
                {
                    WaitOutcome::Terminated => break WaitOutcome::Terminated,
                    WaitOutcome::Timeout => continue,
                    WaitOutcome::Ready(mask) => panic!("nobody sends on idle: {mask:?}"),
                }
            }
        }
        other => panic!("unknown child mode {other}"),
    };
    assert_eq!(outcome, WaitOutcome::Terminated);
    std::process::exit(EXIT_TERMINATED);
}
