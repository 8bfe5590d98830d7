//! The base sink: the CANopen master ([`BaseDriver`]) on an in-memory bus with two simulated CiA 402
//! drives ([`SimDrive`]), so the command travels as RPDO1 frames, the drives' own state machines,
//! acceleration limits and timeouts decide what the wheels do, and odometry comes back from their
//! TPDOs. One [`SimBase::process`] call is one cycle: the master reads the frames the drives sent
//! during the last period and sends this cycle's RPDOs and SYNC; then the drives run for the coming
//! period in `ticks` steps (10 ms by default), and the wheel travel they produced is handed to the
//! simulator as a [`PlantMotion`] so the simulated robot moves by what the drives did.
//!
//! # Boot before the mission
//! A robot's drives boot when it is powered on, and its mission starts once the base reports ready;
//! booting over SDO (25 transfers from the DCF, one per drive per cycle) takes about 3 s. So the base
//! has a boot phase of its own, run before the executor's cycle 0 ([`SimBase::boot`]; split over two
//! processes, [`MasterBase::boot_cycle`] and [`DriveRig::boot_cycle`]): boot cycles `b = 0, 1, ...`
//! on the base's power-on clock, with no command and nothing else of the world running (the
//! simulator stands still, no message is published or recorded), until the master has configured
//! and started both drives, or until the boot fails, which is then an error before any motion. The
//! mission's cycle `k` then runs at power-on time `mission_start + t_k`, so heartbeats, timeouts and
//! the drives' own clocks run on without a jump, and the mission's cycle 0 finds the base started
//! (the CiA 402 enable sequence then takes its two or three cycles, as it did before the boot went
//! over SDO). Why not faster boots between cycles: answering SDOs at the drives' tick would need a
//! handshake per tick across processes to keep the in-process base and master + drives over the
//! shared-memory bus bit-for-bit equal; boot cycles are the cycles they already agree on, only
//! before the mission. The boot is a function of the configuration alone, so a replay boots the same
//! way in the same number of cycles (and checks that it does). Candump stamps are the power-on clock.

use std::io::Write;
use std::time::Duration;

use sang_runtime::message::{status, BaseState, PlantMotion, SafeCommand, Stamped, WatchdogStatus};
use sang_runtime::stage::{Cycle, Lifecycle, Stage, StageError, StageOutput};

use crate::can::master::ConfigError;
use crate::can::{
    BaseCommand, BaseConfig, BaseDriver, CanBus, CandumpWriter, MemBus, SimDrive, SimDriveConfig,
};

/// What the base reads each cycle: the governor's command and the watchdog's verdict.
///
/// The watchdog owns the stop: a fresh status that says "tripped" turns the command into a
/// commanded zero (latched by the watchdog). A status that is not this cycle's (the watchdog is dead
/// or hung) is treated as no command at all, so the driver's own 250 ms timeout stops the wheels:
/// nothing drives without a live watchdog.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BaseInput {
    /// The safety governor's command of this cycle.
    pub safe: Stamped<SafeCommand>,
    /// The watchdog's status of this cycle.
    pub watchdog: Stamped<WatchdogStatus>,
}

/// A candump log sink: any writer (a buffered file; a shared buffer in tests).
pub struct CandumpSink(pub Box<dyn Write + Send>);

impl core::fmt::Debug for CandumpSink {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("CandumpSink")
    }
}

impl Write for CandumpSink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
    }
}

/// Frames each bus port can hold unread (a cycle puts at most about ten on it).
const BUS_DEPTH: usize = 64;

/// What [`SimBase`] writes each cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SimBaseOutput {
    /// The driver's report: odometry, wheel speeds, stop and info flags.
    pub state: Stamped<BaseState>,
    /// The body velocity the drives produced over the coming period, from their encoders' true
    /// travel (the simulated hardware's truth for the simulator; not the master's odometry).
    pub motion: Stamped<PlantMotion>,
}

impl StageOutput for SimBaseOutput {
    fn mark_fault(&mut self, cycle: Cycle) {
        self.state.mark_fault(cycle);
        self.motion.mark_fault(cycle);
    }
}

/// The simulated base: master + bus + two drives.
#[derive(Debug)]
pub struct SimBase {
    cfg: BaseConfig,
    master: BaseDriver,
    bus: MemBus,
    drives: [SimDrive; 2],
    ticks: u32,
    tick: Duration,
    missing_commands: u64,
    watchdog_stops: u64,
    candump: Option<CandumpWriter<CandumpSink>>,
    /// Where the mission's time zero is on the base's power-on clock (zero without a boot phase).
    mission_start: Duration,
    /// Boot cycles run before the mission.
    boot_cycles: u64,
}

/// Most boot cycles before the mission: the boot's own timeouts (20 cycles for the boot-up
/// message, 3 per SDO transfer) end a boot that goes wrong well before this.
pub const MAX_BOOT_CYCLES: u64 = 200;

/// A base that did not become ready in its boot phase: the mission does not start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum BaseBootError {
    /// A drive's boot failed (names the node and, for SDO, the object and the abort code).
    #[error("the base did not boot (boot cycle {cycle}): {error}")]
    Failed {
        /// The boot cycle the failure showed in.
        cycle: u64,
        /// Why.
        error: crate::can::boot::BootError,
    },
    /// The master latched another stop during the boot (bus off, a drive in fault).
    #[error("the base did not boot (boot cycle {cycle}): {cause:?}")]
    Stopped {
        /// The boot cycle.
        cycle: u64,
        /// The master's stop cause.
        cause: crate::can::StopCause,
    },
    /// Neither ready nor failed after [`MAX_BOOT_CYCLES`].
    #[error("the base was not ready after {0} boot cycles")]
    NotReady(u64),
}

/// When boot cycle `b` starts on the base's power-on clock, for cycles of `period`; boot cycle `b + 1`
/// starts when `b` ends, and the mission when the last one does.
pub fn boot_cycle_start(period: Duration, b: u64) -> Duration {
    period * u32::try_from(b).unwrap_or(u32::MAX)
}

/// How a boot cycle left the base.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BootProgress {
    /// Still booting.
    Booting,
    /// Started: the mission can begin; the boot took `cycles` cycles.
    Ready {
        /// Boot cycles run.
        cycles: u64,
    },
    /// Failed.
    Failed(BaseBootError),
}

/// The master's side of boot cycle `b` at power-on time `now`: no command (the drives are not
/// started yet; the master sends SDOs, NMT and nothing else).
fn master_boot_cycle<B: CanBus>(
    master: &mut BaseDriver,
    candump: Option<&mut CandumpWriter<CandumpSink>>,
    b: u64,
    now: Duration,
    bus: B,
) -> BootProgress {
    run_master(master, candump, now, None, bus);
    if master.started() {
        return BootProgress::Ready { cycles: b + 1 };
    }
    match master.cause() {
        Some(crate::can::StopCause::BootFailed { error }) => {
            BootProgress::Failed(BaseBootError::Failed { cycle: b, error })
        }
        Some(crate::can::StopCause::CommandTimeout) | None => {
            if b + 1 >= MAX_BOOT_CYCLES {
                BootProgress::Failed(BaseBootError::NotReady(b + 1))
            } else {
                BootProgress::Booting
            }
        }
        Some(cause) => BootProgress::Failed(BaseBootError::Stopped { cycle: b, cause }),
    }
}

impl SimBase {
    /// A base with `cfg`, its drives powered off (they boot during the first cycles), cycles of
    /// `period` split into `ticks` drive steps.
    pub fn new(cfg: BaseConfig, period: Duration, ticks: u32) -> Result<Self, ConfigError> {
        Ok(Self::with_driver(BaseDriver::new(cfg)?, period, ticks))
    }
    /// A base whose master is `master` (e.g. [`BaseDriver::with_devices`], booting each drive from
    /// the DCF the robot configuration names for it), otherwise as [`SimBase::new`]. The simulated
    /// drives are the built-in ones on the master's node ids.
    pub fn with_driver(master: BaseDriver, period: Duration, ticks: u32) -> Self {
        let cfg = *master.config();
        let ticks = ticks.max(1);
        Self {
            cfg,
            master,
            // Port 0 master, 1 left drive, 2 right drive.
            bus: MemBus::new(3, BUS_DEPTH),
            drives: [
                SimDrive::new(SimDriveConfig::new(cfg.left_node)),
                SimDrive::new(SimDriveConfig::new(cfg.right_node)),
            ],
            ticks,
            tick: period / ticks,
            missing_commands: 0,
            watchdog_stops: 0,
            candump: None,
            mission_start: Duration::ZERO,
            boot_cycles: 0,
        }
    }
    /// The boot phase, before the mission's cycle 0 (see the module documentation): boot cycles
    /// from power-on, the master's with no command and then the drives' period, until the master
    /// has started both drives; returns how many it took. The mission's cycles then run after them
    /// on the base's clock. A failed boot is an error and nothing was commanded.
    pub fn boot(&mut self) -> Result<u64, BaseBootError> {
        let mut motion = Stamped::<PlantMotion>::default();
        for b in 0..MAX_BOOT_CYCLES {
            let now = boot_cycle_start(self.tick * self.ticks, b);
            let progress =
                master_boot_cycle(&mut self.master, self.candump.as_mut(), b, now, self.bus.port(0));
            let bus = &mut self.bus;
            let step = |d: &mut SimDrive, j: usize, t| d.process(t, &mut bus.port(j + 1));
            let c = Cycle { k: b, t_ns: 0 };
            run_drives(&self.cfg, &mut self.drives, self.ticks, self.tick, c, now, step, &mut motion);
            match progress {
                BootProgress::Booting => {}
                BootProgress::Ready { cycles } => {
                    self.boot_cycles = cycles;
                    self.mission_start = boot_cycle_start(self.tick * self.ticks, cycles);
                    return Ok(cycles);
                }
                BootProgress::Failed(e) => return Err(e),
            }
        }
        Err(BaseBootError::NotReady(MAX_BOOT_CYCLES))
    }
    /// Boot cycles run before the mission (0 without [`SimBase::boot`]).
    pub fn boot_cycles(&self) -> u64 {
        self.boot_cycles
    }
    /// The mission's time zero on the base's power-on clock (the boot's duration).
    pub fn mission_start(&self) -> Duration {
        self.mission_start
    }
    /// When the command the drives move on lapses, in the stage's (mission) time; see
    /// [`BaseDriver::command_lapses_at`].
    pub fn command_lapses_at(&self) -> Option<Duration> {
        self.master.command_lapses_at().map(|t| t.saturating_sub(self.mission_start))
    }
    /// Logs every frame on the bus (the master's endpoint: everything it sends and reads) in candump
    /// format to `log`. The writer should not allocate per line (a `BufWriter` over a file does not).
    pub fn set_candump(&mut self, log: Option<CandumpWriter<CandumpSink>>) {
        self.candump = log;
    }
    /// The candump log, e.g. to flush it or take it back.
    pub fn candump_mut(&mut self) -> Option<&mut CandumpWriter<CandumpSink>> {
        self.candump.as_mut()
    }
    /// Takes the candump log out (flushing is the caller's: [`CandumpWriter::into_inner`]).
    pub fn take_candump(&mut self) -> Option<CandumpWriter<CandumpSink>> {
        self.candump.take()
    }
    /// Cycles in which the watchdog's trip turned the command into a zero.
    pub fn watchdog_stops(&self) -> u64 {
        self.watchdog_stops
    }
    /// The master.
    pub fn driver(&self) -> &BaseDriver {
        &self.master
    }
    /// The two simulated drives (left, right).
    pub fn drives(&self) -> &[SimDrive; 2] {
        &self.drives
    }
    /// The drives, for fault injection (over-current, heartbeat loss, dropped or corrupted frames).
    pub fn drives_mut(&mut self) -> &mut [SimDrive; 2] {
        &mut self.drives
    }
    /// The bus, for fault injection (bus-off).
    pub fn bus_mut(&mut self) -> &mut MemBus {
        &mut self.bus
    }
    /// The master, e.g. to request a reset after a latched stop.
    pub fn driver_mut(&mut self) -> &mut BaseDriver {
        &mut self.master
    }
    /// Cycles without a fresh safe command.
    pub fn missing_commands(&self) -> u64 {
        self.missing_commands
    }
    /// Between cycles, at `now` (the stage's time base): stops the drives if their command lapsed
    /// (see [`BaseDriver::stop_if_command_lapsed`]); true if it sent the stop. The simulated drives
    /// read it with the next cycle's frames (they already ran this period).
    pub fn stop_if_command_lapsed(&mut self, now: Duration) -> bool {
        let now = self.mission_start + now;
        stop_if_lapsed(&mut self.master, self.candump.as_mut(), now, self.bus.port(0))
    }
}

/// The command the base takes in `cycle`: `(command, fresh, watchdog_stop)`. A tripped, fresh
/// watchdog status commands zero; a command counts only together with this cycle's watchdog status.
fn take_command(cycle: Cycle, input: &BaseInput) -> (Option<BaseCommand>, bool, bool) {
    let safe = &input.safe;
    let wd = &input.watchdog;
    let wd_fresh = wd.header.current(cycle.k);
    let fresh = safe.header.current(cycle.k) && wd_fresh;
    if wd_fresh && wd.payload.tripped != 0 {
        (Some(BaseCommand { v: 0.0, w: 0.0 }), fresh, true)
    } else {
        (fresh.then_some(BaseCommand { v: safe.payload.v, w: safe.payload.w }), fresh, false)
    }
}

/// One master cycle on `bus` (logged to `candump` if set).
fn run_master<B: CanBus>(
    master: &mut BaseDriver,
    candump: Option<&mut CandumpWriter<CandumpSink>>,
    now: Duration,
    cmd: Option<BaseCommand>,
    bus: B,
) -> crate::can::BaseState {
    match candump {
        Some(log) => {
            log.set_time(now);
            master.process(now, cmd, &mut log.wrap(bus))
        }
        None => {
            let mut bus = bus;
            master.process(now, cmd, &mut bus)
        }
    }
}

/// [`BaseDriver::stop_if_command_lapsed`] on `bus`, logged to `candump` if set.
fn stop_if_lapsed<B: CanBus>(
    master: &mut BaseDriver,
    candump: Option<&mut CandumpWriter<CandumpSink>>,
    now: Duration,
    bus: B,
) -> bool {
    match candump {
        Some(log) => {
            log.set_time(now);
            master.stop_if_command_lapsed(now, &mut log.wrap(bus))
        }
        None => {
            let mut bus = bus;
            master.stop_if_command_lapsed(now, &mut bus)
        }
    }
}

/// The driver's report as the base's output message.
fn base_state(
    cfg: &BaseConfig,
    s: &crate::can::BaseState,
    cycle: Cycle,
    fresh: bool,
    safe: &Stamped<SafeCommand>,
    out: &mut Stamped<BaseState>,
) {
    let k = cfg.counts_per_metre();
    let wheel = |side: usize| {
        let inv = if side == 0 { cfg.invert_left } else { cfg.invert_right };
        let mps = f64::from(s.drives[side].velocity_actual) / k * if inv { -1.0 } else { 1.0 };
        (mps / f64::from(cfg.wheel_radius_m)) as f32
    };
    out.header = cycle.header();
    out.header.t_source_ns = if fresh { safe.header.t_source_ns } else { cycle.t_ns };
    out.payload = BaseState {
        x: s.odom.x,
        y: s.odom.y,
        heading: s.odom.heading,
        v: s.odom.v,
        w: s.odom.w,
        wheel_left: wheel(0),
        wheel_right: wheel(1),
        stop_flags: s.stop_flags,
        info_flags: s.info_flags,
        reserved: 0,
    };
}

fn travel_m(cfg: &BaseConfig, side: usize, before: f64, after: f64) -> f64 {
    let inv = if side == 0 { cfg.invert_left } else { cfg.invert_right };
    let d = (after - before) / cfg.counts_per_metre();
    if inv {
        -d
    } else {
        d
    }
}

/// Runs the drives for the coming period, from power-on time `now`, in `ticks` steps of `tick`
/// (`step(drive, j, t)` runs drive `j` at `t` on its bus port) and writes the body motion their true
/// travel gives, stamped with `cycle`.
#[allow(clippy::too_many_arguments)]
fn run_drives(
    cfg: &BaseConfig,
    drives: &mut [SimDrive; 2],
    ticks: u32,
    tick: Duration,
    cycle: Cycle,
    now: Duration,
    mut step: impl FnMut(&mut SimDrive, usize, Duration),
    out: &mut Stamped<PlantMotion>,
) {
    let before = [drives[0].position(), drives[1].position()];
    for i in 0..ticks {
        let t = now + tick * i;
        for (j, d) in drives.iter_mut().enumerate() {
            step(d, j, t);
        }
    }
    let dl = travel_m(cfg, 0, before[0], drives[0].position());
    let dr = travel_m(cfg, 1, before[1], drives[1].position());
    let dt = (tick * ticks).as_secs_f64().max(1e-9);
    out.header = cycle.header_with(status::VALID | status::GROUND_TRUTH);
    out.payload = PlantMotion {
        v: (0.5 * (dl + dr) / dt) as f32,
        w: ((dr - dl) / f64::from(cfg.track_width_m) / dt) as f32,
    };
}

/// The master's lifecycle, the same whether its drives are beside it ([`SimBase`]) or elsewhere
/// ([`MasterBase`]).
macro_rules! master_lifecycle {
    ($ty:ty $(, $g:ident: $bound:path)?) => {
        impl$(<$g: $bound>)? Lifecycle for $ty {
            /// [`BaseDriver::request_reset`]: the latched stops clear and drives in Fault get a
            /// fault reset.
            fn reset(&mut self) {
                self.master.request_reset();
            }
            /// When the command lapses (`command_lapses_at`).
            fn due_between_cycles(&self) -> Option<Duration> {
                self.command_lapses_at()
            }
            /// The command-timeout stop (`stop_if_command_lapsed`).
            fn between_cycles(&mut self, now: Duration) -> bool {
                self.stop_if_command_lapsed(now)
            }
        }
    };
}

master_lifecycle!(SimBase);

impl Stage for SimBase {
    type Input = BaseInput;
    type Output = SimBaseOutput;

    fn name(&self) -> &'static str {
        "base"
    }

    /// A missing or stale command (or watchdog status) is passed on as "no command": the driver's own
    /// 250 ms timeout then stops the wheels. A tripped watchdog commands zero at once. Bus and drive
    /// faults show in the output's `stop_flags`, not as errors.
    fn process(
        &mut self,
        cycle: Cycle,
        input: &Self::Input,
        out: &mut Self::Output,
    ) -> Result<(), StageError> {
        let now = self.mission_start + Duration::from_nanos(cycle.t_ns);
        let (cmd, fresh, wd_stop) = take_command(cycle, input);
        self.watchdog_stops += u64::from(wd_stop);
        self.missing_commands += u64::from(!fresh);
        let s = run_master(&mut self.master, self.candump.as_mut(), now, cmd, self.bus.port(0));
        let bus = &mut self.bus;
        let step = |d: &mut SimDrive, j: usize, t| d.process(t, &mut bus.port(j + 1));
        let (ticks, tick) = (self.ticks, self.tick);
        run_drives(&self.cfg, &mut self.drives, ticks, tick, cycle, now, step, &mut out.motion);
        base_state(&self.cfg, &s, cycle, fresh, &input.safe, &mut out.state);
        Ok(())
    }
}

/// The master half of [`SimBase`] on a bus of its own, with the drives elsewhere: in another process
/// over the shared-memory bus ([`DriveRig`] behind an [`crate::can::IpcCanBus`]), or real hardware.
/// Same command handling and the same output as [`SimBase`]'s state; the plant motion is the drives'.
#[derive(Debug)]
pub struct MasterBase<B: CanBus> {
    cfg: BaseConfig,
    master: BaseDriver,
    bus: B,
    missing_commands: u64,
    watchdog_stops: u64,
    candump: Option<CandumpWriter<CandumpSink>>,
    period: Duration,
    mission_start: Duration,
}

impl<B: CanBus> MasterBase<B> {
    /// The master with `cfg` on `bus`, cycles of `period`.
    pub fn new(cfg: BaseConfig, bus: B, period: Duration) -> Result<Self, ConfigError> {
        Ok(Self::with_driver(BaseDriver::new(cfg)?, bus, period))
    }
    /// The master `master` (e.g. [`BaseDriver::with_devices`]) on `bus`, cycles of `period`.
    pub fn with_driver(master: BaseDriver, bus: B, period: Duration) -> Self {
        let cfg = *master.config();
        Self {
            cfg,
            master,
            bus,
            missing_commands: 0,
            watchdog_stops: 0,
            candump: None,
            period,
            mission_start: Duration::ZERO,
        }
    }
    /// The master's half of boot cycle `b` ([`SimBase::boot`]): the drives' half
    /// ([`DriveRig::boot_cycle`]) runs after it, and the master's next boot cycle after that. Once
    /// ready, the mission's cycles run after the boot's.
    pub fn boot_cycle(&mut self, b: u64) -> BootProgress {
        let now = boot_cycle_start(self.period, b);
        let p = master_boot_cycle(&mut self.master, self.candump.as_mut(), b, now, &mut self.bus);
        if let BootProgress::Ready { cycles } = p {
            self.mission_start = boot_cycle_start(self.period, cycles);
        }
        p
    }
    /// The mission's time zero on the base's power-on clock.
    pub fn mission_start(&self) -> Duration {
        self.mission_start
    }
    /// When the command lapses, in mission time (see [`SimBase::command_lapses_at`]).
    pub fn command_lapses_at(&self) -> Option<Duration> {
        self.master.command_lapses_at().map(|t| t.saturating_sub(self.mission_start))
    }
    /// Logs every frame the master sends and reads (see [`SimBase::set_candump`]).
    pub fn set_candump(&mut self, log: Option<CandumpWriter<CandumpSink>>) {
        self.candump = log;
    }
    /// The candump log.
    pub fn candump_mut(&mut self) -> Option<&mut CandumpWriter<CandumpSink>> {
        self.candump.as_mut()
    }
    /// The master.
    pub fn driver(&self) -> &BaseDriver {
        &self.master
    }
    /// The master, e.g. to request a reset after a latched stop.
    pub fn driver_mut(&mut self) -> &mut BaseDriver {
        &mut self.master
    }
    /// Cycles without a fresh safe command.
    pub fn missing_commands(&self) -> u64 {
        self.missing_commands
    }
    /// Cycles in which the watchdog's trip turned the command into a zero.
    pub fn watchdog_stops(&self) -> u64 {
        self.watchdog_stops
    }
    /// Between cycles, at `now` (the stage's time base): stops the drives if their command lapsed
    /// (see [`BaseDriver::stop_if_command_lapsed`]); true if it sent the stop.
    pub fn stop_if_command_lapsed(&mut self, now: Duration) -> bool {
        let now = self.mission_start + now;
        stop_if_lapsed(&mut self.master, self.candump.as_mut(), now, &mut self.bus)
    }
}

master_lifecycle!(MasterBase<B>, B: CanBus);

impl<B: CanBus + core::fmt::Debug> Stage for MasterBase<B> {
    type Input = BaseInput;
    type Output = Stamped<BaseState>;

    fn name(&self) -> &'static str {
        "base"
    }

    fn process(
        &mut self,
        cycle: Cycle,
        input: &Self::Input,
        out: &mut Self::Output,
    ) -> Result<(), StageError> {
        let now = self.mission_start + Duration::from_nanos(cycle.t_ns);
        let (cmd, fresh, wd_stop) = take_command(cycle, input);
        self.watchdog_stops += u64::from(wd_stop);
        self.missing_commands += u64::from(!fresh);
        let s = run_master(&mut self.master, self.candump.as_mut(), now, cmd, &mut self.bus);
        base_state(&self.cfg, &s, cycle, fresh, &input.safe, out);
        Ok(())
    }
}

/// The drive half of [`SimBase`]: the two simulated CiA 402 drives, each on its own bus port, run
/// for one period per call after the master's cycle. With [`MasterBase`] on the same bus it makes the
/// same frames and the same plant motion as [`SimBase`].
#[derive(Debug)]
pub struct DriveRig<B: CanBus> {
    cfg: BaseConfig,
    drives: [SimDrive; 2],
    ports: [B; 2],
    ticks: u32,
    tick: Duration,
    mission_start: Duration,
}

impl<B: CanBus> DriveRig<B> {
    /// The drives of `cfg` (left on `ports[0]`, right on `ports[1]`), periods of `period` in `ticks`
    /// steps, as [`SimBase::new`].
    pub fn new(cfg: BaseConfig, ports: [B; 2], period: Duration, ticks: u32) -> Self {
        let ticks = ticks.max(1);
        Self {
            cfg,
            drives: [
                SimDrive::new(SimDriveConfig::new(cfg.left_node)),
                SimDrive::new(SimDriveConfig::new(cfg.right_node)),
            ],
            ports,
            ticks,
            tick: period / ticks,
            mission_start: Duration::ZERO,
        }
    }
    /// The drives' half of boot cycle `b` (after the master's, [`MasterBase::boot_cycle`]): one
    /// period from power-on time `b` periods. `ready`: the master reported ready in this boot cycle,
    /// so the mission's cycles run after it.
    pub fn boot_cycle(&mut self, b: u64, ready: bool) {
        let now = boot_cycle_start(self.tick * self.ticks, b);
        let ports = &mut self.ports;
        let step = |d: &mut SimDrive, j: usize, t| d.process(t, &mut ports[j]);
        let mut motion = Stamped::<PlantMotion>::default();
        let c = Cycle { k: b, t_ns: 0 };
        run_drives(&self.cfg, &mut self.drives, self.ticks, self.tick, c, now, step, &mut motion);
        if ready {
            self.mission_start = boot_cycle_start(self.tick * self.ticks, b + 1);
        }
    }
    /// The drives.
    pub fn drives(&self) -> &[SimDrive; 2] {
        &self.drives
    }
    /// The drives, for fault injection.
    pub fn drives_mut(&mut self) -> &mut [SimDrive; 2] {
        &mut self.drives
    }
}

impl<B: CanBus> Lifecycle for DriveRig<B> {
    /// Nothing: the drives are the plant, and the master's reset clears their faults over the bus.
    fn reset(&mut self) {}
}

impl<B: CanBus + core::fmt::Debug> Stage for DriveRig<B> {
    type Input = ();
    type Output = Stamped<PlantMotion>;

    fn name(&self) -> &'static str {
        "drives"
    }

    fn process(&mut self, cycle: Cycle, _: &(), out: &mut Self::Output) -> Result<(), StageError> {
        let now = self.mission_start + Duration::from_nanos(cycle.t_ns);
        let ports = &mut self.ports;
        let step = |d: &mut SimDrive, j: usize, t| d.process(t, &mut ports[j]);
        run_drives(&self.cfg, &mut self.drives, self.ticks, self.tick, cycle, now, step, out);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::master::STOP_COMMAND_TIMEOUT;

    /// Most boot cycles from power-on to the drives started: the boot's 25 SDO transfers, one a
    /// cycle, the boot-up wait and NMT start.
    const BOOT_CYCLES: u64 = 32;
    /// Most mission cycles from there to both drives enabled (the CiA 402 enable sequence).
    const ENABLE_CYCLES: u64 = 4;

    /// Boots the base, then runs mission cycles, each with a fresh zero command and watchdog
    /// status, until both drives are enabled; returns the next cycle number.
    fn boot(b: &mut SimBase) -> u64 {
        let cycles = b.boot().unwrap();
        assert!(cycles <= BOOT_CYCLES, "{cycles} boot cycles");
        assert!(b.driver().started());
        assert_eq!(b.mission_start(), Duration::from_millis(100 * cycles));
        let mut out = SimBaseOutput::default();
        let mut input = BaseInput::default();
        for k in 0..ENABLE_CYCLES {
            let c = Cycle { k, t_ns: k * 100_000_000 };
            input.safe = Stamped::new(c.header(), SafeCommand::default());
            input.watchdog.header = c.header();
            b.process(c, &input, &mut out).unwrap();
            if b.drives().iter().all(|d| d.state() == crate::can::cia402::State::OperationEnabled)
                && out.state.payload.stop_flags == 0
            {
                assert!(b.driver().started());
                return k + 1;
            }
        }
        panic!("not enabled {ENABLE_CYCLES} cycles after the boot: {:?}", out.state.payload);
    }

    #[test]
    fn the_base_enables_follows_a_command_and_stops_on_its_own_timeout() {
        let mut b = SimBase::new(BaseConfig::default(), Duration::from_millis(100), 10).unwrap();
        let mut out = SimBaseOutput::default();
        let mut cmd = BaseInput::default();
        let k0 = boot(&mut b);
        for k in k0..k0 + 30 {
            let c = Cycle { k, t_ns: k * 100_000_000 };
            cmd.safe.header = c.header();
            cmd.safe.payload = SafeCommand { v: 0.4, w: 0.2, flags: 0, reserved: 0 };
            cmd.watchdog.header = c.header();
            b.process(c, &cmd, &mut out).unwrap();
        }
        assert_eq!(out.state.payload.stop_flags, 0, "{:?}", out.state.payload);
        let m = out.motion.payload;
        assert!((m.v - 0.4).abs() < 1e-3 && (m.w - 0.2).abs() < 1e-3, "{m:?}");
        assert!(out.state.payload.x > 0.5, "odometry moved: {:?}", out.state.payload);
        // The commander goes silent (a stale message is not a command): the driver stops by itself.
        for k in k0 + 30..k0 + 36 {
            b.process(Cycle { k, t_ns: k * 100_000_000 }, &cmd, &mut out).unwrap();
        }
        assert_ne!(out.state.payload.stop_flags & STOP_COMMAND_TIMEOUT, 0);
        assert!(out.motion.payload.v.abs() < 1e-3, "{:?}", out.motion);
        assert_eq!(b.missing_commands(), 6);
    }

    fn rpdo_targets(log: &str, t: Duration) -> Vec<(u32, i32)> {
        log.lines()
            .filter_map(|l| crate::can::candump::parse_line(l).ok())
            .filter(|e| e.time == t && (0x201..=0x202).contains(&e.frame.id()))
            .filter_map(|e| {
                Some((e.frame.id(), crate::can::canopen::decode_rpdo1(&e.frame).ok()?.target_velocity))
            })
            .collect()
    }

    #[derive(Clone, Default)]
    struct Shared(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);
    impl Write for Shared {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().map_err(|_| std::io::Error::other("poisoned"))?.extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_tripped_watchdog_commands_zero_at_once_and_a_dead_one_stops_by_the_timeout() {
        let buf = Shared::default();
        let mut b = SimBase::new(BaseConfig::default(), Duration::from_millis(100), 10).unwrap();
        b.set_candump(Some(CandumpWriter::new(CandumpSink(Box::new(buf.clone())), "can0")));
        let mut out = SimBaseOutput::default();
        let mut input = BaseInput::default();
        let step =
            |b: &mut SimBase, input: &mut BaseInput, out: &mut SimBaseOutput, k: u64, wd: bool, trip| {
                let c = Cycle { k, t_ns: k * 100_000_000 };
                input.safe = Stamped::new(c.header(), SafeCommand { v: 0.5, w: 0.0, flags: 0, reserved: 0 });
                if wd {
                    input.watchdog.header = c.header();
                    input.watchdog.payload.tripped = u32::from(trip);
                }
                b.process(c, input, out).unwrap();
            };
        let k0 = boot(&mut b);
        for k in k0..k0 + 20 {
            step(&mut b, &mut input, &mut out, k, true, false);
        }
        let log = || String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
        // The log is stamped on the base's power-on clock: the boot came first.
        let start = b.mission_start();
        let t = |k: u64| start + Duration::from_millis(100 * (k0 + k));
        assert!(rpdo_targets(&log(), t(19)).iter().all(|&(_, v)| v > 0), "{:?}", rpdo_targets(&log(), t(19)));
        step(&mut b, &mut input, &mut out, k0 + 20, true, true);
        assert_eq!(rpdo_targets(&log(), t(20)), vec![(0x201, 0), (0x202, 0)]);
        assert_eq!(b.watchdog_stops(), 1);
        // Watchdog back to healthy, then silent: the driver's timeout stops 250 ms after the last
        // authorised command.
        step(&mut b, &mut input, &mut out, k0 + 21, true, false);
        assert!(rpdo_targets(&log(), t(21)).iter().all(|&(_, v)| v > 0));
        step(&mut b, &mut input, &mut out, k0 + 22, false, false);
        step(&mut b, &mut input, &mut out, k0 + 23, false, false);
        assert!(rpdo_targets(&log(), t(23)).iter().all(|&(_, v)| v > 0), "200 ms: within the timeout");
        step(&mut b, &mut input, &mut out, k0 + 24, false, false);
        assert_eq!(rpdo_targets(&log(), t(24)), vec![(0x201, 0), (0x202, 0)]);
    }

    #[test]
    fn between_cycles_the_base_stops_the_instant_its_command_lapses_and_only_then() {
        let buf = Shared::default();
        let mut b = SimBase::new(BaseConfig::default(), Duration::from_millis(100), 10).unwrap();
        b.set_candump(Some(CandumpWriter::new(CandumpSink(Box::new(buf.clone())), "can0")));
        let mut out = SimBaseOutput::default();
        let mut input = BaseInput::default();
        let log = || String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
        let ms = Duration::from_millis;
        let k0 = boot(&mut b);
        let mut cycle = |b: &mut SimBase, k: u64, watchdog: bool| {
            let c = Cycle { k, t_ns: k * 100_000_000 };
            input.safe = Stamped::new(c.header(), SafeCommand { v: 0.5, w: 0.0, flags: 0, reserved: 0 });
            if watchdog {
                input.watchdog.header = c.header();
            }
            b.process(c, &input, &mut out).unwrap();
        };
        // Booted at cycle k0; cycle k0 + j runs at `at(j, 0)` (mission time); the log and the
        // driver are on the power-on clock, `start` later.
        let at = |j: u64, plus_ms: u64| ms(100 * (k0 + j) + plus_ms);
        let start = b.mission_start();
        assert!(start > Duration::ZERO);
        for j in 0..=20u64 {
            cycle(&mut b, k0 + j, true);
            if j >= 10 {
                assert_eq!(b.command_lapses_at(), Some(at(j, 250)), "cycle {j}");
                assert_eq!(b.driver().command_lapses_at(), Some(start + at(j, 250)), "cycle {j}");
            }
        }
        // The watchdog goes silent: cycle 21 carries no fresh command, the last one is cycle 20's.
        cycle(&mut b, k0 + 21, false);
        assert!(rpdo_targets(&log(), start + at(21, 0)).iter().all(|&(_, v)| v > 0), "within the timeout");
        assert_eq!(b.command_lapses_at(), Some(at(22, 50)));
        assert!(!b.stop_if_command_lapsed(at(22, 49)), "1 ms early");
        assert!(rpdo_targets(&log(), start + at(22, 49)).is_empty());
        assert!(b.stop_if_command_lapsed(at(22, 50)));
        assert_eq!(rpdo_targets(&log(), start + at(22, 50)), vec![(0x201, 0), (0x202, 0)]);
        assert_eq!(b.command_lapses_at(), None, "standing still: nothing left to lapse");
        assert!(!b.stop_if_command_lapsed(at(22, 60)), "sent once");
        assert_eq!(b.driver().state().counters.lapse_stops, 0, "counted in the next cycle's report");
        // Cycle 22 runs late (its inputs came after its lapse on the wall clock) but sees its
        // scheduled time, at which cycle 20's command would still be fresh: the lapse holds.
        cycle(&mut b, k0 + 22, false);
        assert_eq!(rpdo_targets(&log(), start + at(22, 0)), vec![(0x201, 0), (0x202, 0)]);
        assert_ne!(out.state.payload.stop_flags & STOP_COMMAND_TIMEOUT, 0);
        assert_eq!(b.driver().state().counters.lapse_stops, 1);
    }

    #[test]
    fn the_boot_runs_before_the_mission_and_a_failed_one_is_an_error_with_the_wheels_untouched() {
        let mut b = SimBase::new(BaseConfig::default(), Duration::from_millis(100), 10).unwrap();
        let cycles = b.boot().unwrap();
        // 25 SDO transfers a drive, one a cycle, plus the boot-up wait and NMT start.
        assert!((25..=BOOT_CYCLES).contains(&cycles), "{cycles}");
        assert_eq!(b.boot_cycles(), cycles);
        assert!(b.drives().iter().all(|d| d.nmt_state() == crate::can::canopen::NmtState::Operational
            || d.nmt_state() == crate::can::canopen::NmtState::PreOperational));

        let buf = Shared::default();
        let mut b = SimBase::new(BaseConfig::default(), Duration::from_millis(100), 10).unwrap();
        b.set_candump(Some(CandumpWriter::new(CandumpSink(Box::new(buf.clone())), "can0")));
        b.drives_mut()[1].set_device_type(0x0001_0191);
        let e = b.boot().unwrap_err();
        assert!(
            matches!(
                e,
                BaseBootError::Failed {
                    error: crate::can::boot::BootError::WrongDeviceType { node: 2, .. },
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("node 2"), "{e}");
        let log = String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
        let pdo = log
            .lines()
            .filter_map(|l| crate::can::candump::parse_line(l).ok())
            .filter(|e| (0x201..=0x202).contains(&e.frame.id()) || e.frame.id() == 0x080)
            .count();
        assert_eq!(pdo, 0, "no RPDO nor SYNC after a failed boot:\n{log}");
        assert!(b.drives().iter().all(|d| d.velocity() == 0.0));
    }

    #[test]
    fn master_and_drive_rig_over_the_shared_memory_bus_match_the_in_memory_base_bit_for_bit() {
        use crate::can::IpcCanBus;
        let period = Duration::from_millis(100);
        let bus = format!("test-rig-{}", std::process::id());
        let mut sim = SimBase::new(BaseConfig::default(), period, 10).unwrap();
        let mut master =
            MasterBase::new(BaseConfig::default(), IpcCanBus::open(&bus, 0).unwrap(), period).unwrap();
        let ports = [IpcCanBus::open(&bus, 1).unwrap(), IpcCanBus::open(&bus, 2).unwrap()];
        let mut rig = DriveRig::new(BaseConfig::default(), ports, period, 10);
        // Both boot before the mission, the split base one half-cycle at a time.
        let cycles = sim.boot().unwrap();
        let mut split = None;
        for b in 0..MAX_BOOT_CYCLES {
            let p = master.boot_cycle(b);
            let ready = matches!(p, BootProgress::Ready { .. });
            rig.boot_cycle(b, ready);
            match p {
                BootProgress::Booting => {}
                BootProgress::Ready { cycles } => {
                    split = Some(cycles);
                    break;
                }
                BootProgress::Failed(e) => panic!("{e}"),
            }
        }
        assert_eq!(split, Some(cycles), "the same boot");
        assert_eq!(master.mission_start(), sim.mission_start());
        let (mut a, mut state, mut motion) =
            (SimBaseOutput::default(), Stamped::<BaseState>::default(), Stamped::<PlantMotion>::default());
        let mut input = BaseInput::default();
        for k in 0..80u64 {
            let c = Cycle { k, t_ns: k * 100_000_000 };
            // Drive, turn, a watchdog trip at 40, silence from 60 (the driver's timeout).
            let v = if k < 30 { 0.4 } else { 0.6 };
            let w = if k % 20 < 10 { 0.3 } else { -0.2 };
            if k < 60 {
                input.safe = Stamped::new(c.header(), SafeCommand { v, w, flags: 0, reserved: 0 });
                input.watchdog.header = c.header();
                input.watchdog.payload.tripped = u32::from((40..45).contains(&k));
            }
            sim.process(c, &input, &mut a).unwrap();
            master.process(c, &input, &mut state).unwrap();
            rig.process(c, &(), &mut motion).unwrap();
            assert_eq!(a.state.as_bytes(), state.as_bytes(), "base state, cycle {k}");
            assert_eq!(a.motion.as_bytes(), motion.as_bytes(), "plant motion, cycle {k}");
        }
        assert!(a.state.payload.x > 1.0, "the base drove: {:?}", a.state.payload);
        assert_ne!(a.state.payload.stop_flags, 0, "and stopped by its timeout");
        assert_eq!(
            (master.watchdog_stops(), master.missing_commands()),
            (sim.watchdog_stops(), sim.missing_commands())
        );
    }
}
