use std::time::{Duration, Instant};
use iceoryx2::prelude::*;
use uavbs::engine::ipc::*;
fn main() {
    let scope = RunScope::fresh();
    let ep = Endpoint::new(&scope, "s").unwrap();
    let rx = ep.subscriber::<u64>("x", Capacity::all_to_all(1, 4)).unwrap();
    let n = 20000;
    let t = Instant::now();
    for _ in 0..n { let _ = ep.wait_any(&[&rx], Duration::ZERO).unwrap(); }
    println!("wait_any(ZERO) no data: {:?}/call", t.elapsed() / n);
    let t = Instant::now();
    for _ in 0..n { let _ = ep.termination_requested(); }
    println!("termination probe: {:?}/call", t.elapsed() / n);
    let t = Instant::now();
    for _ in 0..n { let _ = rx.has_pending(); }
    println!("has_pending: {:?}/call", t.elapsed() / n);
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let ev = node.service_builder(&"scratch/ev".try_into().unwrap()).event().open_or_create().unwrap();
    let l = ev.listener_builder().create().unwrap();
    let ws = WaitSetBuilder::new().create::<ipc::Service>().unwrap();
    let t = Instant::now();
    for _ in 0..n { let g = ws.attach_notification(&l).unwrap(); drop(g); }
    println!("attach+detach: {:?}/pair", t.elapsed() / n);
    let g = ws.attach_notification(&l).unwrap();
    let t = Instant::now();
    for _ in 0..n { let _ = ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, Duration::from_nanos(1)); }
    println!("waitset wait 1ns timeout (rounds to 1ms?): {:?}/call", t.elapsed() / n);
    drop(g);
    let t = Instant::now();
    for _ in 0..n { let _ = l.try_wait(|_| {}); }
    println!("listener try_wait empty: {:?}/call", t.elapsed() / n);
    let _ = scope.remove_leftovers();
}
