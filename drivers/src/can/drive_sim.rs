//! A simulated CiA 402 drive node that speaks the same protocol on the bus as a real one: NMT slave,
//! heartbeat producer, synchronous RPDO1/TPDO1/TPDO2 (see [`super::canopen`]), EMCY producer, the CiA 402
//! state machine ([`super::cia402::transition`]) and a motor + encoder with acceleration limits.
//!
//! Faults can be injected: over-current (EMCY 0x2310 and the fault reaction), heartbeat loss, bus-off of
//! this node's controller (it goes silent and deaf), and dropped or corrupted outgoing frames with a
//! seeded probability. Like every stage it is deterministic: time is passed in, randomness comes from a
//! seeded generator in its state, and a cycle allocates nothing.

use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::canopen::{self, Emcy, NmtCommand, NmtState, Rpdo1, Service, Tpdo1};
use super::cia402::{self, Command, State};
use super::frame::{CanBus, CanFrame};

/// Most frames one [`SimDrive::process`] call reads; the rest wait for the next call.
pub const MAX_FRAMES_PER_CYCLE: usize = 64;

/// Configuration of a simulated drive. Velocities in encoder increments per second at the motor shaft
/// (the unit of 0x60FF / 0x606C), positions in increments (0x6064).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimDriveConfig {
    /// CANopen node id, 1..=127.
    pub node_id: u8,
    /// Acceleration limit of the velocity loop, increments/s^2.
    pub max_accel: f64,
    /// Deceleration of the quick-stop and fault reactions, increments/s^2.
    pub quick_stop_decel: f64,
    /// Largest |target velocity| followed, increments/s.
    pub max_velocity: f64,
    /// Heartbeat producer period (object 0x1017).
    pub heartbeat_period: Duration,
    /// Time from power-on to the boot-up message.
    pub boot_delay: Duration,
    /// Communication-loss reaction: in Operation Enabled, no RPDO for this long means quick stop
    /// (the drive-side half of the independent stop path). Zero disables it.
    pub rpdo_timeout: Duration,
    /// Seed of the fault-injection generator.
    pub seed: u64,
}

impl SimDriveConfig {
    /// Defaults for node `node_id`: acceleration 400 000 inc/s^2 (about 3 m/s^2 at the wheel with the
    /// default base geometry), quick stop 800 000 inc/s^2, heartbeat every 20 ms, boot after 10 ms,
    /// RPDO timeout 500 ms.
    pub fn new(node_id: u8) -> Self {
        Self {
            node_id,
            max_accel: 400_000.0,
            quick_stop_decel: 800_000.0,
            max_velocity: 1.0e7,
            heartbeat_period: Duration::from_millis(20),
            boot_delay: Duration::from_millis(10),
            rpdo_timeout: Duration::from_millis(500),
            seed: u64::from(node_id),
        }
    }
}

/// Counters of a simulated drive.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimDriveStats {
    /// Frames received and addressed to this node (NMT, SYNC, own RPDO).
    pub received: u64,
    /// Frames put on the bus.
    pub sent: u64,
    /// Outgoing frames dropped by fault injection.
    pub dropped: u64,
    /// Outgoing frames corrupted by fault injection.
    pub corrupted: u64,
    /// Frames addressed to this node that did not decode.
    pub bad_frames: u64,
    /// Sends that the bus refused.
    pub send_errors: u64,
    /// Communication-loss quick stops.
    pub comm_loss_stops: u64,
}

/// A simulated CiA 402 velocity-mode drive.
#[derive(Debug)]
pub struct SimDrive {
    cfg: SimDriveConfig,
    state: State,
    nmt: NmtState,
    powered_at: Option<Duration>,
    booted: bool,
    last_now: Duration,
    velocity: f64,
    position: f64,
    target: i32,
    pending: Option<Rpdo1>,
    last_controlword: u16,
    last_heartbeat: Duration,
    last_rpdo: Option<Duration>,
    rng: ChaCha8Rng,
    over_current: bool,
    heartbeat_loss: bool,
    bus_off: bool,
    drop_p: f64,
    corrupt_p: f64,
    stats: SimDriveStats,
}

impl SimDrive {
    /// A powered-off drive; it powers on at the first [`SimDrive::process`] call.
    pub fn new(cfg: SimDriveConfig) -> Self {
        Self {
            cfg,
            state: State::NotReadyToSwitchOn,
            nmt: NmtState::BootUp,
            powered_at: None,
            booted: false,
            last_now: Duration::ZERO,
            velocity: 0.0,
            position: 0.0,
            target: 0,
            pending: None,
            last_controlword: 0,
            last_heartbeat: Duration::ZERO,
            last_rpdo: None,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            over_current: false,
            heartbeat_loss: false,
            bus_off: false,
            drop_p: 0.0,
            corrupt_p: 0.0,
            stats: SimDriveStats::default(),
        }
    }

    /// The CiA 402 state.
    pub fn state(&self) -> State {
        self.state
    }
    /// The NMT state.
    pub fn nmt_state(&self) -> NmtState {
        self.nmt
    }
    /// Motor velocity, increments/s.
    pub fn velocity(&self) -> f64 {
        self.velocity
    }
    /// Encoder position, increments.
    pub fn position(&self) -> f64 {
        self.position
    }
    /// The target velocity last taken over from RPDO1.
    pub fn target_velocity(&self) -> i32 {
        self.target
    }
    /// Counters.
    pub fn stats(&self) -> SimDriveStats {
        self.stats
    }
    /// The configuration.
    pub fn config(&self) -> &SimDriveConfig {
        &self.cfg
    }

    /// Fault injection: over-current at the next cycle (EMCY 0x2310, fault reaction, then Fault).
    pub fn inject_over_current(&mut self) {
        self.over_current = true;
    }
    /// Fault injection: stop (or resume) producing heartbeats; PDOs go on.
    pub fn set_heartbeat_loss(&mut self, on: bool) {
        self.heartbeat_loss = on;
    }
    /// Fault injection: this node's controller is bus-off: it neither sends nor receives.
    pub fn set_bus_off(&mut self, on: bool) {
        self.bus_off = on;
    }
    /// Fault injection: probability that an outgoing frame is lost.
    pub fn set_drop_probability(&mut self, p: f64) {
        self.drop_p = if p.is_finite() { p.clamp(0.0, 1.0) } else { 0.0 };
    }
    /// Fault injection: probability that an outgoing frame is corrupted (truncated, or sent under a
    /// COB-ID nobody maps).
    pub fn set_corrupt_probability(&mut self, p: f64) {
        self.corrupt_p = if p.is_finite() { p.clamp(0.0, 1.0) } else { 0.0 };
    }

    /// One step at time `now`: motor dynamics since the last call, boot-up, the frames waiting on
    /// `bus`, injected faults, communication-loss reaction and the heartbeat.
    pub fn process<B: CanBus>(&mut self, now: Duration, bus: &mut B) {
        let powered_at = *self.powered_at.get_or_insert(now);
        let dt = now.saturating_sub(self.last_now).as_secs_f64();
        self.last_now = now;
        self.step_motor(dt);

        if !self.booted && now.saturating_sub(powered_at) >= self.cfg.boot_delay {
            self.booted = true;
            self.nmt = NmtState::PreOperational;
            self.state = State::SwitchOnDisabled;
            self.last_heartbeat = now;
            self.tx(bus, canopen::encode_heartbeat(self.cfg.node_id, NmtState::BootUp));
        }

        for _ in 0..MAX_FRAMES_PER_CYCLE {
            let f = match bus.try_recv() {
                Ok(Some(f)) => f,
                _ => break,
            };
            if self.bus_off || !self.booted {
                continue;
            }
            self.handle(now, &f, bus);
        }

        if self.over_current && self.booted {
            self.over_current = false;
            if !self.state.is_fault() {
                self.state = State::FaultReactionActive;
                let e = Emcy {
                    code: canopen::EMCY_OVER_CURRENT,
                    register: canopen::ERR_REG_GENERIC | canopen::ERR_REG_CURRENT,
                    vendor: [0; 5],
                };
                self.tx(bus, canopen::encode_emcy(self.cfg.node_id, &e));
            }
        }

        let comm_lost = !self.cfg.rpdo_timeout.is_zero()
            && self.last_rpdo.is_none_or(|t| now.saturating_sub(t) > self.cfg.rpdo_timeout);
        if self.state == State::OperationEnabled && (comm_lost || self.nmt != NmtState::Operational) {
            self.state = State::QuickStopActive;
            self.stats.comm_loss_stops += 1;
        }

        if self.booted
            && !self.heartbeat_loss
            && now.saturating_sub(self.last_heartbeat) >= self.cfg.heartbeat_period
        {
            self.last_heartbeat = now;
            self.tx(bus, canopen::encode_heartbeat(self.cfg.node_id, self.nmt));
        }
    }

    fn handle<B: CanBus>(&mut self, now: Duration, f: &CanFrame, bus: &mut B) {
        if !f.is_standard_data() {
            return;
        }
        let id = self.cfg.node_id;
        match canopen::classify(f.id()) {
            Service::Nmt => match canopen::decode_nmt(f) {
                Ok((cmd, node)) if node == 0 || node == id => {
                    self.stats.received += 1;
                    self.nmt_command(now, cmd);
                }
                Ok(_) => {}
                Err(_) => self.stats.bad_frames += 1,
            },
            Service::Rpdo1(n) if n == id => {
                self.stats.received += 1;
                match canopen::decode_rpdo1(f) {
                    Ok(p) if self.nmt == NmtState::Operational => {
                        self.pending = Some(p);
                        self.last_rpdo = Some(now);
                    }
                    Ok(_) => {}
                    Err(_) => self.stats.bad_frames += 1,
                }
            }
            Service::Sync if self.nmt == NmtState::Operational => {
                self.stats.received += 1;
                if let Some(p) = self.pending.take() {
                    self.apply(p, bus);
                }
                let sw = self.statusword();
                let t1 = Tpdo1 { statusword: sw, velocity_actual: self.velocity.round() as i32 };
                self.tx(bus, canopen::encode_tpdo1(id, &t1));
                self.tx(bus, canopen::encode_tpdo2(id, self.position.round() as i64 as i32));
            }
            _ => {}
        }
    }

    fn nmt_command(&mut self, now: Duration, cmd: NmtCommand) {
        match cmd {
            NmtCommand::Start => self.nmt = NmtState::Operational,
            NmtCommand::Stop => self.nmt = NmtState::Stopped,
            NmtCommand::EnterPreOperational => self.nmt = NmtState::PreOperational,
            NmtCommand::ResetNode | NmtCommand::ResetCommunication => {
                self.booted = false;
                self.powered_at = Some(now);
                self.nmt = NmtState::BootUp;
                self.pending = None;
                self.last_rpdo = None;
                if cmd == NmtCommand::ResetNode {
                    self.state = State::NotReadyToSwitchOn;
                }
            }
        }
    }

    fn apply<B: CanBus>(&mut self, p: Rpdo1, bus: &mut B) {
        let edge = p.controlword & cia402::CW_FAULT_RESET != 0
            && self.last_controlword & cia402::CW_FAULT_RESET == 0;
        self.last_controlword = p.controlword;
        let before = self.state;
        self.state = cia402::transition(self.state, Command::from_controlword(p.controlword), edge);
        self.target = p.target_velocity;
        if before == State::Fault && self.state != State::Fault {
            self.tx(bus, canopen::encode_emcy(self.cfg.node_id, &Emcy::default()));
        }
    }

    fn statusword(&self) -> u16 {
        let mut sw = self.state.statusword_bits() | cia402::SW_REMOTE;
        if (self.commanded_velocity() - self.velocity).abs() < 1.0 {
            sw |= cia402::SW_TARGET_REACHED;
        }
        sw
    }

    fn commanded_velocity(&self) -> f64 {
        if self.state == State::OperationEnabled {
            f64::from(self.target).clamp(-self.cfg.max_velocity, self.cfg.max_velocity)
        } else {
            0.0
        }
    }

    fn step_motor(&mut self, dt: f64) {
        if dt <= 0.0 {
            return;
        }
        let a = match self.state {
            State::QuickStopActive | State::FaultReactionActive => self.cfg.quick_stop_decel,
            _ => self.cfg.max_accel,
        };
        let dv = (self.commanded_velocity() - self.velocity).clamp(-a * dt, a * dt);
        let v0 = self.velocity;
        self.velocity += dv;
        self.position += 0.5 * (v0 + self.velocity) * dt;
        if self.state == State::FaultReactionActive && self.velocity == 0.0 {
            self.state = State::Fault;
        }
    }

    fn tx<B: CanBus>(&mut self, bus: &mut B, mut f: CanFrame) {
        if self.bus_off {
            return;
        }
        if self.drop_p > 0.0 && self.rng.random_bool(self.drop_p) {
            self.stats.dropped += 1;
            return;
        }
        if self.corrupt_p > 0.0 && self.rng.random_bool(self.corrupt_p) {
            self.stats.corrupted += 1;
            if f.dlc() > 0 && self.rng.random_bool(0.5) {
                f.set_len(f.dlc() - 1);
            } else {
                let d = f.data();
                let mut buf = [0u8; 8];
                buf[..d.len()].copy_from_slice(d);
                // 0x380 + id: TPDO3, not in the base's mapping.
                f = CanFrame::new(0x380 + u16::from(self.cfg.node_id & 0x7F), &buf[..d.len()])
                    .unwrap_or_default();
            }
        }
        match bus.send(&f) {
            Ok(()) => self.stats.sent += 1,
            Err(_) => self.stats.send_errors += 1,
        }
    }
}
