//! A boot that fails across two processes, as `base.bus = "ipc"` runs the base: the CANopen master
//! in a `sang-node base`, the simulated drives in a `sang-node drives`, over the shared-memory CAN
//! bus, the left drive's DCF named by the robot configuration. The drive's side refuses the boot:
//! its SDO server aborts a write to an object it does not have; its identity is not the one the DCF
//! is for; it answers no SDO; it is not a CiA 402 drive; it never sends its boot-up message (the
//! last three played by the drives node, `--drive-boot-fault`). The master's node ends with an
//! error that names the node (and the object and abort code where there is one); its candump log
//! holds not one RPDO, SYNC or NMT start; the drives node, ended, reports that neither drive
//! received an RPDO.

use std::path::Path;
use std::process::{Command, Output, Stdio};

use sang_drivers::can::candump::parse_line;
use sang_drivers::can::eds::BASE_DRIVE_DCF;

/// What the two nodes said and what went over the bus.
struct Boot {
    master: Output,
    drives: String,
    log: String,
}

/// Boots the base of `robot.toml` (beside it: `bad.dcf` = `dcf`) split over two `sang-node`
/// processes, to the master's end; the drives node gets `drive_args` too.
fn boot_split(name: &str, dcf: &str, drive_args: &[&str]) -> Boot {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("bad.dcf"), dcf).unwrap();
    let config = dir.path().join("robot.toml");
    std::fs::write(&config, "[base]\nbus = \"ipc\"\n\n[base.left]\ndcf = \"bad.dcf\"\n").unwrap();
    let log = dir.path().join("can.log");
    let prefix = format!("sang-boot-{name}-{}", std::process::id());
    let bus = format!("{prefix}-can");
    let node = |stage: &str| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_sang-node"));
        c.args([stage, "--prefix", &prefix, "--policy", sang_stack::robot::BUILT_IN_POLICY])
            .args(["--people", "ground-truth", "--can-bus", &bus])
            .arg("--config")
            .arg(&config)
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        c
    };
    let drives = node("drives").args(drive_args).spawn().unwrap();
    let master = node("base").arg("--candump").arg(&log).output().unwrap();
    // The drives node waits for a boot cycle that never comes; SIGTERM ends it cleanly.
    // SAFETY: kill(2) on our own child's pid.
    let rc = unsafe { libc::kill(drives.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(rc, 0);
    let drives = drives.wait_with_output().unwrap();
    Boot {
        master,
        drives: String::from_utf8_lossy(&drives.stderr).into_owned(),
        log: std::fs::read_to_string(Path::new(&log)).unwrap_or_default(),
    }
}

/// The boot went wrong before any motion: SDOs to both drives on the bus, no NMT start, no SYNC,
/// no RPDO; neither drive received an RPDO.
fn assert_wheels_never_commanded(b: &Boot) {
    let frames: Vec<_> = b.log.lines().map(|l| parse_line(l).unwrap().frame).collect();
    assert!(frames.iter().any(|f| (0x601..=0x602).contains(&f.id())), "no SDO request:\n{}", b.log);
    for node in [1, 2] {
        assert!(
            b.drives.contains(&format!("node {node}: "))
                && !b.drives.contains(&format!("node {node}: 0 SDO")),
            "{}",
            b.drives
        );
    }
    assert_no_motion(b);
}

/// No NMT start, SYNC or RPDO on the bus; neither drive received an RPDO.
fn assert_no_motion(b: &Boot) {
    let frames: Vec<_> = b.log.lines().map(|l| parse_line(l).unwrap().frame).collect();
    let commanded: Vec<_> = frames
        .iter()
        .filter(|f| {
            let nmt_start = f.id() == 0 && f.data().first() == Some(&0x01);
            nmt_start || f.id() == 0x080 || (0x201..=0x202).contains(&f.id())
        })
        .collect();
    assert!(commanded.is_empty(), "NMT start, SYNC or RPDO after a failed boot: {commanded:?}\n{}", b.log);
    assert_eq!(b.drives.matches(" 0 RPDOs (0 with a non-zero velocity)").count(), 2, "{}", b.drives);
}

#[test]
fn a_drive_that_aborts_an_sdo_of_its_dcf_stops_the_boot_naming_node_object_and_abort_code() {
    let dcf = format!(
        "{BASE_DRIVE_DCF}\n[2001]\nParameterName=Vendor tuning (the simulated drive has no such object)\n\
         ObjectType=0x7\nDataType=0x0007\nAccessType=rw\nDefaultValue=0\nParameterValue=5\nPDOMapping=0\n"
    );
    let b = boot_split("abort", &dcf, &[]);
    assert_master_failed(
        &b,
        &[
            "the base did not boot",
            "node 1: SDO write of 0x2001:00 aborted by the drive: 0x06020000",
            "no wheel was commanded",
        ],
    );
    assert_wheels_never_commanded(&b);
}

#[test]
fn a_drive_that_is_not_the_one_its_dcf_describes_is_never_configured_nor_commanded() {
    let dcf = BASE_DRIVE_DCF.replace("ProductNumber=0x00000402", "ProductNumber=0x00000403");
    assert_ne!(dcf, BASE_DRIVE_DCF);
    let b = boot_split("identity", &dcf, &[]);
    assert_master_failed(
        &b,
        &[
            "node 1: identity 0x1018 reports vendor",
            "the description is for vendor 0x00534e47 product 0x00000403",
        ],
    );
    // Identity is read before anything is written: the left drive got no SDO write at all.
    assert!(b.drives.contains("node 1: 0 SDO writes"), "{}", b.drives);
    assert_no_motion(&b);
}

/// The master's node ended with exit code 1 and an error holding every one of `parts`.
fn assert_master_failed(b: &Boot, parts: &[&str]) {
    let err = String::from_utf8_lossy(&b.master.stderr);
    assert_eq!(b.master.status.code(), Some(1), "{err}");
    for part in parts {
        assert!(err.contains(part), "{part:?} not in:\n{err}");
    }
}

/// The master's node failed the boot with an error holding every one of `parts`, the left drive
/// got no SDO write, and no wheel moved.
fn assert_refused(b: &Boot, parts: &[&str]) {
    assert_master_failed(b, &[&["the base did not boot"][..], parts, &["no wheel was commanded"]].concat());
    assert!(b.drives.contains("node 1: 0 SDO writes"), "{}", b.drives);
    assert_no_motion(b);
}

#[test]
fn a_drive_that_answers_no_sdo_times_the_boot_out_and_is_never_commanded() {
    let b = boot_split("sdo-timeout", BASE_DRIVE_DCF, &["--drive-boot-fault", "sdo-timeout"]);
    assert_refused(&b, &["node 1: SDO read of 0x1000:00 timed out after", "without an answer"]);
}

#[test]
fn a_drive_that_is_not_cia_402_is_never_configured_nor_commanded() {
    let b = boot_split("device-type", BASE_DRIVE_DCF, &["--drive-boot-fault", "wrong-device-type"]);
    assert_refused(&b, &["node 1: device type 0x1000 = 0x00010191, profile 401, not CiA 402"]);
}

#[test]
fn a_drive_that_never_boots_up_fails_the_boot_naming_it() {
    let b = boot_split("no-boot-up", BASE_DRIVE_DCF, &["--drive-boot-fault", "no-boot-up"]);
    assert_refused(&b, &["node 1: no boot-up message within"]);
}
