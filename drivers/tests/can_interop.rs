//! An independent CANopen stack on the other end of the wire: python's `canopen` (over python-can's
//! `socketcand` interface) connected to the project's bus through the socketcand server on loopback
//! (`sang_drivers::can::bus_socketcand`), driven by `tools/python/canopen_peer.py`.
//!
//! - the project's master boots and drives two `canopen.LocalNode` drives built from the simulated
//!   drive's EDS; the peer records every SDO write and every RPDO, checked against the DCF, the EDS
//!   and the commands sent;
//! - `canopen`'s `BaseNode402` configures the project's simulated drive over SDO, takes it to
//!   Operation Enabled and runs it through PDOs;
//! - `canopen`'s EDS parser reads the project's EDS, and its dictionary is the one the simulated
//!   drive serves.
//!
//! Both sides run in lockstep on simulated time (barrier frames, see the peer's docstring): no
//! wall-clock threshold decides a result; the waits only bound a broken run. The tests skip, with a
//! message, only when python-can or canopen is not installed (`pip install -r
//! tools/python/requirements.txt`); `SANG_PYTHON` names the interpreter (default `python3`). The
//! candump logs of both runs are written next to the test binary and, with `SANG_WRITE_FIXTURES=1`,
//! to `drivers/tests/fixtures/can/` (see `can_fixtures.rs`).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use sang_drivers::can::boot::BootPhase;
use sang_drivers::can::bus_socketcand::{SocketcandError, SocketcandListener, SocketcandServer};
use sang_drivers::can::drive_od::{self, DefaultValue, Mapping};
use sang_drivers::can::eds::{DeviceConfig, Eds};
use sang_drivers::can::master::{LEFT, RIGHT};
use sang_drivers::can::{
    BaseCommand, BaseConfig, BaseDriver, CanBus, CanFrame, CandumpWriter, MemBus, SimDrive, SimDriveConfig,
};

const BARRIER: u16 = 0x7F0;
const ECHO: u32 = 0x7F1;
const DONE: u16 = 0x7F2;
/// Bounds a broken run (a peer that never answers); never decides a passing result.
const FAIL_AFTER: Duration = Duration::from_secs(30);
const CYCLE: Duration = Duration::from_millis(100);

fn manifest() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}
fn eds_path() -> PathBuf {
    manifest().join("eds/sang_sim_drive.eds")
}
fn peer_script() -> PathBuf {
    manifest().join("../tools/python/canopen_peer.py")
}
fn python() -> String {
    std::env::var("SANG_PYTHON").unwrap_or_else(|_| "python3".into())
}

/// True if python-can and canopen import; otherwise prints why the test is skipped.
fn have_python_canopen(test: &str) -> bool {
    let ok = Command::new(python())
        .args(["-c", "import can, canopen"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ok {
        eprintln!(
            "SKIPPED {test}: python-can / canopen not importable by {} (pip install -r tools/python/requirements.txt)",
            python()
        );
    }
    ok
}

fn spawn_peer(args: &[&str]) -> Child {
    Command::new(python())
        .arg(peer_script())
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python starts")
}

fn finish(child: Child) {
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "peer failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn frame(id: u16) -> CanFrame {
    CanFrame::new(id, &[]).unwrap()
}

/// Writes the candump log `name` next to the test binary and, with `SANG_WRITE_FIXTURES=1`, as
/// the fixture; otherwise the run (lockstep, so deterministic) must equal the committed fixture.
pub fn keep_log(name: &str, text: &str) {
    std::fs::write(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name), text).unwrap();
    let fixture = manifest().join("tests/fixtures/can").join(name);
    if std::env::var("SANG_WRITE_FIXTURES").is_ok_and(|v| v == "1") {
        std::fs::create_dir_all(fixture.parent().unwrap()).unwrap();
        std::fs::write(&fixture, text).unwrap();
    } else {
        let committed = std::fs::read_to_string(&fixture).unwrap_or_default();
        assert!(
            committed == text,
            "{} differs from this run's log (SANG_WRITE_FIXTURES=1 rewrites it)",
            fixture.display()
        );
    }
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn the_master_boots_and_drives_two_python_canopen_local_nodes() {
    if !have_python_canopen("the_master_boots_and_drives_two_python_canopen_local_nodes") {
        return;
    }
    let report = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("canopen_peer_drive.json");
    let listener = SocketcandListener::bind().unwrap();
    let port = listener.port().unwrap().to_string();
    let eds = eds_path();
    let child = spawn_peer(&[
        "drive",
        "--port",
        &port,
        "--eds",
        eds.to_str().unwrap(),
        "--nodes",
        "1,2",
        "--report",
        report.to_str().unwrap(),
    ]);
    let mut server: SocketcandServer = listener.accept(FAIL_AFTER).unwrap();
    server.pump_until(|f| f.id() == ECHO, "ready", FAIL_AFTER).unwrap();

    let cfg = BaseConfig::default();
    let mut master = BaseDriver::new(cfg).unwrap();
    let mut log = CandumpWriter::new(Vec::new(), "can0");
    let script = |k: usize, started_at: Option<usize>| -> Option<BaseCommand> {
        let Some(s) = started_at else { return Some(BaseCommand::default()) };
        match k - s {
            0..=14 => Some(BaseCommand { v: 0.4, w: 0.1 }),
            15..=24 => Some(BaseCommand { v: -0.2, w: 0.3 }),
            _ => None,
        }
    };
    let mut started_at = None;
    let mut sent = Vec::new(); // (cycle, [target left, right], fresh command)
    for k in 0..90 {
        let now = CYCLE * k as u32;
        server.set_time(now);
        log.set_time(now);
        let cmd = script(k, started_at);
        let s = master.process(now, cmd, &mut log.wrap(&mut server));
        if started_at.is_none() && master.started() {
            started_at = Some(k);
        }
        if master.started() {
            sent.push((k, [s.drives[LEFT].target_velocity, s.drives[RIGHT].target_velocity], cmd));
        }
        server.barrier(&frame(BARRIER), ECHO, FAIL_AFTER).unwrap();
        if started_at.is_some_and(|s| k > s + 30) {
            break;
        }
    }
    server.send(&frame(DONE)).unwrap();
    server.wait_closed(FAIL_AFTER).unwrap();
    finish(child);

    let s = master.state();
    for side in [LEFT, RIGHT] {
        let b = master.boot(side);
        assert_eq!(b.phase(), BootPhase::Ready, "{:?}", b.error());
        assert_eq!(b.identity(), (drive_od::DEVICE_TYPE, drive_od::VENDOR_ID, drive_od::PRODUCT_CODE));
    }
    assert!(s.odom.x > 0.2, "the base drove the python drives: {:?}", s.odom);
    let r = json(&report);
    let text = String::from_utf8(log.writer().clone()).unwrap();
    keep_log("interop_master_to_canopen_localnode.log", &text);

    let eds = Eds::load(&eds_path()).unwrap();
    for (side, node) in [(LEFT, 1u8), (RIGHT, 2u8)] {
        let peer = &r[node.to_string()];
        assert_eq!(peer["nmt"], "OPERATIONAL");
        assert_eq!(peer["resets"], 1, "one NMT reset communication at boot");
        // Every SDO write the peer saw is the DCF's, in the DCF's order, and each is to an object
        // the EDS says may be written, with its data type's length.
        let want = DeviceConfig::sim_drive(node).unwrap();
        let got: Vec<(u16, u8, String)> = peer["writes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| {
                (w[0].as_u64().unwrap() as u16, w[1].as_u64().unwrap() as u8, w[2].as_str().unwrap().into())
            })
            .collect();
        let expected: Vec<(u16, u8, String)> = want
            .writes
            .iter()
            .map(|w| {
                let (b, n) = w.bytes();
                (w.index, w.sub, b[..n].iter().map(|x| format!("{x:02x}")).collect())
            })
            .collect();
        assert_eq!(got, expected, "node {node}");
        for (index, sub, data) in &got {
            let o = eds.object(*index, *sub).unwrap();
            assert!(o.writable(), "{index:04x}:{sub}");
            assert_eq!(Some(data.len() / 2), o.size(), "{index:04x}:{sub}");
        }
        // Every RPDO the peer took over is one the master sent, in order; with a fresh command the
        // target is the kinematics' within one increment.
        let rpdos: Vec<(u16, i32)> = peer["rpdos"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| {
                let b: Vec<u8> = (0..6)
                    .map(|i| u8::from_str_radix(&h.as_str().unwrap()[2 * i..2 * i + 2], 16).unwrap())
                    .collect();
                (u16::from_le_bytes([b[0], b[1]]), i32::from_le_bytes([b[2], b[3], b[4], b[5]]))
            })
            .collect();
        let ours: Vec<i32> = sent.iter().map(|(_, t, _)| t[side]).collect();
        assert_eq!(rpdos.iter().map(|r| r.1).collect::<Vec<_>>(), ours, "node {node}");
        let mut moving = 0;
        for ((_, t, cmd), (cw, _)) in sent.iter().zip(&rpdos) {
            if let Some(c) = cmd {
                if t[side] != 0 {
                    moving += 1;
                    assert_eq!(*cw, 0x000F, "moving only when enabled");
                    let want = cfg.wheel_targets(c.v, c.w).0[side];
                    assert!((t[side] - want).abs() <= 1, "{} vs {want}", t[side]);
                }
            }
        }
        assert!(moving >= 20, "node {node} was driven: {moving} cycles");
        assert_eq!(*ours.last().unwrap(), 0, "stopped by the command timeout");
        assert!(peer["heartbeats"].as_u64().unwrap() > 20);
    }
}

#[test]
fn python_canopen_base_node_402_configures_and_runs_the_simulated_drive() {
    if !have_python_canopen("python_canopen_base_node_402_configures_and_runs_the_simulated_drive") {
        return;
    }
    let report = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("canopen_peer_master.json");
    let listener = SocketcandListener::bind().unwrap();
    let port = listener.port().unwrap().to_string();
    let eds = eds_path();
    let child = spawn_peer(&[
        "master",
        "--port",
        &port,
        "--eds",
        eds.to_str().unwrap(),
        "--node",
        "1",
        "--target",
        "50000",
        "--report",
        report.to_str().unwrap(),
    ]);
    let mut server = listener.accept(FAIL_AFTER).unwrap();
    // The drive on port 1 of an in-memory bus; port 0 bridges to the TCP peer.
    let mut bus = MemBus::new(2, 256);
    let mut drive = SimDrive::new(SimDriveConfig::new(1));
    let mut log = CandumpWriter::new(Vec::new(), "can0");
    let mut t = Duration::ZERO;
    let tick = Duration::from_millis(10);
    // The log records the drive's endpoint: the peer's frames as they reach the drive and the
    // drive's frames as they leave it.
    let forward = |bus: &mut MemBus, server: &mut SocketcandServer, log: &mut CandumpWriter<Vec<u8>>| {
        while let Some(f) = bus.port(0).try_recv().unwrap() {
            log.log(&f);
            server.send(&f).unwrap();
        }
    };
    loop {
        // Frames from the peer; each is handled at the current simulated time, a barrier runs the
        // drive for one 100 ms cycle in 10 ms ticks.
        let next = match server.try_recv().unwrap() {
            Some(f) => Ok(f),
            None => server.pump_until(|_| true, "a frame", FAIL_AFTER),
        };
        match next {
            Ok(f) if f.id() == u32::from(BARRIER) => {
                for _ in 0..10 {
                    drive.process(t, &mut bus.port(1));
                    log.set_time(t);
                    server.set_time(t);
                    forward(&mut bus, &mut server, &mut log);
                    t += tick;
                }
                server.send(&frame(ECHO as u16)).unwrap();
            }
            Ok(f) => {
                log.set_time(t);
                log.log(&f);
                bus.port(0).send(&f).unwrap();
                drive.process(t, &mut bus.port(1));
                forward(&mut bus, &mut server, &mut log);
            }
            Err(SocketcandError::Closed) => break,
            Err(e) => panic!("{e}"),
        }
    }
    finish(child);
    let text = String::from_utf8(log.writer().clone()).unwrap();
    keep_log("interop_canopen_base_node_402_to_sim_drive.log", &text);
    let r = json(&report);
    assert_eq!(r["nmt_after_reset"], "PRE-OPERATIONAL");
    assert_eq!(r["device_type"], drive_od::DEVICE_TYPE);
    assert_eq!(r["vendor_id"], drive_od::VENDOR_ID);
    assert_eq!(r["product_code"], drive_od::PRODUCT_CODE);
    assert_eq!(r["device_name"], "sang simulated drive");
    assert_eq!(r["aborts"]["mode 1"], 0x0609_0030, "profile position is not supported");
    assert_eq!(r["aborts"]["statusword"], 0x0601_0002, "read only");
    assert_eq!(r["aborts"]["mapping while valid"], 0x0800_0022);
    assert_eq!(r["defaults"]["rpdo1"], serde_json::json!(["0x6040"]));
    assert_eq!(r["defaults"]["tpdo2_enabled"], false);
    assert_eq!(r["read_back"]["tpdo1"], serde_json::json!(["0x6041", "0x606c"]));
    assert_eq!(r["read_back"]["rpdo1"], serde_json::json!(["0x6040", "0x60ff"]));
    assert_eq!(r["read_back"]["tpdo2"], serde_json::json!(["0x6064"]));
    assert_eq!(r["read_back"]["mode"], 3);
    assert_eq!(r["enabled"], "OPERATION ENABLED");
    let od = drive.dictionary();
    assert_eq!(od.get(0x1017, 0), 20);
    assert_eq!(od.get(0x6060, 0), 3);
    let cycles = r["cycles"].as_array().unwrap();
    let run: Vec<&serde_json::Value> = cycles.iter().filter(|c| c["target"] == 50000).collect();
    assert_eq!(run.len(), 8);
    assert!(run.iter().all(|c| c["state"] == "OPERATION ENABLED"));
    let last = run.last().unwrap();
    assert_eq!(last["velocity"], 50000, "the drive reached the target: {last}");
    assert_ne!(last["statusword"].as_u64().unwrap() & 0x0400, 0, "target reached");
    assert!(last["position"].as_i64().unwrap() > 0);
    let stop = cycles.last().unwrap();
    assert_eq!(stop["state"], "QUICK STOP ACTIVE", "{stop}");
    assert_eq!(stop["velocity"], 0);
    assert_eq!(drive.velocity(), 0.0);
}

#[test]
fn python_canopen_reads_the_eds_as_the_dictionary_the_simulated_drive_serves() {
    if !have_python_canopen("python_canopen_reads_the_eds_as_the_dictionary_the_simulated_drive_serves") {
        return;
    }
    let node = 7u8;
    let out = Command::new(python())
        .arg(peer_script())
        .args(["od", "--eds", eds_path().to_str().unwrap(), "--node", &node.to_string()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rows: Vec<serde_json::Value> =
        String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let objects = sang_drivers::can::drive_sim::dictionary_objects();
    assert_eq!(rows.len(), objects.len());
    let od = drive_od::SimDictionary::new(node);
    for o in objects {
        let row = rows
            .iter()
            .find(|r| r["index"] == o.index && r["sub"] == o.sub)
            .unwrap_or_else(|| panic!("{:04X}sub{} not in canopen's dictionary", o.index, o.sub));
        let at = format!("{:04X}sub{}", o.index, o.sub);
        assert_eq!(row["name"], o.name, "{at}");
        assert_eq!(row["data_type"], o.dtype.code(), "{at}");
        assert_eq!(row["access"], o.access.eds(), "{at}");
        assert_eq!(row["pdo"], o.mapping != Mapping::No, "{at}");
        match o.default {
            DefaultValue::Text(t) => assert_eq!(row["default"], t, "{at}"),
            _ => {
                let v = row["default"].as_i64().unwrap_or_else(|| panic!("{at}: {row}"));
                let bits = 8 * o.dtype.size() as u32;
                let mask = if bits == 32 { u64::from(u32::MAX) } else { (1u64 << bits) - 1 };
                assert_eq!(
                    v as u64 & mask,
                    u64::from(od.get(o.index, o.sub)),
                    "{at}: $NODEID resolved as the drive does"
                );
            }
        }
    }
}
