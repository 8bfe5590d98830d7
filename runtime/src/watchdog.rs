//! The watchdog: sees every stage's health each cycle and owns the commanded stop.
//!
//! It trips on any of: a sensor or people message older than [`WatchdogConfig::max_input_age`]
//! cycles (or marked FAULT / NO_DATA for that long), a stage missing its deadline
//! [`WatchdogConfig::max_consecutive_overruns`] cycles in a row, a stage that has not completed a
//! cycle for more than [`WatchdogConfig::max_silent_cycles`] (a dead or hung process, or a sensor
//! source that delivers nothing: the executors fill [`StageHealth::last_cycle`] from the last
//! usable output of the stage, so a silent sensor trips this way before its data is stale),
//! a drive whose heartbeat was lost, a drive in fault, a CAN bus-off, or a non-finite command that
//! the governor had to reject (a broken planner). A trip is latched: the status says
//! "stop" until [`Watchdog::request_reset`] is called *and* the cause has cleared. The first cause
//! is kept and reported ([`TripCause`], and the stage for stage causes) until the reset.
//!
//! The watchdog only commands; the base driver's own command timeout is the independent second
//! path that stops the wheels when the watchdog itself dies.

use crate::message::{status, Header, Stamped, WatchdogStatus, MAX_STAGES};
use crate::stage::{Cycle, Lifecycle, Stage, StageError};

/// Why the watchdog stopped the robot (the code in [`WatchdogStatus::cause`]).
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TripCause {
    /// No sensor data for too long.
    StaleSensor = 1,
    /// No people estimate for too long.
    StalePeople = 2,
    /// A stage missed its deadline too many cycles in a row.
    DeadlineMisses = 3,
    /// A stage completed no cycle for too long (dead or hung).
    StageSilent = 4,
    /// A drive's heartbeat was lost.
    DriveHeartbeatLost = 5,
    /// A drive reported a fault.
    DriveFault = 6,
    /// The governor had to reject a non-finite command: the planner is broken.
    BadCommand = 7,
    /// The CAN bus is (or was) off.
    BusOff = 8,
}

impl TripCause {
    /// Every cause, in code order.
    pub const ALL: [TripCause; 8] = [
        Self::StaleSensor,
        Self::StalePeople,
        Self::DeadlineMisses,
        Self::StageSilent,
        Self::DriveHeartbeatLost,
        Self::DriveFault,
        Self::BadCommand,
        Self::BusOff,
    ];

    /// The cause with this code (`None` for 0 and unknown codes).
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|c| *c as u32 == code)
    }

    /// A short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::StaleSensor => "stale sensor",
            Self::StalePeople => "stale people",
            Self::DeadlineMisses => "repeated deadline misses",
            Self::StageSilent => "stage dead or hung",
            Self::DriveHeartbeatLost => "drive heartbeat lost",
            Self::DriveFault => "drive fault",
            Self::BadCommand => "non-finite command",
            Self::BusOff => "CAN bus off",
        }
    }
}

/// Thresholds, in cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WatchdogConfig {
    /// Sensor and people inputs may be at most this many cycles old (DESIGN: 2).
    pub max_input_age: u64,
    /// Consecutive cycles with a deadline overrun of one stage before tripping. 2: on 10 Hz cycles
    /// three late cycles before the trip would already be the whole 300 ms stop bound.
    pub max_consecutive_overruns: u32,
    /// Cycles in a row a stage may go without completing one; one more and it counts as dead or
    /// hung. 1: a stage that misses two cycles in a row trips. A fault that strikes just after a
    /// stage published shows only from the next cycle on, so on 10 Hz cycles a stop within 300 ms
    /// of the fault (the wall-clock bound) leaves room for one missed cycle and no more.
    pub max_silent_cycles: u64,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        Self { max_input_age: 2, max_consecutive_overruns: 2, max_silent_cycles: 1 }
    }
}

/// One stage's health as the executor saw it this cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StageHealth {
    /// Last cycle the stage completed (`None`: none yet).
    pub last_cycle: Option<u64>,
    /// It overran its deadline this cycle.
    pub overran: bool,
    /// It returned an error this cycle.
    pub errored: bool,
}

/// What the watchdog reads each cycle (fixed size, `Copy`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WatchdogInput {
    /// Header of the newest sensor message the perception side consumed.
    pub sensor: Header,
    /// Header of the newest people message the groups/policy side consumed.
    pub people: Header,
    /// Stages watched (the first `stage_count` of `stages`).
    pub stage_count: usize,
    /// Health per stage, in executor order.
    pub stages: [StageHealth; MAX_STAGES],
    /// A drive's heartbeat is lost (from the base driver's state).
    pub drive_heartbeat_lost: bool,
    /// A drive is in fault (from the base driver's state).
    pub drive_fault: bool,
    /// The CAN bus is or was off (from the base driver's state).
    pub bus_off: bool,
    /// This cycle's command reaching the governor was not finite (the governor's flag).
    pub command_rejected: bool,
}

impl Default for WatchdogInput {
    fn default() -> Self {
        Self {
            sensor: Header::default(),
            people: Header::default(),
            stage_count: 0,
            stages: [StageHealth::default(); MAX_STAGES],
            drive_heartbeat_lost: false,
            drive_fault: false,
            bus_off: false,
            command_rejected: false,
        }
    }
}

/// The watchdog stage. Built once; `process` allocates nothing.
#[derive(Debug, Clone)]
pub struct Watchdog {
    config: WatchdogConfig,
    last_good_sensor: u64,
    last_good_people: u64,
    consecutive_overruns: [u32; MAX_STAGES],
    overruns: [u32; MAX_STAGES],
    errors: [u32; MAX_STAGES],
    latched: Option<(TripCause, u32, u64)>,
    reset_requested: bool,
    trips: u64,
}

/// Headers that carry data a consumer may use.
fn usable(h: &Header) -> bool {
    h.flags & status::VALID != 0 && h.flags & (status::FAULT | status::NO_DATA) == 0
}

impl Watchdog {
    /// A watchdog with `config`; the run is taken to start at cycle 0, so missing inputs trip it
    /// `max_input_age` cycles in.
    pub fn new(config: WatchdogConfig) -> Self {
        Self {
            config,
            last_good_sensor: 0,
            last_good_people: 0,
            consecutive_overruns: [0; MAX_STAGES],
            overruns: [0; MAX_STAGES],
            errors: [0; MAX_STAGES],
            latched: None,
            reset_requested: false,
            trips: 0,
        }
    }

    /// Asks to clear the latched stop; it clears at the next cycle whose inputs show no cause.
    pub fn request_reset(&mut self) {
        self.reset_requested = true;
    }

    /// The latched cause, the stage (`u32::MAX` when not stage-specific) and the cycle it tripped.
    pub fn tripped(&self) -> Option<(TripCause, u32, u64)> {
        self.latched
    }

    /// Times the watchdog has tripped since it was built.
    pub fn trips(&self) -> u64 {
        self.trips
    }

    /// The first cause present in this cycle's input, if any, with its stage.
    fn cause_now(&mut self, k: u64, input: &WatchdogInput) -> Option<(TripCause, u32)> {
        if usable(&input.sensor) {
            self.last_good_sensor = self.last_good_sensor.max(input.sensor.cycle);
        }
        if usable(&input.people) {
            self.last_good_people = self.last_good_people.max(input.people.cycle);
        }
        let n = input.stage_count.min(MAX_STAGES);
        let mut stage_cause = None;
        for (i, h) in input.stages[..n].iter().enumerate() {
            if h.overran {
                self.overruns[i] = self.overruns[i].saturating_add(1);
                self.consecutive_overruns[i] = self.consecutive_overruns[i].saturating_add(1);
            } else {
                self.consecutive_overruns[i] = 0;
            }
            if h.errored {
                self.errors[i] = self.errors[i].saturating_add(1);
            }
            let silent = k.saturating_sub(h.last_cycle.unwrap_or(0)) > self.config.max_silent_cycles;
            if stage_cause.is_none() {
                if silent {
                    stage_cause = Some((TripCause::StageSilent, i as u32));
                } else if self.consecutive_overruns[i] >= self.config.max_consecutive_overruns {
                    stage_cause = Some((TripCause::DeadlineMisses, i as u32));
                }
            }
        }
        if input.bus_off {
            return Some((TripCause::BusOff, u32::MAX));
        }
        if input.drive_fault {
            return Some((TripCause::DriveFault, u32::MAX));
        }
        if input.drive_heartbeat_lost {
            return Some((TripCause::DriveHeartbeatLost, u32::MAX));
        }
        if stage_cause.is_some() {
            return stage_cause;
        }
        if input.command_rejected {
            return Some((TripCause::BadCommand, u32::MAX));
        }
        if k.saturating_sub(self.last_good_sensor) > self.config.max_input_age {
            return Some((TripCause::StaleSensor, u32::MAX));
        }
        if k.saturating_sub(self.last_good_people) > self.config.max_input_age {
            return Some((TripCause::StalePeople, u32::MAX));
        }
        None
    }

    /// One cycle: updates the latch from `input` and returns whether a stop is commanded.
    pub fn check(&mut self, cycle: Cycle, input: &WatchdogInput) -> bool {
        let now = self.cause_now(cycle.k, input);
        if self.reset_requested && now.is_none() {
            self.latched = None;
            self.reset_requested = false;
        }
        if self.latched.is_none() {
            if let Some((cause, stage)) = now {
                self.latched = Some((cause, stage, cycle.k));
                self.trips += 1;
            }
        }
        self.latched.is_some()
    }

    /// Writes this cycle's status (after [`Watchdog::check`]).
    pub fn write_status(&self, cycle: Cycle, input: &WatchdogInput, out: &mut Stamped<WatchdogStatus>) {
        let n = input.stage_count.min(MAX_STAGES);
        let p = &mut out.payload;
        p.stage_count = n as u32;
        (p.tripped, p.cause, p.trip_stage) = match self.latched {
            Some((cause, stage, _)) => (1, cause as u32, stage),
            None => (0, 0, u32::MAX),
        };
        for i in 0..MAX_STAGES {
            p.last_cycle[i] = if i < n { input.stages[i].last_cycle.unwrap_or(0) } else { 0 };
            p.overruns[i] = if i < n { self.overruns[i] } else { 0 };
            p.errors[i] = if i < n { self.errors[i] } else { 0 };
        }
        out.header = cycle.header();
    }
}

impl Lifecycle for Watchdog {
    /// [`Watchdog::request_reset`]: the latched stop clears in the next cycle that shows no cause.
    fn reset(&mut self) {
        self.request_reset();
    }
}

impl Stage for Watchdog {
    type Input = WatchdogInput;
    type Output = Stamped<WatchdogStatus>;

    fn name(&self) -> &'static str {
        "watchdog"
    }

    fn process(
        &mut self,
        cycle: Cycle,
        input: &WatchdogInput,
        output: &mut Stamped<WatchdogStatus>,
    ) -> Result<(), StageError> {
        if input.stage_count > MAX_STAGES {
            // Still judge the first MAX_STAGES; report the condition rather than ignore it.
            self.check(cycle, input);
            self.write_status(cycle, input, output);
            output.header.flags |= status::OVERFLOW;
            return Err(StageError::BadInput("more stages than the watchdog can watch"));
        }
        self.check(cycle, input);
        self.write_status(cycle, input, output);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A healthy input for cycle `k`: fresh sensor and people, `n` stages that completed `k`.
    fn healthy(k: u64, n: usize) -> WatchdogInput {
        let mut input = WatchdogInput {
            sensor: Header::valid(k, 0),
            people: Header::valid(k, 0),
            stage_count: n,
            ..WatchdogInput::default()
        };
        for s in &mut input.stages[..n] {
            s.last_cycle = Some(k);
        }
        input
    }

    fn cyc(k: u64) -> Cycle {
        Cycle { k, t_ns: k * 100_000_000 }
    }

    #[test]
    fn healthy_inputs_never_trip() {
        let mut w = Watchdog::new(WatchdogConfig::default());
        for k in 0..1000 {
            assert!(!w.check(cyc(k), &healthy(k, 4)), "cycle {k}");
        }
        assert_eq!(w.trips(), 0);
    }

    #[test]
    fn a_sensor_older_than_two_cycles_trips_and_latches_until_reset() {
        let mut w = Watchdog::new(WatchdogConfig::default());
        for k in 0..10 {
            assert!(!w.check(cyc(k), &healthy(k, 3)));
        }
        // The sensor freezes at cycle 9: cycles 10 and 11 are within age 2, 12 is not.
        for k in 10..12 {
            let mut i = healthy(k, 3);
            i.sensor = Header::valid(9, 0);
            assert!(!w.check(cyc(k), &i), "cycle {k} is within the age limit");
        }
        let mut i = healthy(12, 3);
        i.sensor = Header::valid(9, 0);
        assert!(w.check(cyc(12), &i));
        assert_eq!(w.tripped(), Some((TripCause::StaleSensor, u32::MAX, 12)));
        // Fresh again, but latched until reset.
        for k in 13..20 {
            assert!(w.check(cyc(k), &healthy(k, 3)), "still latched at {k}");
        }
        w.request_reset();
        assert!(!w.check(cyc(20), &healthy(20, 3)));
        assert_eq!(w.tripped(), None);
    }

    #[test]
    fn a_reset_while_the_cause_persists_keeps_the_stop() {
        let mut w = Watchdog::new(WatchdogConfig::default());
        let mut i = healthy(5, 1);
        i.drive_fault = true;
        assert!(w.check(cyc(5), &i));
        w.request_reset();
        i = healthy(6, 1);
        i.drive_fault = true;
        assert!(w.check(cyc(6), &i), "fault still present");
        assert!(!w.check(cyc(7), &healthy(7, 1)), "the pending reset clears once the fault has gone");
    }

    #[test]
    fn faulted_people_count_as_missing() {
        let mut w = Watchdog::new(WatchdogConfig::default());
        for k in 0..5 {
            w.check(cyc(k), &healthy(k, 2));
        }
        let mut tripped_at = None;
        for k in 5..10 {
            let mut i = healthy(k, 2);
            i.people.flags = status::FAULT;
            if w.check(cyc(k), &i) && tripped_at.is_none() {
                tripped_at = Some(k);
            }
        }
        assert_eq!(tripped_at, Some(7), "last good people at 4, age 3 at cycle 7");
        assert_eq!(w.tripped().map(|t| t.0), Some(TripCause::StalePeople));
    }

    #[test]
    fn two_consecutive_overruns_of_one_stage_trip_naming_it() {
        let mut w = Watchdog::new(WatchdogConfig::default());
        // Isolated overruns never trip.
        for k in 0..30 {
            let mut i = healthy(k, 4);
            i.stages[2].overran = k % 3 == 0;
            assert!(!w.check(cyc(k), &i));
        }
        for k in 30..32 {
            let mut i = healthy(k, 4);
            i.stages[2].overran = true;
            assert_eq!(w.check(cyc(k), &i), k == 31, "cycle {k}");
        }
        assert_eq!(w.tripped(), Some((TripCause::DeadlineMisses, 2, 31)));
        let mut out = Stamped::<WatchdogStatus>::default();
        w.write_status(cyc(32), &healthy(32, 4), &mut out);
        assert_eq!((out.payload.tripped, out.payload.cause, out.payload.trip_stage), (1, 3, 2));
        assert_eq!(out.payload.overruns[2], 12);
        assert_eq!(out.header.cycle, 32);
    }

    #[test]
    fn a_silent_stage_trips_as_dead_or_hung() {
        let mut w = Watchdog::new(WatchdogConfig::default());
        for k in 0..8 {
            let mut i = healthy(k, 5);
            i.stages[1].last_cycle = Some(k.min(4));
            let stop = w.check(cyc(k), &i);
            assert_eq!(stop, k >= 6, "stage 1 completed cycle 4 last, missed 5 and then 6; cycle {k}");
        }
        assert_eq!(w.tripped(), Some((TripCause::StageSilent, 1, 6)));
    }

    #[test]
    fn a_stage_that_never_ran_trips_after_the_grace_cycles() {
        let mut w = Watchdog::new(WatchdogConfig::default());
        let mut i = healthy(3, 2);
        i.stages[0].last_cycle = None;
        assert!(w.check(cyc(3), &i));
        assert_eq!(w.tripped().map(|t| (t.0, t.1)), Some((TripCause::StageSilent, 0)));
    }

    #[test]
    fn drive_heartbeat_loss_and_fault_trip() {
        for (hb, fault, cause) in
            [(true, false, TripCause::DriveHeartbeatLost), (false, true, TripCause::DriveFault)]
        {
            let mut w = Watchdog::new(WatchdogConfig::default());
            let mut i = healthy(1, 1);
            i.drive_heartbeat_lost = hb;
            i.drive_fault = fault;
            assert!(w.check(cyc(1), &i));
            assert_eq!(w.tripped().map(|t| t.0), Some(cause));
        }
    }

    #[test]
    fn bus_off_and_a_rejected_command_trip_in_the_same_cycle() {
        for (bus_off, rejected, cause) in
            [(true, false, TripCause::BusOff), (false, true, TripCause::BadCommand)]
        {
            let mut w = Watchdog::new(WatchdogConfig::default());
            assert!(!w.check(cyc(4), &healthy(4, 2)));
            let mut i = healthy(5, 2);
            i.bus_off = bus_off;
            i.command_rejected = rejected;
            assert!(w.check(cyc(5), &i));
            assert_eq!(w.tripped(), Some((cause, u32::MAX, 5)));
        }
    }

    #[test]
    fn cause_codes_round_trip() {
        for c in TripCause::ALL {
            assert_eq!(TripCause::from_code(c as u32), Some(c));
            assert!(!c.name().is_empty());
        }
        assert_eq!(TripCause::from_code(0), None);
        assert_eq!(TripCause::from_code(99), None);
    }

    #[test]
    fn more_stages_than_capacity_is_reported_not_a_panic() {
        let mut w = Watchdog::new(WatchdogConfig::default());
        let mut i = healthy(0, MAX_STAGES);
        i.stage_count = MAX_STAGES + 5;
        let mut out = Stamped::<WatchdogStatus>::default();
        assert!(w.process(cyc(0), &i, &mut out).is_err());
        assert_ne!(out.header.flags & status::OVERFLOW, 0);
        assert_eq!(out.payload.stage_count, MAX_STAGES as u32);
    }
}
