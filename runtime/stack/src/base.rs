//! The base stage as the robot configuration ([`crate::config`], `base.bus`) picks it: the simulated
//! base (master and two simulated drives in this process, [`SimBase`]), or the CANopen master alone
//! on a bus with the drives elsewhere ([`MasterBase`] on a [`RobotBus`]): the shared-memory bus to
//! the multi-process run's `drives` node, or a SocketCAN interface with real drives on it (feature
//! `socketcan`).
//!
//! With real drives the world is still the simulator's (the only sensor source there is): the
//! simulated robot moves by the velocities the drives report (the master's odometry from their
//! velocity actual), so a base on blocks can be brought up against the whole cycle.

use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use sang_drivers::can::{BaseDriver, BusError, CanBus, CanFrame, CandumpWriter, IpcCanBus};
use sang_drivers::stage::base::{BaseBootError, BootProgress, MAX_BOOT_CYCLES};
use sang_drivers::stage::{BaseInput, CandumpSink, MasterBase, SimBase, SimBaseOutput};
use sang_runtime::message::{status, PlantMotion, CYCLE_NS};
use sang_runtime::stage::{Cycle, Lifecycle, Stage, StageError};

use crate::config::BaseBus;

/// The bus of a base whose drives are not in this process.
#[derive(Debug)]
pub enum RobotBus {
    /// The shared-memory bus (`sang/can/<NAME>`) to the simulated drives in their own process.
    Ipc(IpcCanBus),
    /// A Linux SocketCAN interface.
    #[cfg(feature = "socketcan")]
    SocketCan(sang_drivers::can::bus_socketcan::SocketCanBus),
}

impl RobotBus {
    /// The master's end of `bus`: port 0 of the shared-memory bus `ipc_name` for [`BaseBus::Ipc`],
    /// the interface for [`BaseBus::SocketCan`]. The simulated base has no bus of this kind.
    pub fn open(bus: &BaseBus, ipc_name: &str) -> anyhow::Result<Self> {
        match bus {
            BaseBus::Sim => bail!("the simulated base's drives are on an in-memory bus of its own"),
            BaseBus::Ipc => Ok(Self::Ipc(IpcCanBus::open(ipc_name, 0)?)),
            BaseBus::SocketCan(iface) => Self::socketcan(iface),
        }
    }

    #[cfg(feature = "socketcan")]
    fn socketcan(iface: &str) -> anyhow::Result<Self> {
        let bus = sang_drivers::can::bus_socketcan::SocketCanBus::open(iface)
            .with_context(|| format!("opening SocketCAN interface {iface:?} (base.bus)"))?;
        Ok(Self::SocketCan(bus))
    }

    #[cfg(not(feature = "socketcan"))]
    fn socketcan(iface: &str) -> anyhow::Result<Self> {
        bail!("base.bus = {iface:?} is a SocketCAN interface, and this build has no SocketCAN support (build with --features socketcan)")
    }
}

impl CanBus for RobotBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        match self {
            Self::Ipc(b) => b.send(frame),
            #[cfg(feature = "socketcan")]
            Self::SocketCan(b) => b.send(frame),
        }
    }
    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        match self {
            Self::Ipc(b) => b.try_recv(),
            #[cfg(feature = "socketcan")]
            Self::SocketCan(b) => b.try_recv(),
        }
    }
}

/// The base stage of a stack.
#[derive(Debug)]
pub enum RobotBase {
    /// Master and simulated drives in this process.
    Sim(Box<SimBase>),
    /// The master; the drives are on the other end of its bus.
    Master(Box<MasterBase<RobotBus>>),
}

impl RobotBase {
    /// The simulated base (for fault injection into its drives), if this is one.
    pub fn sim(&self) -> Option<&SimBase> {
        match self {
            Self::Sim(b) => Some(b),
            Self::Master(_) => None,
        }
    }
    /// The simulated base, mutably.
    pub fn sim_mut(&mut self) -> Option<&mut SimBase> {
        match self {
            Self::Sim(b) => Some(b),
            Self::Master(_) => None,
        }
    }
    /// The CANopen master.
    pub fn driver(&self) -> &BaseDriver {
        match self {
            Self::Sim(b) => b.driver(),
            Self::Master(m) => m.driver(),
        }
    }
    /// The mission's time zero on the base's power-on clock.
    pub fn mission_start(&self) -> Duration {
        match self {
            Self::Sim(b) => b.mission_start(),
            Self::Master(m) => m.mission_start(),
        }
    }
    /// Boot cycles run before the mission.
    pub fn boot_cycles(&self) -> u64 {
        let period = Duration::from_nanos(CYCLE_NS);
        match self {
            Self::Sim(b) => b.boot_cycles(),
            Self::Master(m) => (m.mission_start().as_nanos() / period.as_nanos()) as u64,
        }
    }
    /// Logs every frame the master sends and reads in candump format.
    pub fn set_candump(&mut self, log: Option<CandumpWriter<CandumpSink>>) {
        match self {
            Self::Sim(b) => b.set_candump(log),
            Self::Master(m) => m.set_candump(log),
        }
    }
    /// The candump log.
    pub fn candump_mut(&mut self) -> Option<&mut CandumpWriter<CandumpSink>> {
        match self {
            Self::Sim(b) => b.candump_mut(),
            Self::Master(m) => m.candump_mut(),
        }
    }
}

/// The simulated base's or the master's, whichever it is.
impl Lifecycle for RobotBase {
    fn reset(&mut self) {
        match self {
            Self::Sim(b) => b.reset(),
            Self::Master(m) => m.reset(),
        }
    }
    fn due_between_cycles(&self) -> Option<Duration> {
        match self {
            Self::Sim(b) => b.due_between_cycles(),
            Self::Master(m) => m.due_between_cycles(),
        }
    }
    fn between_cycles(&mut self, now: Duration) -> bool {
        match self {
            Self::Sim(b) => b.between_cycles(now),
            Self::Master(m) => m.between_cycles(now),
        }
    }
}

impl Stage for RobotBase {
    type Input = BaseInput;
    type Output = SimBaseOutput;

    fn name(&self) -> &'static str {
        "base"
    }

    /// The simulated base as [`SimBase`]; the master alone as [`MasterBase`], with the motion the
    /// drives report (odometry from their velocity actual, not ground truth) as the plant motion.
    fn process(
        &mut self,
        cycle: Cycle,
        input: &BaseInput,
        out: &mut SimBaseOutput,
    ) -> Result<(), StageError> {
        match self {
            Self::Sim(b) => b.process(cycle, input, out),
            Self::Master(m) => {
                m.process(cycle, input, &mut out.state)?;
                out.motion.header = cycle.header_with(status::VALID);
                out.motion.payload = PlantMotion { v: out.state.payload.v, w: out.state.payload.w };
                Ok(())
            }
        }
    }
}

/// Boots a master whose drives are real (or in another process that runs in real time): boot cycles
/// paced by the wall clock, one period apart, until the drives are started or the boot fails (an
/// error naming the node and, for SDO, the object and the abort code; nothing was commanded).
pub fn boot_in_real_time(m: &mut MasterBase<RobotBus>) -> anyhow::Result<u64> {
    let period = Duration::from_nanos(CYCLE_NS);
    let t0 = Instant::now();
    for b in 0..MAX_BOOT_CYCLES {
        match m.boot_cycle(b) {
            BootProgress::Booting => {}
            BootProgress::Ready { cycles } => return Ok(cycles),
            BootProgress::Failed(e) => return Err(e).context("booting the base before the mission"),
        }
        crate::launcher::sleep_until(t0 + period * (b as u32 + 1));
    }
    Err(BaseBootError::NotReady(MAX_BOOT_CYCLES)).context("booting the base before the mission")
}

/// The master of `driver` on `bus`, cycles of 100 ms.
pub fn master_on(driver: BaseDriver, bus: RobotBus) -> MasterBase<RobotBus> {
    MasterBase::with_driver(driver, bus, Duration::from_nanos(CYCLE_NS))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_base_on_a_socketcan_interface_that_is_not_there_is_an_error_naming_it() {
        let e = RobotBus::open(&BaseBus::SocketCan("sangnosuch0".into()), "").unwrap_err();
        let e = format!("{e:#}");
        assert!(e.contains("\"sangnosuch0\""), "{e}");
        if cfg!(not(feature = "socketcan")) {
            assert!(e.contains("--features socketcan"), "{e}");
        }
        assert!(RobotBus::open(&BaseBus::Sim, "").is_err());
    }

    /// The master alone (here on the shared-memory bus, as a SocketCAN base would be on its
    /// interface) with the drives on the other end: the plant motion is the velocity the drives
    /// report, stamped with the cycle and not ground truth.
    #[test]
    fn the_master_alone_moves_the_simulated_robot_by_the_velocity_its_drives_report() {
        use sang_drivers::can::BaseConfig;
        use sang_drivers::stage::DriveRig;
        use sang_runtime::message::{SafeCommand, Stamped};

        let bus = format!("test-robot-base-{}", std::process::id());
        let period = Duration::from_nanos(CYCLE_NS);
        let driver = BaseDriver::new(BaseConfig::default()).unwrap();
        let mut master = master_on(driver, RobotBus::Ipc(IpcCanBus::open(&bus, 0).unwrap()));
        let ports = [IpcCanBus::open(&bus, 1).unwrap(), IpcCanBus::open(&bus, 2).unwrap()];
        let mut rig = DriveRig::new(BaseConfig::default(), ports, period, 10);
        let mut cycles = None;
        for b in 0..MAX_BOOT_CYCLES {
            let p = master.boot_cycle(b);
            assert!(!matches!(p, BootProgress::Failed(_)), "{p:?}");
            let ready = matches!(p, BootProgress::Ready { .. });
            rig.boot_cycle(b, ready);
            if let BootProgress::Ready { cycles: c } = p {
                cycles = Some(c);
                break;
            }
        }
        let mut base = RobotBase::Master(Box::new(master));
        assert_eq!(Some(base.boot_cycles()), cycles);
        assert!(base.sim().is_none());
        let (mut out, mut motion, mut input) =
            (SimBaseOutput::default(), Stamped::<PlantMotion>::default(), BaseInput::default());
        for k in 0..30 {
            let c = Cycle { k, t_ns: k * CYCLE_NS };
            input.safe = Stamped::new(c.header(), SafeCommand { v: 0.4, w: 0.0, flags: 0, reserved: 0 });
            input.watchdog.header = c.header();
            base.process(c, &input, &mut out).unwrap();
            rig.process(c, &(), &mut motion).unwrap();
            let h = out.motion.header;
            assert!(h.current(k) && !h.has(status::GROUND_TRUTH), "{h:?}");
            assert_eq!(
                (out.motion.payload.v, out.motion.payload.w),
                (out.state.payload.v, out.state.payload.w)
            );
        }
        assert!((out.motion.payload.v - 0.4).abs() < 0.05, "{:?}", out.motion);
    }
}
