//! The base driver against two simulated CiA 402 drives on the in-memory bus, in lockstep simulated
//! time: enable sequence, kinematics and odometry, the command timeout measured from the candump log,
//! heartbeat loss, over-current, corrupted and unknown frames, bus-off.
//!
//! The rig ticks every 10 ms; the drives run every tick, the master every 100 ms (the 10 Hz loop).
//! The candump log records the master's endpoint, i.e. every frame on the bus.

use std::time::Duration;

mod common;
use common::Rig;

use proptest::prelude::*;
use sang_drivers::can::candump::parse_line;
use sang_drivers::can::canopen::{self, Service, EMCY_OVER_CURRENT};
use sang_drivers::can::cia402::{State, CW_QUICK_STOP};
use sang_drivers::can::master::{
    CanError, LEFT, RIGHT, STOP_BUS_OFF, STOP_COMMAND_TIMEOUT, STOP_DRIVE_FAULT, STOP_HEARTBEAT_LOST,
    STOP_NOT_ENABLED,
};
use sang_drivers::can::{BaseCommand, BaseConfig, BaseDriver, CanBus, CanFrame, MemBus, StopCause};

const CYCLE: Duration = Duration::from_millis(100);
/// Cycles from power-on to both drives in Operation Enabled at most: the boot's 25 SDO transfers
/// (one per cycle), the boot-up wait and the three-step enable sequence, with a few to spare.
const BOOT_AND_ENABLE_CYCLES: usize = 35;

impl Rig {
    /// From power-on: the boot over SDO (one exchange per drive per cycle), NMT start and the
    /// enable sequence, standing still; returns the cycles it took.
    fn enable(&mut self) -> usize {
        for k in 1..=BOOT_AND_ENABLE_CYCLES {
            self.cycle(Some(BaseCommand::default()));
            if self.drives.iter().all(|d| d.state() == State::OperationEnabled) && self.last.stop_flags == 0 {
                return k;
            }
        }
        panic!("not enabled after {BOOT_AND_ENABLE_CYCLES} cycles: {:?}", self.last);
    }
}

fn rpdos(text: &str, node: u8) -> Vec<(Duration, u16, i32)> {
    text.lines()
        .map(|l| parse_line(l).unwrap())
        .filter(|e| canopen::classify(e.frame.id()) == Service::Rpdo1(node))
        .map(|e| {
            let p = canopen::decode_rpdo1(&e.frame).unwrap();
            (e.time, p.controlword, p.target_velocity)
        })
        .collect()
}

fn cmd(v: f32, w: f32) -> Option<BaseCommand> {
    Some(BaseCommand { v, w })
}

#[test]
fn enable_sequence_from_power_on_to_operation_enabled() {
    let mut rig = Rig::new(BaseConfig::default());
    let cycles = rig.enable();
    assert!(cycles > 25, "the boot's 25 SDO transfers take a cycle each: {cycles}");
    assert!(rig.drives.iter().all(|d| d.nmt_state() == canopen::NmtState::Operational));
    let s = rig.last;
    assert_eq!(s.stop_flags, 0, "{s:?}");
    assert!(s.drives.iter().all(|d| d.state == State::OperationEnabled && d.alive));

    // The log shows boot-up, NMT start, then shutdown -> switch on -> enable operation per drive.
    let text = rig.log_text();
    let lines: Vec<_> = text.lines().map(|l| parse_line(l).unwrap()).collect();
    for node in [1u8, 2] {
        let pos = |pred: &dyn Fn(&CanFrame) -> bool| lines.iter().position(|e| pred(&e.frame));
        let boot = pos(&|f| f.id() == 0x700 + u32::from(node) && f.data() == [0x00]).unwrap();
        let start = pos(&|f| f.id() == 0 && f.data() == [0x01, node]).unwrap();
        assert!(boot < start);
        let cws: Vec<u16> = rpdos(&text, node).iter().map(|r| r.1).collect();
        let first = |cw| cws.iter().position(|&c| c == cw).unwrap();
        assert!(first(0x0006) < first(0x0007) && first(0x0007) < first(0x000F), "{cws:04x?}");
    }
    assert!(text.contains(" 080#\n"), "SYNC is produced");
}

#[test]
fn wheel_targets_follow_the_kinematics() {
    let cfg = BaseConfig { invert_right: true, ..BaseConfig::default() };
    let k = cfg.counts_per_metre();
    assert!((k / (20.0 * 4096.0 / (std::f64::consts::TAU * 0.1)) - 1.0).abs() < 1e-6);
    let (t, limited) = cfg.wheel_targets(0.5, 0.4);
    assert!(!limited);
    assert_eq!(t[LEFT], ((0.5 - 0.4 * 0.25) * k).round() as i32);
    assert_eq!(t[RIGHT], -((0.5 + 0.4 * 0.25) * k).round() as i32);
    let (t, limited) = cfg.wheel_targets(3.0, 0.0);
    assert!(limited);
    assert_eq!(t[LEFT], (1.5 * k).round() as i32);
    assert_eq!(cfg.wheel_targets(f32::NAN, 0.0).0, [0, 0]);
}

#[test]
fn drive_straight_reaches_the_drives_and_odometry_integrates() {
    let cfg = BaseConfig::default();
    let k = cfg.counts_per_metre();
    let mut rig = Rig::new(cfg);
    rig.enable();
    let s = rig.run(30, cmd(0.5, 0.0));
    let expect = (0.5 * k).round() as i32;
    assert_eq!(s.drives[LEFT].target_velocity, expect);
    assert_eq!(s.drives[RIGHT].target_velocity, expect);
    assert_eq!(rig.drives[LEFT].target_velocity(), expect);
    assert!((rig.drives[LEFT].velocity() - f64::from(expect)).abs() < 1.0);
    assert!((s.odom.v - 0.5).abs() < 1e-3, "{:?}", s.odom);
    assert!(s.odom.w.abs() < 1e-4);
    // Odometry lags the drives by one feedback cycle; compare with the positions they reported.
    let reported = f64::from(s.drives[LEFT].position_actual) / k;
    assert!((f64::from(s.odom.x) - reported).abs() < 1e-3, "{} vs {reported}", s.odom.x);
    assert!(s.odom.x > 1.0 && s.odom.y.abs() < 1e-4 && s.odom.heading.abs() < 1e-5, "{:?}", s.odom);
}

#[test]
fn turn_in_place_and_mirrored_mounting() {
    let cfg = BaseConfig { invert_left: true, ..BaseConfig::default() };
    let k = cfg.counts_per_metre();
    let mut rig = Rig::new(cfg);
    rig.enable();
    let s = rig.run(20, cmd(0.0, 1.0));
    let wheel = (0.25 * k).round() as i32;
    // Left wheel backwards, drive mounted mirrored: positive counts.
    assert_eq!(s.drives[LEFT].target_velocity, wheel);
    assert_eq!(s.drives[RIGHT].target_velocity, wheel);
    assert!((s.odom.w - 1.0).abs() < 1e-3, "{:?}", s.odom);
    assert!(s.odom.v.abs() < 1e-4);
    assert!(s.odom.x.abs() < 1e-4 && s.odom.y.abs() < 1e-4, "{:?}", s.odom);
    let dl = -f64::from(s.drives[LEFT].position_actual) / k;
    let dr = f64::from(s.drives[RIGHT].position_actual) / k;
    let heading = (dr - dl) / 0.5;
    let wrapped = (heading + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    assert!(heading > 1.0);
    assert!((f64::from(s.odom.heading) - wrapped).abs() < 1e-3, "{} vs {wrapped}", s.odom.heading);
}

/// The first time at or after `from` when the log shows both drives commanded to zero with quick stop.
fn first_zero_stop(text: &str, from: Duration) -> Option<Duration> {
    let l = rpdos(text, 1);
    let r = rpdos(text, 2);
    l.iter()
        .filter(|(t, cw, v)| *t >= from && *cw == CW_QUICK_STOP && *v == 0)
        .find(|(t, _, _)| r.iter().any(|(tr, cw, v)| tr == t && *cw == CW_QUICK_STOP && *v == 0))
        .map(|x| x.0)
}

#[test]
fn command_timeout_stops_both_drives_within_250_ms_plus_one_cycle() {
    let mut rig = Rig::new(BaseConfig::default());
    rig.enable();
    rig.run(10, cmd(0.6, 0.2));
    let last_cmd = rig.now();
    rig.cycle(cmd(0.6, 0.2));
    // The planner dies: no more commands.
    for _ in 0..3 {
        rig.cycle(None);
    }
    let s = rig.last;
    assert_ne!(s.stop_flags & STOP_COMMAND_TIMEOUT, 0);
    assert_eq!(rig.master.cause(), Some(StopCause::CommandTimeout));
    let text = rig.log_text();
    let stop = first_zero_stop(&text, last_cmd).expect("a zero command in the log");
    let latency = stop - last_cmd;
    assert!(latency <= Duration::from_millis(250) + CYCLE, "{latency:?}");
    assert!(latency >= Duration::from_millis(250), "not before the timeout: {latency:?}");
    // Until then the drives were commanded to move.
    let moving = rpdos(&text, 1).iter().filter(|r| r.0 > last_cmd && r.0 < stop).all(|r| r.2 != 0);
    assert!(moving);
    rig.run(5, None);
    assert!(rig.drives.iter().all(|d| d.state() == State::QuickStopActive && d.velocity() == 0.0));
    // Fresh commands resume motion (the driver's timeout does not latch; the watchdog's does).
    rig.run(4, cmd(0.3, 0.0));
    assert_eq!(rig.last.stop_flags, 0);
    assert!(rig.drives.iter().all(|d| d.state() == State::OperationEnabled && d.velocity() > 0.0));
}

#[test]
fn non_finite_commands_are_rejected_and_do_not_refresh_the_timeout() {
    let mut rig = Rig::new(BaseConfig::default());
    rig.enable();
    rig.run(3, cmd(0.4, 0.0));
    let s = rig.run(4, cmd(f32::NAN, 0.0));
    assert_ne!(s.stop_flags & STOP_COMMAND_TIMEOUT, 0);
    assert_eq!(s.counters.rejected_commands, 4);
    assert_eq!(s.drives[LEFT].target_velocity, 0);
    rig.cycle(cmd(f32::INFINITY, 0.0));
    assert_eq!(rig.last.counters.rejected_commands, 5);
}

#[test]
fn heartbeat_loss_stops_latches_and_reports_the_node() {
    let mut rig = Rig::new(BaseConfig::default());
    rig.enable();
    rig.run(5, cmd(0.5, 0.0));
    let t0 = rig.now();
    rig.drives[RIGHT].set_heartbeat_loss(true);
    let mut stopped_at = None;
    for _ in 0..6 {
        let s = rig.cycle(cmd(0.5, 0.0));
        if stopped_at.is_none() && s.stop_flags & STOP_HEARTBEAT_LOST != 0 {
            stopped_at = Some(rig.now() - CYCLE);
            assert_eq!(s.drives[LEFT].target_velocity, 0);
            assert_eq!(s.drives[RIGHT].target_velocity, 0);
            assert_eq!(s.drives[LEFT].controlword, CW_QUICK_STOP);
        }
    }
    let stopped_at = stopped_at.expect("heartbeat loss detected");
    // The master reads the heartbeats once a cycle: the first cycle that finds none from the
    // right drive (its last one read at most one cycle before t0) is past the 50 ms timeout.
    assert!(stopped_at - t0 <= CYCLE, "{:?}", stopped_at - t0);
    assert_eq!(rig.master.cause(), Some(StopCause::HeartbeatLost { node: 2 }));
    assert_eq!(first_zero_stop(&rig.log_text(), t0), Some(stopped_at));
    // Latched: heartbeats coming back do not restart the base by themselves.
    rig.drives[RIGHT].set_heartbeat_loss(false);
    let s = rig.run(5, cmd(0.5, 0.0));
    assert_ne!(s.stop_flags & STOP_HEARTBEAT_LOST, 0);
    rig.master.request_reset();
    let s = rig.run(5, cmd(0.5, 0.0));
    assert_eq!(s.stop_flags, 0, "{s:?}");
    assert_eq!(rig.master.cause(), None);
}

#[test]
fn over_current_emcy_stops_and_fault_reset_recovers() {
    let mut rig = Rig::new(BaseConfig::default());
    rig.enable();
    rig.run(5, cmd(0.5, 0.0));
    rig.drives[LEFT].inject_over_current();
    let s = rig.run(2, cmd(0.5, 0.0));
    assert_ne!(s.stop_flags & STOP_DRIVE_FAULT, 0);
    assert_eq!(s.drives[LEFT].target_velocity, 0);
    assert_eq!(s.drives[RIGHT].target_velocity, 0);
    assert_eq!(s.drives[RIGHT].controlword, CW_QUICK_STOP);
    assert_eq!(
        rig.master.cause(),
        Some(StopCause::DriveFault { node: 1, code: EMCY_OVER_CURRENT, register: 0x03 })
    );
    assert_eq!(s.drives[LEFT].last_emcy.code, EMCY_OVER_CURRENT);
    assert_eq!(s.counters.emcy_frames, 1);
    rig.run(3, cmd(0.5, 0.0));
    assert_eq!(rig.drives[LEFT].state(), State::Fault);
    assert_eq!(rig.drives[RIGHT].state(), State::QuickStopActive);
    assert_ne!(rig.last.stop_flags & STOP_DRIVE_FAULT, 0, "latched");

    rig.master.request_reset();
    let s = rig.run(10, cmd(0.5, 0.0));
    assert_eq!(s.stop_flags, 0, "{s:?}");
    assert!(rig.drives.iter().all(|d| d.state() == State::OperationEnabled));
    assert_eq!(s.drives[LEFT].last_emcy.code, 0, "error reset EMCY after the fault reset");
}

#[test]
fn corrupted_and_unknown_frames_are_counted_not_fatal() {
    let mut rig = Rig::new(BaseConfig::default());
    rig.enable();
    for d in rig.drives.iter_mut() {
        d.set_corrupt_probability(0.05);
        d.set_drop_probability(0.02);
    }
    let foreign = [
        CanFrame::new(0x123, &[1, 2, 3]).unwrap(),
        CanFrame::new_extended(0x18FF_0001, &[9; 8]).unwrap(),
        CanFrame::new_remote(0x181, 6).unwrap(),
        CanFrame::new(0x185, &[0; 6]).unwrap(), // TPDO1 of a node we do not drive
        CanFrame::new(0x181, &[0x01, 0x00, 0, 0, 0, 0]).unwrap(), // undefined statusword
        CanFrame::new(0x701, &[]).unwrap(),     // empty heartbeat
    ];
    for i in 0..200 {
        let f = foreign[i % foreign.len()];
        rig.bus.port(3).send(&f).unwrap();
        rig.cycle(cmd(0.3, 0.1));
        if rig.last.stopped() {
            // A corrupted heartbeat or statusword, or a lost TPDO1 (stale for a cycle), may stop
            // the base; the cause is reported, or the drives are re-enabling after a stop that
            // cleared by itself; reset.
            let recovering = rig.last.stop_flags == STOP_NOT_ENABLED;
            assert!(recovering || rig.master.cause().is_some(), "{:?}", rig.last);
            rig.master.request_reset();
        }
    }
    let c = rig.last.counters;
    assert!(c.unknown_frames >= 200 / 6 * 4, "{c:?}");
    assert!(c.malformed_frames >= 200 / 6 * 2, "{c:?}");
    let corrupted: u64 = rig.drives.iter().map(|d| d.stats().corrupted).sum();
    assert!(corrupted > 10);
    let e = rig.master.last_error().expect("a counted error is kept");
    assert!(
        matches!(e, CanError::Unknown(_) | CanError::Malformed(_) | CanError::BadStatusword { .. }),
        "{e}"
    );
    assert_eq!(CanError::Unknown(0x123).to_string(), "unknown frame, id 0x123");
    // Still driving after the noise stops.
    for d in rig.drives.iter_mut() {
        d.set_corrupt_probability(0.0);
        d.set_drop_probability(0.0);
    }
    rig.master.request_reset();
    let s = rig.run(6, cmd(0.3, 0.0));
    assert_eq!(s.stop_flags, 0, "{s:?}");
}

#[test]
fn bus_off_is_reported_and_the_drives_stop_on_their_own() {
    let mut rig = Rig::new(BaseConfig::default());
    rig.enable();
    rig.run(5, cmd(0.5, 0.0));
    rig.bus.set_bus_off(true);
    let s = rig.cycle(cmd(0.5, 0.0));
    assert_ne!(s.stop_flags & STOP_BUS_OFF, 0);
    assert_eq!(rig.master.cause(), Some(StopCause::BusOff));
    assert_eq!(s.counters.bus_off_events, 1);
    assert!(s.counters.tx_errors > 0);
    // The drives hear nothing: their communication-loss reaction quick-stops them.
    rig.run(8, cmd(0.5, 0.0));
    assert!(rig.drives.iter().all(|d| d.state() == State::QuickStopActive && d.velocity() == 0.0));
    assert_eq!(rig.last.counters.bus_off_events, 1, "counted once per event");
    rig.bus.set_bus_off(false);
    rig.master.request_reset();
    let s = rig.run(6, cmd(0.5, 0.0));
    assert_eq!(s.stop_flags, 0, "{s:?}");
}

#[test]
fn a_drive_going_bus_off_shows_as_heartbeat_loss() {
    let mut rig = Rig::new(BaseConfig::default());
    rig.enable();
    rig.drives[LEFT].set_bus_off(true);
    rig.run(5, cmd(0.5, 0.0));
    assert_eq!(rig.master.cause(), Some(StopCause::HeartbeatLost { node: 1 }));
}

#[test]
fn candump_log_is_written_and_decoded_by_python_can() {
    let mut rig = Rig::new(BaseConfig::default());
    rig.enable();
    rig.run(5, cmd(0.5, -0.3));
    rig.run(4, None);
    let text = rig.log_text();
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let path = dir.join("can_base_drive.log");
    std::fs::write(&path, &text).unwrap();
    let expected = rpdos(&text, 1).len() + rpdos(&text, 2).len();
    assert!(expected > 20);

    // tools/python/candump_decode.py reads it with python-can where python-can is installed.
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/python/candump_decode.py");
    let have_can = std::process::Command::new("python3")
        .args(["-c", "import can"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !have_can {
        eprintln!("python-can not installed; skipping the python decode of {}", path.display());
        return;
    }
    let out = std::process::Command::new("python3")
        .arg(&script)
        .arg(&path)
        .args(["--nodes", "1,2", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8(out.stdout).unwrap();
    let rows: Vec<&str> = stdout.lines().filter(|l| l.starts_with('{')).collect();
    assert_eq!(rows.len(), expected, "{stdout}");
    // Compare every decoded target velocity with the Rust parse.
    let mut rust: Vec<String> = Vec::new();
    for e in text.lines().map(|l| parse_line(l).unwrap()) {
        if let Service::Rpdo1(n) = canopen::classify(e.frame.id()) {
            let p = canopen::decode_rpdo1(&e.frame).unwrap();
            rust.push(format!("{n}:{}:{}", p.controlword, p.target_velocity));
        }
    }
    let py: Vec<String> = rows
        .iter()
        .map(|r| {
            let field = |k: &str| {
                let i = r.find(&format!("\"{k}\": ")).unwrap() + k.len() + 4;
                r[i..].split([',', '}']).next().unwrap().trim().to_string()
            };
            format!("{}:{}:{}", field("node"), field("controlword"), field("target_velocity"))
        })
        .collect();
    assert_eq!(py, rust);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Arbitrary frames never panic the master, and every one is counted or understood.
    #[test]
    fn arbitrary_frames_never_panic_the_master(frames in proptest::collection::vec((0u32..0x800, proptest::collection::vec(any::<u8>(), 0..=8), any::<bool>()), 1..200)) {
        let mut bus = MemBus::new(2, 256);
        let mut master = BaseDriver::new(BaseConfig::default()).unwrap();
        for (i, chunk) in frames.chunks(20).enumerate() {
            for (id, data, ext) in chunk {
                let f = if *ext { CanFrame::new_extended(*id, data) } else { CanFrame::new(*id as u16, data) }.unwrap();
                bus.port(1).send(&f).unwrap();
            }
            let s = master.process(CYCLE * i as u32, Some(BaseCommand { v: 0.2, w: 0.0 }), &mut bus.port(0));
            prop_assert!(s.counters.rx_frames <= frames.len() as u64);
            let lim = (1.5 * BaseConfig::default().counts_per_metre()).round() as i32 + 1;
            prop_assert!(s.drives.iter().all(|d| d.target_velocity.abs() <= lim));
        }
    }
}
