//! iceoryx2 hop latency on this machine: a publisher thread stamps a message with a monotonic clock,
//! a subscriber thread busy-polls and records receive time minus send time.
//!
//! Also measures the same-thread cost of one send plus one receive (transport only, no wake-up or
//! scheduling), which is what a lockstep pipeline pays per hop.
//!
//! `cargo run --release -p sang-runtime --example ipc_latency [-- N]`

use hdrhistogram::Histogram;
use sang_runtime::ipc::IpcNode;
use sang_runtime::message::{Header, SafeCommand, Stamped};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn report(what: &str, got: u64, n: u64, hist: &Histogram<u64>) {
    println!(
        "{what} ({} B, {got} of {n} msgs): p50 {:.2} us, p99 {:.2} us, p99.9 {:.2} us, max {:.2} us",
        Stamped::<SafeCommand>::SIZE,
        hist.value_at_quantile(0.5) as f64 / 1e3,
        hist.value_at_quantile(0.99) as f64 / 1e3,
        hist.value_at_quantile(0.999) as f64 / 1e3,
        hist.max() as f64 / 1e3,
    );
}

fn same_thread(n: u64, topic: &str) -> Result<(), Box<dyn std::error::Error>> {
    let node = IpcNode::new("sang-bench-st")?;
    let publisher = node.publisher::<SafeCommand>(topic)?;
    let subscriber = node.subscriber::<SafeCommand>(topic)?;
    let mut hist = Histogram::<u64>::new_with_bounds(1, 10_000_000, 3)?;
    let mut msg = Stamped::<SafeCommand>::default();
    let mut got = 0;
    for k in 0..n {
        let t0 = Instant::now();
        publisher.send(&Stamped::new(Header::valid(k, 0), SafeCommand::default()))?;
        if subscriber.receive_into(&mut msg)? {
            got += 1;
        }
        hist.saturating_record((t0.elapsed().as_nanos() as u64).max(1));
    }
    report("iceoryx2 send+receive, same thread", got, n, &hist);
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(100_000);
    let topic = format!("sang/bench/{}/hop", std::process::id());
    same_thread(n, &format!("{topic}-st"))?;
    let epoch = Instant::now();
    let ready = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));

    let sub_topic = topic.clone();
    let sub_ready = ready.clone();
    let sub_done = done.clone();
    let receiver = std::thread::spawn(move || -> Result<(Histogram<u64>, u64), String> {
        let node = IpcNode::new("sang-bench-sub").map_err(|e| e.to_string())?;
        let sub = node.subscriber::<SafeCommand>(&sub_topic).map_err(|e| e.to_string())?;
        let mut hist = Histogram::<u64>::new_with_bounds(1, 10_000_000, 3).map_err(|e| e.to_string())?;
        let mut msg = Stamped::<SafeCommand>::default();
        sub_ready.store(true, Ordering::Release);
        let mut got = 0;
        // Samples the subscriber queue dropped while this thread was descheduled are not waited for.
        loop {
            if sub.receive_into(&mut msg).map_err(|e| e.to_string())? {
                let now = epoch.elapsed().as_nanos() as u64;
                hist.saturating_record(now.saturating_sub(msg.header.t_source_ns).max(1));
                got += 1;
            } else if sub_done.load(Ordering::Acquire) {
                return Ok((hist, got));
            }
        }
    });

    let node = IpcNode::new("sang-bench-pub")?;
    let publisher = node.publisher::<SafeCommand>(&topic)?;
    while !ready.load(Ordering::Acquire) {
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(10));
    for k in 0..n {
        let mut h = Header::valid(k, 0);
        h.t_source_ns = epoch.elapsed().as_nanos() as u64;
        publisher.send(&Stamped::new(h, SafeCommand::default()))?;
        // Pace sends so that each hop is measured on its own, not behind a queue.
        let until = Instant::now() + Duration::from_micros(20);
        while Instant::now() < until {
            std::hint::spin_loop();
        }
    }
    std::thread::sleep(Duration::from_millis(10));
    done.store(true, Ordering::Release);
    let (hist, got) = receiver.join().map_err(|_| "subscriber thread panicked")??;
    report("iceoryx2 hop, thread to thread (busy-poll)", got, n, &hist);
    Ok(())
}
