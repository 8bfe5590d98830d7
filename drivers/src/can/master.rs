//! The base driver: a CANopen master for a differential-drive base with two CiA 402 velocity-mode
//! drives.
//!
//! # Units
//! - Commands and odometry: metres, radians, seconds; `v` forward, `w` counter-clockwise.
//! - On the bus: target velocity 0x60FF and velocity actual 0x606C in encoder increments per second at
//!   the motor shaft, position actual 0x6064 in increments (the CiA 402 default "velocity/position units"
//!   with factor 1). `counts_per_rev` is increments per motor revolution (after quadrature), so
//!   increments per metre of wheel travel = `gear_ratio * counts_per_rev / (2 pi wheel_radius_m)`.
//!   `invert_left` / `invert_right` flip a drive's sign for mirrored mounting.
//!
//! # Timing
//! Each [`BaseDriver::process`] call (the loop calls it every cycle, 10 Hz, or faster) reads the frames
//! waiting on the bus, then sends RPDO1 to both drives followed by one SYNC: the drives take the RPDOs
//! over on that SYNC and answer with TPDO1/TPDO2, which the next call reads. Heartbeats are consumed with
//! [`BaseConfig::heartbeat_timeout`] (default 50 ms against the drives' 20 ms producer period: at 10 Hz,
//! a drive that sent no heartbeat since the previous cycle is lost. The consumer is checked once a
//! cycle, so a timeout of a cycle or more would add whole cycles to the stop: with 250 ms, a drive
//! gone silent just after the master's cycle was stopped 300 ms later in simulated time and up to
//! 390 ms later on the wall clock).
//!
//! # The stop path
//! The driver enforces its own command timeout: if no fresh, finite command arrived within
//! [`BaseConfig::command_timeout`] (250 ms), both drives get target velocity 0 and the quick-stop
//! controlword, whatever runs above. A cycle only every 100 ms would send that stop up to a period
//! late, so a real-time loop also wakes at [`BaseDriver::command_lapses_at`] and calls
//! [`BaseDriver::stop_if_command_lapsed`]. That stop clears by itself when fresh commands come
//! back (the watchdog latches, not the driver). A lost heartbeat, a drive in fault, an error EMCY or bus-off
//! also quick-stop both drives, and those latch until [`BaseDriver::request_reset`]. A non-zero velocity
//! is only ever sent while both drives report Operation Enabled, so one wheel never drives alone.
//!
//! # Boot
//! Before anything moves, each drive is booted from its device description ([`super::eds`], a DCF
//! per node): NMT reset communication, boot-up message, 0x1000 device type (profile 402) and 0x1018
//! identity read over SDO, then heartbeat producer time, PDO communication and mapping (disabled ->
//! mapped -> enabled) and mode of operation written over SDO ([`super::boot`]). One SDO exchange per
//! drive per cycle, both drives in parallel; nothing blocks. Only when every drive is configured does
//! the master send NMT start, RPDOs and SYNC: until then not a single PDO goes on the bus, and a boot
//! that fails (SDO abort or timeout, wrong device type or identity, no boot-up message) latches
//! [`STOP_BOOT`] with the error ([`StopCause::BootFailed`]) and leaves the wheels untouched. A drive
//! that sends a boot-up message after it was started lost its configuration: both drives are
//! stopped ([`StopCause::DriveRebooted`], latched), the drive is configured again and started.
//!
//! # TPDO freshness
//! The drives answer every SYNC with TPDO1. A started, operational drive whose TPDO1 did not arrive
//! since the previous cycle's SYNC is stale: both drives are quick-stopped in that very cycle
//! ([`STOP_PDO_STALE`], not latched: it clears when the drive answers again), well before its
//! heartbeat would time out, and also when its heartbeats go on but its process data does not.
//!
//! # Why hand-written
//! There is no mature CANopen master crate for Rust that covers NMT, SYNC, PDO, heartbeat consumption,
//! EMCY, SDO boot-up and CiA 402 without allocation and without owning the clock and the socket
//! (`canopen-rs` 0.6 is a young single-author protocol stack without timeouts or a master; see
//! [`super::sdo`]); the subset the base needs is small, so it is written here.

use std::time::Duration;

use thiserror::Error;

use super::boot::{BootError, BootTimeouts, DriveBoot};
use super::canopen::{self, DecodeError, Emcy, NmtCommand, NmtState, Rpdo1, Service};
use super::cia402::{self, Goal, State};
use super::eds::{DeviceConfig, EdsError};
use super::frame::{BusError, CanBus, CanFrame, ERR_CLASS_BUSOFF};
use super::sdo::COB_SDO_TX;

/// Most frames one [`BaseDriver::process`] call reads (bounds the cycle's work); the rest wait.
pub const MAX_FRAMES_PER_CYCLE: usize = 64;
/// Index of the left drive in per-drive arrays.
pub const LEFT: usize = 0;
/// Index of the right drive in per-drive arrays.
pub const RIGHT: usize = 1;

/// Stop flag: no fresh command within the command timeout.
pub const STOP_COMMAND_TIMEOUT: u32 = 1 << 0;
/// Stop flag (latched): a drive's heartbeat timed out.
pub const STOP_HEARTBEAT_LOST: u32 = 1 << 1;
/// Stop flag (latched): a drive reported fault (statusword) or an error EMCY.
pub const STOP_DRIVE_FAULT: u32 = 1 << 2;
/// Stop flag (latched): the bus is (or was) off.
pub const STOP_BUS_OFF: u32 = 1 << 3;
/// Stop flag: the drives are not (yet) both in Operation Enabled.
pub const STOP_NOT_ENABLED: u32 = 1 << 4;
/// Stop flag: the owner asked for the drives to be stopped ([`BaseDriver::set_nmt_stop`]).
pub const STOP_REQUESTED: u32 = 1 << 5;
/// Stop flag: the drives are being booted (configured over SDO); no PDO has been sent yet.
pub const STOP_BOOTING: u32 = 1 << 6;
/// Stop flag (latched): a drive's boot failed, or a started drive rebooted and lost its configuration.
pub const STOP_BOOT: u32 = 1 << 7;
/// Stop flag: a started drive did not answer the last SYNC with its TPDO1.
pub const STOP_PDO_STALE: u32 = 1 << 8;
/// The latched stop flags.
pub const STOP_LATCHED: u32 = STOP_HEARTBEAT_LOST | STOP_DRIVE_FAULT | STOP_BUS_OFF | STOP_BOOT;

/// Info flag: this cycle's command was not finite and was ignored.
pub const INFO_COMMAND_REJECTED: u32 = 1 << 0;
/// Info flag: the wheel speeds were scaled down to the wheel speed limit.
pub const INFO_SPEED_LIMITED: u32 = 1 << 1;

/// The command the base follows: body velocities. The runtime issue replaces this with its
/// `SafeCommand` message (the safety governor's output); the layout is the same.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BaseCommand {
    /// Forward velocity, m/s.
    pub v: f32,
    /// Yaw rate, rad/s, counter-clockwise.
    pub w: f32,
}

/// Configuration of the base.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseConfig {
    /// CANopen node id of the left drive.
    pub left_node: u8,
    /// CANopen node id of the right drive.
    pub right_node: u8,
    /// Wheel radius, m.
    pub wheel_radius_m: f32,
    /// Distance between the wheel contact points, m.
    pub track_width_m: f32,
    /// Motor revolutions per wheel revolution.
    pub gear_ratio: f32,
    /// Encoder increments per motor revolution.
    pub counts_per_rev: u32,
    /// Flip the left drive's sign.
    pub invert_left: bool,
    /// Flip the right drive's sign.
    pub invert_right: bool,
    /// Largest wheel surface speed, m/s; faster wheel pairs are scaled down together (curvature kept).
    pub max_wheel_speed_mps: f32,
    /// No fresh command for this long means quick stop.
    pub command_timeout: Duration,
    /// Heartbeat consumer timeout.
    pub heartbeat_timeout: Duration,
    /// Boot-up and SDO timeouts, in cycles.
    pub boot: BootTimeouts,
}

impl Default for BaseConfig {
    /// Nodes 1 (left) and 2 (right), 0.1 m wheels, 0.5 m track, 20:1 gear, 4096 increments/rev,
    /// 1.5 m/s wheel limit, 250 ms command timeout, 50 ms heartbeat consumer timeout.
    fn default() -> Self {
        Self {
            left_node: 1,
            right_node: 2,
            wheel_radius_m: 0.1,
            track_width_m: 0.5,
            gear_ratio: 20.0,
            counts_per_rev: 4096,
            invert_left: false,
            invert_right: false,
            max_wheel_speed_mps: 1.5,
            command_timeout: Duration::from_millis(250),
            heartbeat_timeout: Duration::from_millis(50),
            boot: BootTimeouts::default(),
        }
    }
}

/// A configuration the driver refuses.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConfigError {
    /// A device description that does not parse or cannot be used.
    #[error("node {node}: device description: {error}")]
    Description {
        /// The node.
        node: u8,
        /// What is wrong with it.
        error: EdsError,
    },
    /// A device description whose PDO layout or parameters the master cannot work with.
    #[error("node {node}: device description: {what}")]
    Layout {
        /// The node.
        node: u8,
        /// What is wrong.
        what: &'static str,
    },
    /// A node id outside 1..=127.
    #[error(transparent)]
    NodeId(#[from] canopen::BadNodeId),
    /// Both drives on the same node id.
    #[error("left and right drive share node id {0}")]
    SameNode(u8),
    /// A geometric or gear parameter that is not finite and positive.
    #[error("{name} must be finite and > 0, got {value}")]
    NotPositive {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f32,
    },
    /// A zero timeout.
    #[error("{0} must be > 0")]
    ZeroTimeout(&'static str),
}

impl BaseConfig {
    /// Checks the configuration.
    pub fn validate(&self) -> Result<(), ConfigError> {
        canopen::check_node_id(self.left_node)?;
        canopen::check_node_id(self.right_node)?;
        if self.left_node == self.right_node {
            return Err(ConfigError::SameNode(self.left_node));
        }
        for (name, value) in [
            ("wheel_radius_m", self.wheel_radius_m),
            ("track_width_m", self.track_width_m),
            ("gear_ratio", self.gear_ratio),
            ("counts_per_rev", self.counts_per_rev as f32),
            ("max_wheel_speed_mps", self.max_wheel_speed_mps),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigError::NotPositive { name, value });
            }
        }
        if self.command_timeout.is_zero() {
            return Err(ConfigError::ZeroTimeout("command_timeout"));
        }
        if self.heartbeat_timeout.is_zero() {
            return Err(ConfigError::ZeroTimeout("heartbeat_timeout"));
        }
        if self.boot.boot_up_cycles == 0 || self.boot.sdo_cycles == 0 {
            return Err(ConfigError::ZeroTimeout("boot timeouts"));
        }
        Ok(())
    }

    /// Checks that booting `node` with `dc` gives the PDO layout the master's codec reads
    /// ([`super::canopen`]) and a heartbeat the consumer can supervise.
    pub fn check_description(&self, node: u8, dc: &DeviceConfig) -> Result<(), ConfigError> {
        let bad = |what| Err(ConfigError::Layout { node, what });
        if dc.device_type & 0xFFFF != u32::from(super::boot::PROFILE_402) {
            return bad("0x1000 device type is not CiA 402");
        }
        let id = u16::from(node);
        let synchronous = |t: Option<u32>| t.is_some_and(|t| (1..=240).contains(&t));
        match dc.pdo_with_cob(false, canopen::COB_RPDO1 + id) {
            Some((_, t, m)) if m[..] == [0x6040_0010, 0x60FF_0020] && synchronous(t) => {}
            Some(_) => {
                return bad("the RPDO on 0x200+id must map 0x6040 (16 bit), 0x60FF (32 bit), synchronous")
            }
            None => return bad("no valid RPDO on COB-ID 0x200+id"),
        }
        match dc.pdo_with_cob(true, canopen::COB_TPDO1 + id) {
            Some((_, Some(1), m)) if m[..] == [0x6041_0010, 0x606C_0020] => {}
            Some(_) => {
                return bad(
                    "the TPDO on 0x180+id must map 0x6041 (16 bit), 0x606C (32 bit), transmission type 1",
                )
            }
            None => return bad("no valid TPDO on COB-ID 0x180+id"),
        }
        match dc.pdo_with_cob(true, canopen::COB_TPDO2 + id) {
            Some((_, Some(1), m)) if m[..] == [0x6064_0020] => {}
            Some(_) => return bad("the TPDO on 0x280+id must map 0x6064 (32 bit), transmission type 1"),
            None => return bad("no valid TPDO on COB-ID 0x280+id"),
        }
        if dc.final_value(0x6060, 0) != Some(3) {
            return bad("0x6060 modes of operation must be set to 3 (profile velocity)");
        }
        match dc.final_value(0x1017, 0) {
            Some(ms) if ms > 0 && u128::from(ms) < self.heartbeat_timeout.as_millis() => Ok(()),
            _ => bad("0x1017 heartbeat producer time must be set, above 0 and below the consumer timeout"),
        }
    }

    /// Encoder increments per metre of wheel travel.
    pub fn counts_per_metre(&self) -> f64 {
        f64::from(self.gear_ratio) * f64::from(self.counts_per_rev)
            / (std::f64::consts::TAU * f64::from(self.wheel_radius_m))
    }

    /// Target velocities (increments/s, signs applied) for body velocities `(v, w)`, and whether they
    /// had to be scaled to the wheel speed limit. Non-finite input gives zero.
    pub fn wheel_targets(&self, v: f32, w: f32) -> ([i32; 2], bool) {
        if !(v.is_finite() && w.is_finite()) {
            return ([0, 0], false);
        }
        let half = 0.5 * f64::from(self.track_width_m);
        let (mut l, mut r) = (f64::from(v) - f64::from(w) * half, f64::from(v) + f64::from(w) * half);
        let m = l.abs().max(r.abs());
        let lim = f64::from(self.max_wheel_speed_mps);
        let limited = m > lim;
        if limited {
            l *= lim / m;
            r *= lim / m;
        }
        let k = self.counts_per_metre();
        let conv = |s: f64, inv: bool| {
            let c = (s * k * if inv { -1.0 } else { 1.0 }).round();
            c.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
        };
        ([conv(l, self.invert_left), conv(r, self.invert_right)], limited)
    }

    fn sign(&self, side: usize) -> f64 {
        let inv = if side == LEFT { self.invert_left } else { self.invert_right };
        if inv {
            -1.0
        } else {
            1.0
        }
    }
}

/// A frame or bus condition the driver counted (the most recent is kept in [`BaseState`]'s owner).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum CanError {
    /// A frame for one of our services that does not decode.
    #[error("malformed frame: {0}")]
    Malformed(#[from] DecodeError),
    /// A statusword whose state bits the standard does not define.
    #[error("node {node}: undefined statusword {statusword:#06x}")]
    BadStatusword {
        /// The node.
        node: u8,
        /// The statusword.
        statusword: u16,
    },
    /// A frame that belongs to none of our services (foreign COB-ID, other node, extended id, RTR).
    #[error("unknown frame, id {0:#x}")]
    Unknown(u32),
    /// The bus refused a send or a receive.
    #[error("bus: {0}")]
    Bus(#[from] BusError),
}

/// Why the base is stopped (the first latched cause, or the command timeout).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopCause {
    /// No fresh command within the command timeout.
    CommandTimeout,
    /// A drive's heartbeat timed out.
    HeartbeatLost {
        /// The drive's node id.
        node: u8,
    },
    /// A drive reported an error EMCY or a fault state.
    DriveFault {
        /// The drive's node id.
        node: u8,
        /// EMCY error code (0 if only the statusword showed the fault).
        code: u16,
        /// EMCY error register.
        register: u8,
    },
    /// The bus went off.
    BusOff,
    /// A drive's boot failed: it was not started and no PDO was sent.
    BootFailed {
        /// Why (names the node and, for SDO, the object and abort code).
        error: BootError,
    },
    /// A started drive sent a boot-up message: it lost its configuration and is configured again.
    DriveRebooted {
        /// The drive's node id.
        node: u8,
    },
    /// A started drive did not answer the last SYNC (its TPDO1 is stale).
    PdoStale {
        /// The drive's node id.
        node: u8,
    },
}

/// Pose and velocities integrated from the drives' feedback.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Odometry {
    /// x in the odometry frame, m.
    pub x: f32,
    /// y in the odometry frame, m.
    pub y: f32,
    /// Heading, rad in (-pi, pi].
    pub heading: f32,
    /// Forward velocity from velocity actual, m/s.
    pub v: f32,
    /// Yaw rate from velocity actual, rad/s.
    pub w: f32,
}

/// Counters of the driver.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CanCounters {
    /// Frames received.
    pub rx_frames: u64,
    /// Frames sent.
    pub tx_frames: u64,
    /// Frames of no service of ours.
    pub unknown_frames: u64,
    /// Frames of our services that did not decode (length, undefined statusword).
    pub malformed_frames: u64,
    /// Sends the bus refused.
    pub tx_errors: u64,
    /// Receives the bus refused.
    pub rx_errors: u64,
    /// EMCY frames received.
    pub emcy_frames: u64,
    /// Times the bus went off.
    pub bus_off_events: u64,
    /// Commands rejected as non-finite.
    pub rejected_commands: u64,
    /// Cycles in which the command timeout held the base stopped.
    pub timeout_cycles: u64,
    /// Quick stops sent between cycles because the command lapsed there
    /// ([`BaseDriver::stop_if_command_lapsed`]).
    pub lapse_stops: u64,
    /// SDO frames received (boot and diagnostics).
    pub sdo_frames: u64,
    /// Cycles in which a started drive's TPDO1 was stale.
    pub stale_cycles: u64,
    /// Times a started drive rebooted.
    pub drive_reboots: u64,
}

/// Per-drive view in [`BaseState`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriveView {
    /// Node id.
    pub node: u8,
    /// NMT state from the last heartbeat.
    pub nmt: NmtState,
    /// CiA 402 state from the last statusword.
    pub state: State,
    /// Has a heartbeat been seen?
    pub alive: bool,
    /// Last statusword.
    pub statusword: u16,
    /// Controlword sent this cycle.
    pub controlword: u16,
    /// Target velocity sent this cycle, increments/s.
    pub target_velocity: i32,
    /// Last velocity actual, increments/s.
    pub velocity_actual: i32,
    /// Last position actual, increments.
    pub position_actual: i32,
    /// Last EMCY.
    pub last_emcy: Emcy,
    /// Configured by the boot (and started once both are).
    pub configured: bool,
}

/// What the driver reports every cycle.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BaseState {
    /// Odometry.
    pub odom: Odometry,
    /// `STOP_*` flags in force this cycle; 0 means the base follows the command.
    pub stop_flags: u32,
    /// `INFO_*` flags of this cycle.
    pub info_flags: u32,
    /// Left and right drive ([`LEFT`], [`RIGHT`]).
    pub drives: [DriveView; 2],
    /// Counters.
    pub counters: CanCounters,
}

impl BaseState {
    /// Is any stop in force?
    pub fn stopped(&self) -> bool {
        self.stop_flags != 0
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Link {
    view: DriveView,
    last_heartbeat: Option<Duration>,
    state_known: bool,
    pos_base: Option<i32>,
    pos_fresh: bool,
    /// A TPDO1 arrived since the last SYNC.
    tpdo_since_sync: bool,
    /// A TPDO1 arrived since the drive was started (freshness is checked from then on).
    tpdo_armed: bool,
    /// Configured this cycle: send NMT start now, without waiting for its next heartbeat.
    start_now: bool,
}

/// The base driver stage: built once, then [`BaseDriver::process`] every cycle.
#[derive(Debug)]
pub struct BaseDriver {
    cfg: BaseConfig,
    links: [Link; 2],
    boots: [DriveBoot; 2],
    started: bool,
    sync_sent: bool,
    stale: Option<u8>,
    last_command: Option<(Duration, BaseCommand)>,
    /// [`BaseDriver::stop_if_command_lapsed`] stopped the drives on `last_command`: it stays
    /// lapsed until a new command arrives, even if a late cycle's time still finds it fresh.
    lapsed: bool,
    latched: u32,
    cause: Option<StopCause>,
    last_error: Option<CanError>,
    reset_pending: bool,
    rearm: bool,
    nmt_stop: bool,
    cycle: u64,
    odom_x: f64,
    odom_y: f64,
    odom_heading: f64,
    counters: CanCounters,
    state: BaseState,
}

impl BaseDriver {
    /// Builds the driver for two simulated drives: both booted from the built-in DCF
    /// ([`super::eds::BASE_DRIVE_DCF`], parsed here).
    pub fn new(cfg: BaseConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let dc =
            |node| DeviceConfig::sim_drive(node).map_err(|error| ConfigError::Description { node, error });
        Self::with_devices(cfg, [dc(cfg.left_node)?, dc(cfg.right_node)?])
    }

    /// Builds the driver with each drive's boot configuration (left, right), e.g. from
    /// [`DeviceConfig::from_dcf`] of the file the robot configuration names for the node.
    pub fn with_devices(cfg: BaseConfig, devices: [DeviceConfig; 2]) -> Result<Self, ConfigError> {
        cfg.validate()?;
        cfg.check_description(cfg.left_node, &devices[LEFT])?;
        cfg.check_description(cfg.right_node, &devices[RIGHT])?;
        let mut links = [Link::default(); 2];
        links[LEFT].view.node = cfg.left_node;
        links[RIGHT].view.node = cfg.right_node;
        let [l, r] = devices;
        Ok(Self {
            cfg,
            links,
            boots: [DriveBoot::new(cfg.left_node, l, cfg.boot), DriveBoot::new(cfg.right_node, r, cfg.boot)],
            started: false,
            sync_sent: false,
            stale: None,
            last_command: None,
            lapsed: false,
            latched: 0,
            cause: None,
            last_error: None,
            reset_pending: false,
            rearm: false,
            nmt_stop: false,
            cycle: 0,
            odom_x: 0.0,
            odom_y: 0.0,
            odom_heading: 0.0,
            counters: CanCounters::default(),
            state: BaseState::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &BaseConfig {
        &self.cfg
    }
    /// The state reported by the last cycle.
    pub fn state(&self) -> &BaseState {
        &self.state
    }
    /// Why the base is stopped: the first latched cause, else a stale drive, else the command
    /// timeout if it holds.
    pub fn cause(&self) -> Option<StopCause> {
        self.cause.or(self.stale.map(|node| StopCause::PdoStale { node })).or(
            if self.state.stop_flags & STOP_COMMAND_TIMEOUT != 0 {
                Some(StopCause::CommandTimeout)
            } else {
                None
            },
        )
    }
    /// The boot of drive `side` ([`LEFT`], [`RIGHT`]).
    pub fn boot(&self, side: usize) -> &DriveBoot {
        &self.boots[side.min(1)]
    }
    /// Have both drives been configured and started?
    pub fn started(&self) -> bool {
        self.started
    }
    /// The most recent counted frame or bus error.
    pub fn last_error(&self) -> Option<CanError> {
        self.last_error
    }

    /// Clears the latched stop causes and fault-resets drives in Fault. Heartbeat supervision is
    /// re-armed: each drive must send a new heartbeat within the heartbeat timeout, and the base does not
    /// move before both have. A cause that still holds (heartbeat still missing, bus still off) latches
    /// again.
    pub fn request_reset(&mut self) {
        self.latched = 0;
        self.cause = None;
        self.reset_pending = true;
        self.rearm = true;
        for b in self.boots.iter_mut().filter(|b| b.error().is_some()) {
            b.restart();
        }
    }

    /// Asks for the drives to be disabled and put into NMT Stopped (true), or started again (false).
    pub fn set_nmt_stop(&mut self, stop: bool) {
        self.nmt_stop = stop;
    }

    fn latch(&mut self, flag: u32, cause: StopCause) {
        self.latched |= flag;
        if self.cause.is_none() {
            self.cause = Some(cause);
        }
    }

    fn side_of(&self, node: u8) -> Option<usize> {
        if node == self.cfg.left_node {
            Some(LEFT)
        } else if node == self.cfg.right_node {
            Some(RIGHT)
        } else {
            None
        }
    }

    fn count_error(&mut self, e: CanError) {
        match e {
            CanError::Unknown(_) => self.counters.unknown_frames += 1,
            CanError::Malformed(_) | CanError::BadStatusword { .. } => self.counters.malformed_frames += 1,
            CanError::Bus(_) => {}
        }
        self.last_error = Some(e);
    }

    fn bus_off(&mut self) {
        if self.latched & STOP_BUS_OFF == 0 {
            self.counters.bus_off_events += 1;
        }
        self.latch(STOP_BUS_OFF, StopCause::BusOff);
    }

    fn handle<B: CanBus>(&mut self, now: Duration, f: &CanFrame, bus: &mut B) {
        self.counters.rx_frames += 1;
        if f.is_error() {
            if f.id() & ERR_CLASS_BUSOFF != 0 {
                self.bus_off();
            }
            self.last_error = Some(CanError::Bus(BusError::Controller(f.id())));
            return;
        }
        if !f.is_standard_data() {
            self.count_error(CanError::Unknown(f.id()));
            return;
        }
        if (0x581..=0x5FF).contains(&f.id()) {
            match self.side_of((f.id() - u32::from(COB_SDO_TX)) as u8) {
                Some(side) => {
                    self.counters.sdo_frames += 1;
                    if let Some(out) = self.boots[side].on_frame(f) {
                        self.send(bus, &out);
                    }
                }
                None => self.count_error(CanError::Unknown(f.id())),
            }
            return;
        }
        let (side, service) = match canopen::classify(f.id()) {
            s @ (Service::Emcy(n) | Service::Tpdo1(n) | Service::Tpdo2(n) | Service::Heartbeat(n)) => {
                match self.side_of(n) {
                    Some(side) => (side, s),
                    None => return self.count_error(CanError::Unknown(f.id())),
                }
            }
            _ => return self.count_error(CanError::Unknown(f.id())),
        };
        let node = self.links[side].view.node;
        match service {
            Service::Heartbeat(_) => match canopen::decode_heartbeat(f) {
                Ok(s) => {
                    if s == NmtState::BootUp && self.links[side].view.configured {
                        // Started and now booted again: its configuration is gone.
                        self.counters.drive_reboots += 1;
                        self.latch(STOP_BOOT, StopCause::DriveRebooted { node });
                        let l = &mut self.links[side];
                        l.view.configured = false;
                        l.last_heartbeat = None;
                        l.tpdo_armed = false;
                        l.state_known = false;
                        if let Some(out) = self.boots[side].reconfigure() {
                            self.send(bus, &out);
                        }
                    } else if let Some(out) = self.boots[side].on_frame(f) {
                        self.send(bus, &out);
                    }
                    let l = &mut self.links[side];
                    l.view.nmt = s;
                    if l.view.configured {
                        l.view.alive = true;
                        l.last_heartbeat = Some(now);
                    }
                }
                Err(e) => self.count_error(e.into()),
            },
            Service::Tpdo1(_) => match canopen::decode_tpdo1(f) {
                Ok(p) => match State::from_statusword(p.statusword) {
                    Some(s) => {
                        let l = &mut self.links[side];
                        l.view.statusword = p.statusword;
                        l.view.state = s;
                        l.view.velocity_actual = p.velocity_actual;
                        l.state_known = true;
                        l.tpdo_since_sync = true;
                        l.tpdo_armed = true;
                    }
                    None => self.count_error(CanError::BadStatusword { node, statusword: p.statusword }),
                },
                Err(e) => self.count_error(e.into()),
            },
            Service::Tpdo2(_) => match canopen::decode_tpdo2(f) {
                Ok(pos) => {
                    let l = &mut self.links[side];
                    l.view.position_actual = pos;
                    l.pos_fresh = true;
                }
                Err(e) => self.count_error(e.into()),
            },
            Service::Emcy(_) => match canopen::decode_emcy(f) {
                Ok(e) => {
                    self.counters.emcy_frames += 1;
                    self.links[side].view.last_emcy = e;
                    if e.code != canopen::EMCY_NO_ERROR {
                        self.latch(
                            STOP_DRIVE_FAULT,
                            StopCause::DriveFault { node, code: e.code, register: e.register },
                        );
                    }
                }
                Err(e) => self.count_error(e.into()),
            },
            _ => {}
        }
    }

    fn integrate_odometry(&mut self) {
        if !(self.links[LEFT].pos_fresh && self.links[RIGHT].pos_fresh) {
            return;
        }
        let k = self.cfg.counts_per_metre();
        let mut d = [0.0f64; 2];
        for (side, l) in self.links.iter_mut().enumerate() {
            l.pos_fresh = false;
            let pos = l.view.position_actual;
            if let Some(base) = l.pos_base {
                d[side] = f64::from(pos.wrapping_sub(base)) / k * self.cfg.sign(side);
            }
            l.pos_base = Some(pos);
        }
        let ds = 0.5 * (d[LEFT] + d[RIGHT]);
        let dth = (d[RIGHT] - d[LEFT]) / f64::from(self.cfg.track_width_m);
        let mid = self.odom_heading + 0.5 * dth;
        self.odom_x += ds * mid.cos();
        self.odom_y += ds * mid.sin();
        let h = (self.odom_heading + dth).rem_euclid(std::f64::consts::TAU);
        self.odom_heading = if h > std::f64::consts::PI { h - std::f64::consts::TAU } else { h };
    }

    fn send<B: CanBus>(&mut self, bus: &mut B, f: &CanFrame) {
        match bus.send(f) {
            Ok(()) => self.counters.tx_frames += 1,
            Err(BusError::BusOff) => {
                self.counters.tx_errors += 1;
                self.last_error = Some(CanError::Bus(BusError::BusOff));
                self.bus_off();
            }
            Err(e) => {
                self.counters.tx_errors += 1;
                self.last_error = Some(CanError::Bus(e));
            }
        }
    }

    /// When the command the drives are moving on lapses (its arrival plus the command timeout), if
    /// they were last sent a non-zero target; `None` when they are already commanded to stand still.
    /// The loop uses it to wake between cycles at exactly that instant.
    pub fn command_lapses_at(&self) -> Option<Duration> {
        let moving = self.links.iter().any(|l| l.view.target_velocity != 0);
        match self.last_command {
            Some((t, _)) if moving && !self.lapsed => Some(t + self.cfg.command_timeout),
            _ => None,
        }
    }

    /// Enforces the command timeout between cycles: if at `now` the drives are still moving on a
    /// command older than the timeout, sends both the quick-stop controlword with target 0, and a
    /// SYNC so they take it over at once, and returns true. Otherwise sends nothing. A loop that
    /// calls [`BaseDriver::process`] only every 100 ms would otherwise stop the wheels up to one
    /// period after the timeout; waking at [`BaseDriver::command_lapses_at`] makes the bound the
    /// timeout itself. Reads no frames (the next cycle does) and never allocates.
    pub fn stop_if_command_lapsed<B: CanBus>(&mut self, now: Duration, bus: &mut B) -> bool {
        if self.command_lapses_at().is_none_or(|t| now < t) {
            return false;
        }
        for side in [LEFT, RIGHT] {
            let l = self.links[side];
            let state = if l.state_known { l.view.state } else { State::SwitchOnDisabled };
            let controlword = cia402::next_controlword(state, Goal::QuickStop, self.cycle);
            let p = Rpdo1 { controlword, target_velocity: 0 };
            self.send(bus, &canopen::encode_rpdo1(l.view.node, &p));
            let v = &mut self.links[side].view;
            v.controlword = controlword;
            v.target_velocity = 0;
        }
        self.send(bus, &canopen::encode_sync());
        self.counters.lapse_stops += 1;
        self.lapsed = true;
        true
    }

    /// Is a drive still being booted (configured over SDO, no failure yet)?
    pub fn booting(&self) -> bool {
        self.links.iter().zip(&self.boots).any(|(l, b)| !l.view.configured && b.error().is_none())
    }

    /// Reads and handles up to [`MAX_FRAMES_PER_CYCLE`] frames; returns how many.
    fn read_frames<B: CanBus>(&mut self, now: Duration, bus: &mut B) -> usize {
        let mut n = 0;
        for _ in 0..MAX_FRAMES_PER_CYCLE {
            match bus.try_recv() {
                Ok(Some(f)) => {
                    n += 1;
                    self.handle(now, &f, bus);
                }
                Ok(None) => break,
                Err(BusError::BusOff) => {
                    self.counters.rx_errors += 1;
                    self.last_error = Some(CanError::Bus(BusError::BusOff));
                    self.bus_off();
                    break;
                }
                Err(e) => {
                    self.counters.rx_errors += 1;
                    self.last_error = Some(CanError::Bus(e));
                    break;
                }
            }
        }
        n
    }

    /// One cycle at time `now` with this cycle's command (`None` if no fresh command arrived): reads
    /// the bus, supervises heartbeats and faults, and sends RPDO1 to both drives and a SYNC. Never
    /// blocks, never allocates, never reads a clock.
    pub fn process<B: CanBus>(&mut self, now: Duration, cmd: Option<BaseCommand>, bus: &mut B) -> BaseState {
        self.cycle += 1;
        let mut info = 0;
        if self.rearm {
            self.rearm = false;
            for l in self.links.iter_mut().filter(|l| l.last_heartbeat.is_some()) {
                l.last_heartbeat = Some(now);
                l.view.alive = false;
            }
        }

        self.read_frames(now, bus);
        self.integrate_odometry();

        // Boot: one step per drive not yet configured; a failure latches and nothing is started.
        for side in [LEFT, RIGHT] {
            if self.links[side].view.configured {
                continue;
            }
            if let Some(out) = self.boots[side].step() {
                self.send(bus, &out);
            }
            if let Some(error) = self.boots[side].error() {
                self.latch(STOP_BOOT, StopCause::BootFailed { error });
            } else if self.boots[side].ready() && (self.started || self.boots.iter().all(|b| b.ready())) {
                // Configured: heartbeat supervision starts now (the drive produces them since
                // 0x1017 was written).
                let l = &mut self.links[side];
                l.view.configured = true;
                l.last_heartbeat = Some(now);
                l.tpdo_armed = false;
                l.start_now = true;
            }
        }
        if !self.started && self.links.iter().all(|l| l.view.configured) {
            self.started = true;
        }

        // TPDO freshness: every started, operational drive answered the last SYNC.
        self.stale = None;
        for side in [LEFT, RIGHT] {
            let l = &mut self.links[side];
            let checked = self.started
                && l.view.configured
                && l.tpdo_armed
                && self.sync_sent
                && !self.nmt_stop
                && l.view.nmt == NmtState::Operational;
            if checked && !l.tpdo_since_sync && self.stale.is_none() {
                self.stale = Some(l.view.node);
            }
            l.tpdo_since_sync = false;
        }
        if self.stale.is_some() {
            self.counters.stale_cycles += 1;
        }

        for side in [LEFT, RIGHT] {
            let l = self.links[side];
            let node = l.view.node;
            if !l.view.configured {
                continue;
            }
            if let Some(t) = l.last_heartbeat {
                if now.saturating_sub(t) > self.cfg.heartbeat_timeout {
                    self.latch(STOP_HEARTBEAT_LOST, StopCause::HeartbeatLost { node });
                }
            }
            if l.state_known && l.view.state.is_fault() && !self.reset_pending {
                let e = l.view.last_emcy;
                self.latch(
                    STOP_DRIVE_FAULT,
                    StopCause::DriveFault { node, code: e.code, register: e.register },
                );
            }
        }
        if self.reset_pending
            && self.links.iter().all(|l| !(l.state_known && l.view.state.is_fault()))
            && self.latched == 0
        {
            self.reset_pending = false;
        }

        if let Some(c) = cmd {
            if c.v.is_finite() && c.w.is_finite() {
                self.last_command = Some((now, c));
                self.lapsed = false;
            } else {
                self.counters.rejected_commands += 1;
                info |= INFO_COMMAND_REJECTED;
            }
        }
        let fresh = match self.last_command {
            Some((t, c)) if !self.lapsed && now.saturating_sub(t) < self.cfg.command_timeout => Some(c),
            _ => None,
        };

        let both_enabled =
            self.links.iter().all(|l| l.view.alive && l.state_known && l.view.state.is_enabled());
        let mut stop = self.latched;
        let booting = !(self.started && self.links.iter().all(|l| l.view.configured));
        if booting {
            stop |= STOP_BOOTING;
        }
        if self.stale.is_some() {
            stop |= STOP_PDO_STALE;
        }
        if fresh.is_none() {
            stop |= STOP_COMMAND_TIMEOUT;
            self.counters.timeout_cycles += 1;
        }
        if self.nmt_stop {
            stop |= STOP_REQUESTED;
        }
        let goal = if self.nmt_stop {
            Goal::Disable
        } else if stop != 0 {
            Goal::QuickStop
        } else if self.reset_pending {
            Goal::FaultReset
        } else {
            Goal::Enable
        };
        if !both_enabled {
            stop |= STOP_NOT_ENABLED;
        }

        let targets = match fresh {
            Some(c) if stop == 0 => {
                let (t, limited) = self.cfg.wheel_targets(c.v, c.w);
                if limited {
                    info |= INFO_SPEED_LIMITED;
                }
                t
            }
            _ => [0, 0],
        };

        for side in [LEFT, RIGHT] {
            let l = self.links[side];
            let node = l.view.node;
            if !(self.started && l.view.configured) {
                // Never a PDO to a drive that is not configured.
                let v = &mut self.links[side].view;
                v.controlword = 0;
                v.target_velocity = 0;
                continue;
            }
            if (l.view.alive || l.start_now)
                && !self.nmt_stop
                && matches!(l.view.nmt, NmtState::BootUp | NmtState::PreOperational)
            {
                self.send(bus, &canopen::encode_nmt(NmtCommand::Start, node));
            }
            self.links[side].start_now = false;
            let state = if l.state_known { l.view.state } else { State::SwitchOnDisabled };
            let controlword = cia402::next_controlword(state, goal, self.cycle);
            let p = Rpdo1 { controlword, target_velocity: targets[side] };
            self.send(bus, &canopen::encode_rpdo1(node, &p));
            if self.nmt_stop && l.view.nmt != NmtState::Stopped && !l.view.state.is_enabled() {
                self.send(bus, &canopen::encode_nmt(NmtCommand::Stop, node));
            }
            let v = &mut self.links[side].view;
            v.controlword = controlword;
            v.target_velocity = targets[side];
        }
        self.sync_sent = false;
        if self.started {
            let tx = self.counters.tx_frames;
            self.send(bus, &canopen::encode_sync());
            self.sync_sent = self.counters.tx_frames > tx;
        }

        // A send may have found the bus off.
        stop |= self.latched;
        let k = self.cfg.counts_per_metre();
        let wl = f64::from(self.links[LEFT].view.velocity_actual) / k * self.cfg.sign(LEFT);
        let wr = f64::from(self.links[RIGHT].view.velocity_actual) / k * self.cfg.sign(RIGHT);
        self.state = BaseState {
            odom: Odometry {
                x: self.odom_x as f32,
                y: self.odom_y as f32,
                heading: self.odom_heading as f32,
                v: (0.5 * (wl + wr)) as f32,
                w: ((wr - wl) / f64::from(self.cfg.track_width_m)) as f32,
            },
            stop_flags: stop,
            info_flags: info,
            drives: [self.links[LEFT].view, self.links[RIGHT].view],
            counters: self.counters,
        };
        self.state
    }
}
