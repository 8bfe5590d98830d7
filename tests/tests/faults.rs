//! The fault-injection suite, in simulated time (deterministic): every fault of
//! [`FaultKind::ALL`] injected at a seeded random cycle of a seeded episode, while both wheels are
//! commanded to move; the time from the fault to the first CAN frame pair that commands target
//! velocity 0 to both drives (and after which none is non-zero) is read back from the candump log
//! and must be within 300 ms of simulated time; no logged target may exceed the limits and no
//! governor output may be non-finite. The recording and the candump log stay readable.

mod common;

use common::temp_dir;
use sang_drivers::can::candump::parse_line;
use sang_runtime::message::{Stamped, WatchdogStatus};
use sang_runtime::topics::idx;
use sang_runtime::watchdog::TripCause;
use sang_stack::faults::{cruise_policy, run_fault, FaultKind, FaultRun, STOP_BOUND_MS};

/// Seeded runs per fault in which the wheels were moving at the fault.
const RUNS_PER_FAULT: usize = 100;
/// Seeds tried per fault to find that many (an episode can start facing an obstacle and never move).
const MAX_SEEDS: u64 = 3 * RUNS_PER_FAULT as u64;

fn suite(fault: FaultKind) -> Vec<FaultRun> {
    let policy = cruise_policy().unwrap();
    let mut moving = Vec::new();
    for seed in 0..MAX_SEEDS {
        let r = run_fault(&policy, fault, seed, None).unwrap();
        assert!(r.violations.is_empty(), "{} seed {seed}: {:?}", fault.name(), r.violations);
        assert!(r.rpdo_frames > 0, "{} seed {seed}: no RPDO1 in the log", fault.name());
        if r.moving_before {
            moving.push(r);
            if moving.len() == RUNS_PER_FAULT {
                break;
            }
        }
    }
    assert_eq!(moving.len(), RUNS_PER_FAULT, "{}: too few runs with moving wheels", fault.name());
    moving
}

/// Runs the suite of `fault`, checks every run stopped in time (with one of the `expect`ed
/// watchdog causes, if any), and returns the runs.
fn assert_stops(fault: FaultKind, expect: &[TripCause]) -> Vec<FaultRun> {
    let runs = suite(fault);
    for r in &runs {
        let ms = r.stop_ms.unwrap_or_else(|| panic!("{} seed {}: never stopped", fault.name(), r.seed));
        assert!(ms <= STOP_BOUND_MS, "{} seed {}: stopped {ms} ms after the fault", fault.name(), r.seed);
        if !expect.is_empty() {
            assert!(
                r.trip.is_some_and(|t| expect.contains(&t)),
                "{} seed {}: watchdog cause {:?}, expected one of {expect:?}",
                fault.name(),
                r.seed,
                r.trip
            );
        }
    }
    // Different seeds inject at different cycles.
    let first = runs[0].fault_cycle;
    assert!(
        runs.iter().any(|r| r.fault_cycle != first),
        "{}: every injection at cycle {first}",
        fault.name()
    );
    runs
}

#[test]
fn planner_dead() {
    assert_stops(FaultKind::PlannerDead, &[TripCause::StageSilent]);
}

#[test]
fn perception_hung() {
    assert_stops(FaultKind::PerceptionHung, &[TripCause::StageSilent]);
}

#[test]
fn sensor_dropout() {
    assert_stops(FaultKind::SensorDropout, &[TripCause::StaleSensor, TripCause::StageSilent]);
}

#[test]
fn nan_command() {
    assert_stops(FaultKind::NanCommand, &[TripCause::BadCommand]);
}

#[test]
fn corrupted_frames() {
    assert_stops(FaultKind::CorruptedFrames, &[TripCause::DriveHeartbeatLost]);
}

#[test]
fn dropped_frames() {
    assert_stops(FaultKind::DroppedFrames, &[TripCause::DriveHeartbeatLost]);
}

#[test]
fn heartbeat_lost() {
    assert_stops(FaultKind::HeartbeatLost, &[TripCause::DriveHeartbeatLost]);
}

#[test]
fn drive_fault() {
    assert_stops(FaultKind::DriveFault, &[TripCause::DriveFault]);
}

#[test]
fn bus_off() {
    assert_stops(FaultKind::BusOff, &[TripCause::DriveHeartbeatLost]);
}

#[test]
fn silent_drive() {
    // Heartbeats go on, so neither the heartbeat consumer nor the watchdog sees anything: the
    // master's TPDO freshness check stops the base, in the first cycle after the drive missed a
    // SYNC (the fault comes between cycles, so that is the cycle after next: one period later).
    let runs = assert_stops(FaultKind::SilentDrive, &[]);
    let max = runs.iter().filter_map(|r| r.stop_ms).fold(0.0f64, f64::max);
    assert!(max <= 100.0, "silent drive: stopped up to {max} ms after the fault, more than one cycle");
}

#[test]
fn executor_overrun() {
    assert_stops(FaultKind::ExecutorOverrun, &[TripCause::DeadlineMisses]);
}

#[test]
fn watchdog_dead() {
    // Nothing trips (the watchdog is gone): the base driver's own command timeout stops the wheels.
    assert_stops(FaultKind::WatchdogDead, &[]);
}

#[test]
fn an_out_of_range_command_is_clamped_to_the_limits_never_passed_on() {
    // `suite` asserts that no logged target exceeds the limits; the robot may go on (clamped).
    let runs = suite(FaultKind::OutOfRangeCommand);
    assert!(runs.iter().all(|r| r.trip.is_none()), "a finite command is clamped, not a trip");
}

#[test]
fn a_fault_run_is_deterministic() {
    let policy = cruise_policy().unwrap();
    for fault in [FaultKind::HeartbeatLost, FaultKind::ExecutorOverrun, FaultKind::PlannerDead] {
        let a = run_fault(&policy, fault, 7, None).unwrap();
        let b = run_fault(&policy, fault, 7, None).unwrap();
        assert_eq!((a.fault_cycle, a.stop_ms, a.trip), (b.fault_cycle, b.stop_ms, b.trip));
    }
}

#[test]
fn the_recording_stays_readable_and_shows_the_trip() {
    let scratch = temp_dir("faults-record");
    let dir = scratch.path().to_path_buf();
    let policy = cruise_policy().unwrap();
    for fault in [FaultKind::PlannerDead, FaultKind::DriveFault, FaultKind::SensorDropout] {
        let path = dir.join(format!("{}.mcap", fault.name()));
        let r = run_fault(&policy, fault, 3, Some(&path)).unwrap();
        let cycles = r.recorded_cycles.unwrap();
        let run = sang_stack::replay::load(&path).unwrap();
        assert_eq!(run.cycles.len(), cycles);
        let wd = |k: usize| {
            let bytes = run.cycles[k].msgs[idx::WATCHDOG].as_ref().expect("WATCHDOG recorded every cycle");
            Stamped::<WatchdogStatus>::from_bytes(bytes).unwrap().payload
        };
        assert_eq!(wd(r.fault_cycle as usize - 1).tripped, 0, "{}: healthy before the fault", fault.name());
        if fault == FaultKind::PlannerDead {
            // A dead planner publishes nothing: every cycle up to the fault is complete and readable.
            assert_eq!(cycles as u64, r.fault_cycle, "{}", fault.name());
        } else {
            assert!(cycles as u64 > r.fault_cycle + 3, "{}: {cycles} cycles recorded", fault.name());
            let last = wd(cycles - 1);
            assert_eq!(last.tripped, 1, "{}", fault.name());
            assert_eq!(Some(last.cause), r.trip.map(|t| t as u32));
        }
    }
}

#[test]
fn the_candump_parser_reads_every_line_the_base_logs() {
    // `run_fault` parses the whole log (an unparsable line is an error); here the log is also
    // checked to hold heartbeats, SYNCs and both drives' RPDO1 and TPDO1.
    let policy = cruise_policy().unwrap();
    let scenario = sang_stack::robot::scenario("synthetic").unwrap();
    let (mut stack, _) = sang_stack::Stack::simulated(
        &scenario,
        1,
        &policy,
        sang_stack::GroupsMethod::Ahc,
        sang_stack::PeopleSource::GroundTruth,
    )
    .unwrap();
    let log = sang_stack::faults::SharedLog::default();
    stack.base_mut().set_candump(Some(sang_drivers::can::CandumpWriter::new(
        sang_drivers::stage::CandumpSink(Box::new(log.clone())),
        "vcan0",
    )));
    let specs = sang_stack::graph::stage_specs("sim", sang_stack::PeopleSource::GroundTruth);
    let mut exec = sang_runtime::executor::LockstepExecutor::new(
        sang_stack::executor_config(&specs),
        sang_stack::faults::FakeClock::default(),
    )
    .unwrap();
    exec.run(&mut *stack, 20);
    let text = log.text();
    let ids: std::collections::BTreeSet<u32> =
        text.lines().map(|l| parse_line(l).unwrap().frame.id()).collect();
    for id in [0x080, 0x181, 0x182, 0x201, 0x202, 0x701, 0x702] {
        assert!(ids.contains(&id), "no frame {id:#x} in the log: {ids:x?}");
    }
}
