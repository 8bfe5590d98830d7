//! The lockstep rig the CAN integration tests share: the base driver and two simulated CiA 402
//! drives on the in-memory bus, the drives ticking every 10 ms and the master every 100 ms (the
//! 10 Hz loop), every frame on the bus logged as candump at the master's endpoint.

// Each test crate that includes this module uses part of it.
#![allow(dead_code)]

use std::time::Duration;

use sang_drivers::can::candump::parse_line;
use sang_drivers::can::{
    BaseCommand, BaseConfig, BaseDriver, BaseState, CanFrame, CandumpWriter, MemBus, SimDrive, SimDriveConfig,
};

pub const TICK: Duration = Duration::from_millis(10);
pub const TICKS_PER_CYCLE: u64 = 10;

pub struct Rig {
    pub bus: MemBus,
    pub master: BaseDriver,
    pub drives: [SimDrive; 2],
    pub log: CandumpWriter<Vec<u8>>,
    pub tick: u64,
    pub last: BaseState,
}

impl Rig {
    pub fn new(cfg: BaseConfig) -> Self {
        Self {
            // Port 0 master, 1 left, 2 right, 3 a foreign node for injecting frames.
            bus: MemBus::new(4, 64),
            master: BaseDriver::new(cfg).unwrap(),
            drives: [
                SimDrive::new(SimDriveConfig::new(cfg.left_node)),
                SimDrive::new(SimDriveConfig::new(cfg.right_node)),
            ],
            log: CandumpWriter::new(Vec::with_capacity(1 << 20), "can0"),
            tick: 0,
            last: BaseState::default(),
        }
    }

    pub fn now(&self) -> Duration {
        TICK * self.tick as u32
    }

    /// One 100 ms cycle: the master with `cmd`, then ten 10 ms drive ticks.
    pub fn cycle(&mut self, cmd: Option<BaseCommand>) -> BaseState {
        let now = self.now();
        self.log.set_time(now);
        let mut port = self.bus.port(0);
        let mut logged = self.log.wrap(&mut port);
        self.last = self.master.process(now, cmd, &mut logged);
        for _ in 0..TICKS_PER_CYCLE {
            let t = self.now();
            for (i, d) in self.drives.iter_mut().enumerate() {
                d.process(t, &mut self.bus.port(i + 1));
            }
            self.tick += 1;
        }
        self.last
    }

    pub fn run(&mut self, cycles: usize, cmd: Option<BaseCommand>) -> BaseState {
        for _ in 0..cycles {
            self.cycle(cmd);
        }
        self.last
    }

    pub fn log_text(&self) -> String {
        String::from_utf8(self.log.writer().clone()).unwrap()
    }

    /// Every logged frame with its time.
    pub fn frames(&self) -> Vec<(Duration, CanFrame)> {
        self.log_text().lines().map(|l| parse_line(l).unwrap()).map(|e| (e.time, e.frame)).collect()
    }
}
