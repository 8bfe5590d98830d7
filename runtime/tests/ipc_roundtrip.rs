//! One message type over iceoryx2 shared memory, publisher and subscriber in one process.

use sang_runtime::ipc::IpcNode;
use sang_runtime::message::{status, Header, LidarScan, Stamped, VelocityCommand};

fn unique(topic: &str) -> String {
    format!("sang/test/{}/{topic}", std::process::id())
}

#[test]
fn velocity_command_round_trips_bit_for_bit() {
    let node = IpcNode::new("sang-test-ipc").unwrap();
    let topic = unique("cmd_vel");
    let publisher = node.publisher::<VelocityCommand>(&topic).unwrap();
    let subscriber = node.subscriber::<VelocityCommand>(&topic).unwrap();

    let mut got = Stamped::<VelocityCommand>::default();
    assert!(!subscriber.receive_into(&mut got).unwrap(), "nothing sent yet");

    for k in 0..10_u64 {
        let mut h = Header::valid(k, k * 100_000_000);
        h.flags |= status::GROUND_TRUTH;
        let msg = Stamped::new(h, VelocityCommand { v: 0.1 * k as f32, w: -0.05, flags: 3, reserved: 0 });
        assert_eq!(publisher.send(&msg).unwrap(), 1);
        assert!(subscriber.receive_into(&mut got).unwrap());
        assert_eq!(got.as_bytes(), msg.as_bytes());
    }
}

#[test]
fn large_scan_is_written_in_place_and_latest_wins() {
    let node = IpcNode::new("sang-test-ipc-scan").unwrap();
    let topic = unique("scan");
    let publisher = node.publisher::<LidarScan>(&topic).unwrap();
    let subscriber = node.subscriber::<LidarScan>(&topic).unwrap();
    for k in 0..3_u64 {
        publisher
            .send_with(|m| {
                m.header = Header::valid(k, 0);
                m.payload.set_ranges(&[k as f32; 1081]);
            })
            .unwrap();
    }
    let mut got = Stamped::<LidarScan>::default();
    assert!(subscriber.receive_latest(&mut got).unwrap() >= 1);
    assert_eq!(got.header.cycle, 2);
    assert_eq!(got.payload.ranges(), &[2.0_f32; 1081][..]);
}

#[test]
fn a_wake_up_reaches_every_listener_and_none_times_out() {
    use sang_runtime::ipc::Woken;
    use std::time::Duration;
    let name = unique("wake");
    let a = IpcNode::new("sang-test-wake-a").unwrap();
    let b = IpcNode::new("sang-test-wake-b").unwrap();
    let wa = a.wake(&name).unwrap();
    let wb = b.wake(&name).unwrap();
    // Nothing notified: the wait ends by its timeout.
    assert_eq!(wb.wait(&b, Duration::from_millis(20)).unwrap(), Woken::Timeout);
    // A notification sent before the wait is pending, not lost; one wait consumes it.
    wa.notify().unwrap();
    assert_eq!(wb.wait(&b, Duration::from_secs(10)).unwrap(), Woken::Event);
    assert_eq!(wb.wait(&b, Duration::from_millis(20)).unwrap(), Woken::Timeout);
    // The notifier's own listener is woken too.
    assert_eq!(wa.wait(&a, Duration::from_secs(10)).unwrap(), Woken::Event);
    // A waiting listener wakes for a notification from another thread (a long timeout: a missed
    // wake-up would show as Timeout).
    let t = std::thread::spawn(move || {
        let c = IpcNode::new("sang-test-wake-c").unwrap();
        let wc = c.wake(&name).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        wc.notify().unwrap();
    });
    assert_eq!(wb.wait(&b, Duration::from_secs(30)).unwrap(), Woken::Event);
    t.join().unwrap();
}

#[test]
fn nodes_are_listed_by_name_while_they_live() {
    let prefix = format!("sang-test-list-{}", std::process::id());
    assert_eq!(sang_runtime::ipc::nodes_named(&prefix).unwrap(), (0, 0));
    let node = IpcNode::new(&format!("{prefix}-a")).unwrap();
    assert_eq!(sang_runtime::ipc::nodes_named(&prefix).unwrap(), (1, 0));
    drop(node);
    assert_eq!(sang_runtime::ipc::nodes_named(&prefix).unwrap(), (0, 0));
}
