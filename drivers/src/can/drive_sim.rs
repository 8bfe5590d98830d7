//! A simulated CiA 402 drive node that speaks the same protocol on the bus as a real one: NMT slave,
//! heartbeat producer (0x1017), an object dictionary ([`super::drive_od`]) served by an SDO server,
//! PDOs as their communication and mapping parameters say (synchronous or event-driven), an EMCY
//! producer, the CiA 402 state machine ([`super::cia402::transition`]) in profile velocity mode and a
//! motor + encoder with acceleration limits.
//!
//! Out of its box the drive has the dictionary's defaults: no heartbeat, RPDO1 = controlword only,
//! TPDO1 = statusword only (event-driven), RPDO2/TPDO2 disabled, no mode of operation. The master
//! must configure it over SDO before it can drive (see [`super::boot`]).
//!
//! Faults can be injected: over-current (EMCY 0x2310 and the fault reaction), heartbeat loss, silent
//! PDOs (no TPDO answers SYNC; heartbeats go on), bus-off of this node's controller (it goes silent
//! and deaf), dropped or corrupted outgoing frames with a seeded probability, and for boot-up: a
//! silent SDO server, an SDO abort on one object, another device type, and a drive that never boots.
//! Like every stage it is deterministic: time is passed in, randomness comes from a seeded generator
//! in its state, and a cycle allocates nothing.

use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::canopen::{self, Emcy, NmtCommand, NmtState, Service};
use super::cia402::{self, Command, State};
use super::drive_od::{self, SimDictionary, MODE_PROFILE_VELOCITY, PDOS};
use super::frame::{CanBus, CanFrame};
use super::sdo::{self, AbortCode, SdoServer};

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
    /// default base geometry), quick stop 800 000 inc/s^2, boot after 10 ms, RPDO timeout 500 ms.
    /// The heartbeat producer time is the dictionary's (0x1017, 0 out of the box).
    pub fn new(node_id: u8) -> Self {
        Self {
            node_id,
            max_accel: 400_000.0,
            quick_stop_decel: 800_000.0,
            max_velocity: 1.0e7,
            boot_delay: Duration::from_millis(10),
            rpdo_timeout: Duration::from_millis(500),
            seed: u64::from(node_id),
        }
    }
}

/// Counters of a simulated drive.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimDriveStats {
    /// Frames received and addressed to this node (NMT, SYNC, own RPDO, own SDO).
    pub received: u64,
    /// Frames put on the bus.
    pub sent: u64,
    /// Outgoing frames dropped by fault injection.
    pub dropped: u64,
    /// Outgoing frames corrupted by fault injection.
    pub corrupted: u64,
    /// Frames addressed to this node that did not decode (NMT, short RPDO).
    pub bad_frames: u64,
    /// Sends that the bus refused.
    pub send_errors: u64,
    /// Communication-loss quick stops.
    pub comm_loss_stops: u64,
    /// SDO requests served (answered or aborted).
    pub sdo_requests: u64,
    /// SDO downloads (writes) the dictionary accepted.
    pub sdo_writes: u64,
    /// RPDOs taken over that carried a non-zero target velocity.
    pub velocity_rpdos: u64,
    /// RPDOs taken over.
    pub rpdos: u64,
}

/// One received RPDO waiting for the next SYNC.
#[derive(Debug, Clone, Copy, Default)]
struct Pending {
    data: [u8; 8],
    len: u8,
}

/// A simulated CiA 402 velocity-mode drive.
#[derive(Debug)]
pub struct SimDrive {
    cfg: SimDriveConfig,
    od: SimDictionary,
    sdo: SdoServer,
    state: State,
    nmt: NmtState,
    powered_at: Option<Duration>,
    booted: bool,
    last_now: Duration,
    velocity: f64,
    position: f64,
    pending: [Option<Pending>; PDOS],
    last_event_tpdo: [Option<Pending>; PDOS],
    sync_count: [u32; PDOS],
    last_controlword: u16,
    last_heartbeat: Duration,
    last_rpdo: Option<Duration>,
    rng: ChaCha8Rng,
    over_current: bool,
    heartbeat_loss: bool,
    tpdo_silent: bool,
    bus_off: bool,
    drop_p: f64,
    corrupt_p: f64,
    sdo_silent: bool,
    sdo_abort: Option<(u16, u8, AbortCode)>,
    device_type: Option<u32>,
    never_boots: bool,
    stats: SimDriveStats,
}

impl SimDrive {
    /// A powered-off drive; it powers on at the first [`SimDrive::process`] call.
    pub fn new(cfg: SimDriveConfig) -> Self {
        Self {
            cfg,
            od: SimDictionary::new(cfg.node_id),
            sdo: SdoServer::new(cfg.node_id),
            state: State::NotReadyToSwitchOn,
            nmt: NmtState::BootUp,
            powered_at: None,
            booted: false,
            last_now: Duration::ZERO,
            velocity: 0.0,
            position: 0.0,
            pending: [None; PDOS],
            last_event_tpdo: [None; PDOS],
            sync_count: [0; PDOS],
            last_controlword: 0,
            last_heartbeat: Duration::ZERO,
            last_rpdo: None,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            over_current: false,
            heartbeat_loss: false,
            tpdo_silent: false,
            bus_off: false,
            drop_p: 0.0,
            corrupt_p: 0.0,
            sdo_silent: false,
            sdo_abort: None,
            device_type: None,
            never_boots: false,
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
    /// The target velocity 0x60FF last taken over.
    pub fn target_velocity(&self) -> i32 {
        self.od.get(0x60FF, 0) as i32
    }
    /// Counters.
    pub fn stats(&self) -> SimDriveStats {
        self.stats
    }
    /// The configuration.
    pub fn config(&self) -> &SimDriveConfig {
        &self.cfg
    }
    /// The object dictionary (what the master configured).
    pub fn dictionary(&self) -> &SimDictionary {
        &self.od
    }

    /// Fault injection: over-current at the next cycle (EMCY 0x2310, fault reaction, then Fault).
    pub fn inject_over_current(&mut self) {
        self.over_current = true;
    }
    /// Fault injection: stop (or resume) producing heartbeats; PDOs go on.
    pub fn set_heartbeat_loss(&mut self, on: bool) {
        self.heartbeat_loss = on;
    }
    /// Fault injection: stop (or resume) sending TPDOs; heartbeats go on (a drive whose process
    /// data went silent, e.g. its PDO configuration lost).
    pub fn set_tpdo_silent(&mut self, on: bool) {
        self.tpdo_silent = on;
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
    /// Fault injection: the SDO server stops answering (requests time out at the master).
    pub fn set_sdo_silent(&mut self, on: bool) {
        self.sdo_silent = on;
    }
    /// Fault injection: every SDO request for `index:sub` is aborted with `code` (`None` clears).
    pub fn set_sdo_abort(&mut self, abort: Option<(u16, u8, AbortCode)>) {
        self.sdo_abort = abort;
    }
    /// Fault injection: the drive reports `device_type` in 0x1000 (e.g. not CiA 402).
    pub fn set_device_type(&mut self, device_type: u32) {
        self.device_type = Some(device_type);
        self.od.set(0x1000, 0, device_type);
    }
    /// Fault injection: the drive never boots (no boot-up message; it hears nothing).
    pub fn set_never_boots(&mut self, on: bool) {
        self.never_boots = on;
    }

    /// One step at time `now`: motor dynamics since the last call, boot-up, the frames waiting on
    /// `bus`, injected faults, event-driven TPDOs, communication-loss reaction and the heartbeat.
    pub fn process<B: CanBus>(&mut self, now: Duration, bus: &mut B) {
        let powered_at = *self.powered_at.get_or_insert(now);
        let dt = now.saturating_sub(self.last_now).as_secs_f64();
        self.last_now = now;
        self.step_motor(dt);

        if !self.booted && !self.never_boots && now.saturating_sub(powered_at) >= self.cfg.boot_delay {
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

        if self.nmt == NmtState::Operational {
            self.update_process_data();
            for n in 0..PDOS {
                let p = self.od.pdo(true, n);
                if p.valid && p.transmission >= 0xFE {
                    let d = self.assemble(n);
                    let changed = self.last_event_tpdo[n].is_none_or(|l| l.data != d.data || l.len != d.len);
                    if changed {
                        self.last_event_tpdo[n] = Some(d);
                        self.send_tpdo(bus, p.cob_id, d);
                    }
                }
            }
        }

        let period = Duration::from_millis(u64::from(self.od.get(0x1017, 0) as u16));
        if self.booted
            && !self.heartbeat_loss
            && !period.is_zero()
            && now.saturating_sub(self.last_heartbeat) >= period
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
        if f.id() == u32::from(sdo::COB_SDO_RX + u16::from(id)) {
            self.stats.received += 1;
            if self.nmt == NmtState::Stopped || self.sdo_silent {
                return;
            }
            self.stats.sdo_requests += 1;
            let (index, sub) = sdo::decode_mux(f.data());
            let initiate = matches!(f.data().first().map(|b| b >> 5), Some(1 | 2));
            let resp = match self.sdo_abort {
                Some((i, s, code)) if initiate && (i, s) == (index, sub) => {
                    self.sdo.reset();
                    Some(sdo::encode_abort(sdo::COB_SDO_TX + u16::from(id), index, sub, code))
                }
                _ => {
                    let generation = self.od.pdo_generation;
                    let before = self.od.get(0x1017, 0);
                    let r = self.sdo.handle(&mut self.od, f);
                    if r.is_some_and(|r| r.data().first().is_some_and(|b| b >> 5 == 3 || b >> 5 == 1)) {
                        self.stats.sdo_writes += 1;
                    }
                    if self.od.pdo_generation != generation {
                        self.pending = [None; PDOS];
                        self.last_event_tpdo = [None; PDOS];
                        self.sync_count = [0; PDOS];
                    }
                    if self.od.get(0x1017, 0) != before {
                        self.last_heartbeat = now;
                    }
                    r
                }
            };
            if let Some(r) = resp {
                self.tx(bus, r);
            }
            return;
        }
        match canopen::classify(f.id()) {
            Service::Nmt => match canopen::decode_nmt(f) {
                Ok((cmd, node)) if node == 0 || node == id => {
                    self.stats.received += 1;
                    self.nmt_command(now, cmd);
                }
                Ok(_) => {}
                Err(_) => self.stats.bad_frames += 1,
            },
            Service::Sync if self.nmt == NmtState::Operational => {
                self.stats.received += 1;
                for n in 0..PDOS {
                    if let Some(p) = self.pending[n].take() {
                        self.apply(n, p, bus);
                    }
                }
                self.update_process_data();
                for n in 0..PDOS {
                    let p = self.od.pdo(true, n);
                    if !p.valid || p.transmission > 240 {
                        continue;
                    }
                    self.sync_count[n] = self.sync_count[n].wrapping_add(1);
                    if p.transmission == 0 || self.sync_count[n].is_multiple_of(u32::from(p.transmission)) {
                        let d = self.assemble(n);
                        self.send_tpdo(bus, p.cob_id, d);
                    }
                }
            }
            _ => {
                for n in 0..PDOS {
                    let p = self.od.pdo(false, n);
                    if !(p.valid && f.id() == u32::from(p.cob_id)) {
                        continue;
                    }
                    self.stats.received += 1;
                    if self.nmt != NmtState::Operational {
                        return;
                    }
                    let bytes: usize =
                        p.map[..usize::from(p.count)].iter().map(|e| usize::from(*e as u8) / 8).sum();
                    if f.data().len() < bytes {
                        // CiA 301: a PDO shorter than its mapping is not processed (EMCY 0x8210).
                        self.stats.bad_frames += 1;
                        return;
                    }
                    let mut d = [0u8; 8];
                    d[..f.data().len()].copy_from_slice(f.data());
                    let pend = Pending { data: d, len: f.data().len() as u8 };
                    self.last_rpdo = Some(now);
                    if p.transmission <= 240 {
                        self.pending[n] = Some(pend);
                    } else {
                        self.apply(n, pend, bus);
                    }
                    return;
                }
            }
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
                self.pending = [None; PDOS];
                self.last_event_tpdo = [None; PDOS];
                self.sync_count = [0; PDOS];
                self.last_rpdo = None;
                self.sdo.reset();
                self.od.reset();
                if let Some(t) = self.device_type {
                    self.od.set(0x1000, 0, t);
                }
                if cmd == NmtCommand::ResetNode {
                    self.state = State::NotReadyToSwitchOn;
                }
            }
        }
    }

    /// Writes RPDO `n`'s mapped objects from `p`, then runs the state machine on the controlword.
    fn apply<B: CanBus>(&mut self, n: usize, p: Pending, bus: &mut B) {
        let cfg = self.od.pdo(false, n);
        let mut at = 0usize;
        let mut controlword = None;
        for e in &cfg.map[..usize::from(cfg.count)] {
            let (index, sub, bytes) = ((e >> 16) as u16, (e >> 8) as u8, usize::from(*e as u8) / 8);
            let mut b = [0u8; 4];
            b[..bytes].copy_from_slice(&p.data[at..at + bytes]);
            at += bytes;
            let v = u32::from_le_bytes(b);
            self.od.set(index, sub, v);
            if index == 0x6040 {
                controlword = Some(v as u16);
            }
        }
        self.stats.rpdos += 1;
        if self.target_velocity() != 0 {
            self.stats.velocity_rpdos += 1;
        }
        if let Some(cw) = controlword {
            let edge =
                cw & cia402::CW_FAULT_RESET != 0 && self.last_controlword & cia402::CW_FAULT_RESET == 0;
            self.last_controlword = cw;
            let before = self.state;
            self.state = cia402::transition(self.state, Command::from_controlword(cw), edge);
            if before == State::Fault && self.state != State::Fault {
                self.tx(bus, canopen::encode_emcy(self.cfg.node_id, &Emcy::default()));
            }
        }
    }

    /// The drive's process data into the dictionary.
    fn update_process_data(&mut self) {
        let sw = self.statusword();
        self.od.set(0x6041, 0, u32::from(sw));
        self.od.set(0x606C, 0, self.velocity.round() as i32 as u32);
        self.od.set(0x6064, 0, self.position.round() as i64 as i32 as u32);
        self.od.set(0x6061, 0, self.od.get(0x6060, 0));
        let reg = if self.state.is_fault() { canopen::ERR_REG_GENERIC | canopen::ERR_REG_CURRENT } else { 0 };
        self.od.set(0x1001, 0, u32::from(reg));
    }

    /// TPDO `n`'s payload from its mapping.
    fn assemble(&self, n: usize) -> Pending {
        let cfg = self.od.pdo(true, n);
        let mut out = Pending::default();
        let mut at = 0usize;
        for e in &cfg.map[..usize::from(cfg.count)] {
            let (index, sub, bytes) = ((e >> 16) as u16, (e >> 8) as u8, usize::from(*e as u8) / 8);
            if at + bytes > 8 {
                break;
            }
            out.data[at..at + bytes].copy_from_slice(&self.od.get(index, sub).to_le_bytes()[..bytes]);
            at += bytes;
        }
        out.len = at as u8;
        out
    }

    fn send_tpdo<B: CanBus>(&mut self, bus: &mut B, cob: u16, d: Pending) {
        if self.tpdo_silent {
            return;
        }
        if let Ok(f) = CanFrame::new(cob, &d.data[..usize::from(d.len)]) {
            self.tx(bus, f);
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
        let pv = self.od.get(0x6060, 0) as u8 as i8 == MODE_PROFILE_VELOCITY;
        if self.state == State::OperationEnabled && pv {
            f64::from(self.target_velocity()).clamp(-self.cfg.max_velocity, self.cfg.max_velocity)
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

/// The dictionary's entries (for tools and tests that compare it with an EDS).
pub fn dictionary_objects() -> &'static [drive_od::ObjectInfo] {
    &drive_od::OBJECTS
}
