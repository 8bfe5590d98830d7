//! CANopen (CiA 301) codecs for the predefined connection set: NMT, SYNC, EMCY, heartbeat and the
//! fixed PDO mapping of the base (CiA 402 velocity mode).
//!
//! | service | COB-ID | dir | payload |
//! | --- | --- | --- | --- |
//! | NMT | `0x000` | master -> nodes | `[command, node id]` (node 0 = all) |
//! | SYNC | `0x080` | master -> nodes | empty (no counter) |
//! | EMCY | `0x080 + id` | node -> master | error code `u16` LE, error register `u8` (0x1001), 5 bytes vendor |
//! | TPDO1 | `0x180 + id` | drive -> master | statusword 0x6041 `u16` LE, velocity actual 0x606C `i32` LE (6 bytes) |
//! | TPDO2 | `0x280 + id` | drive -> master | position actual 0x6064 `i32` LE (4 bytes) |
//! | RPDO1 | `0x200 + id` | master -> drive | controlword 0x6040 `u16` LE, target velocity 0x60FF `i32` LE (6 bytes) |
//! | heartbeat | `0x700 + id` | node -> master | NMT state `u8` |
//!
//! Statusword, velocity actual and position actual together are 10 bytes, more than one classic frame
//! holds, so the feedback is split over TPDO1 and TPDO2 (both synchronous, transmission type 1: sent on
//! every SYNC). RPDO1 is synchronous too: the drive takes it over at the next SYNC. All multi-byte values
//! are little-endian as CANopen requires. Every decoder checks the length exactly and returns a typed
//! error; none panics.

use thiserror::Error;

use super::frame::CanFrame;

/// COB-ID of NMT commands.
pub const COB_NMT: u16 = 0x000;
/// COB-ID of SYNC.
pub const COB_SYNC: u16 = 0x080;
/// Base COB-ID of EMCY (plus node id).
pub const COB_EMCY: u16 = 0x080;
/// Base COB-ID of TPDO1 (plus node id).
pub const COB_TPDO1: u16 = 0x180;
/// Base COB-ID of RPDO1 (plus node id).
pub const COB_RPDO1: u16 = 0x200;
/// Base COB-ID of TPDO2 (plus node id).
pub const COB_TPDO2: u16 = 0x280;
/// Base COB-ID of heartbeat / boot-up (plus node id).
pub const COB_HEARTBEAT: u16 = 0x700;

/// EMCY error code: error reset / no error.
pub const EMCY_NO_ERROR: u16 = 0x0000;
/// EMCY error code (CiA 402): continuous over-current, device output side.
pub const EMCY_OVER_CURRENT: u16 = 0x2310;
/// Error register (0x1001) bit: generic error.
pub const ERR_REG_GENERIC: u8 = 0x01;
/// Error register (0x1001) bit: current.
pub const ERR_REG_CURRENT: u8 = 0x02;

/// A node id outside 1..=127.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error("CANopen node id {0} outside 1..=127")]
pub struct BadNodeId(pub u8);

/// Checks a CANopen node id (1..=127).
pub fn check_node_id(id: u8) -> Result<u8, BadNodeId> {
    if (1..=127).contains(&id) {
        Ok(id)
    } else {
        Err(BadNodeId(id))
    }
}

/// A frame whose payload does not decode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// Wrong payload length for the service.
    #[error("COB-ID {cob_id:#05x}: {len} data bytes, expected {expected}")]
    BadLength {
        /// COB-ID of the frame.
        cob_id: u16,
        /// Its length.
        len: u8,
        /// The length the service requires.
        expected: u8,
    },
    /// An NMT command byte that CiA 301 does not define.
    #[error("unknown NMT command {0:#04x}")]
    BadNmtCommand(u8),
    /// A heartbeat state byte that CiA 301 does not define.
    #[error("unknown NMT state {0:#04x} in heartbeat")]
    BadNmtState(u8),
    /// Not an 11-bit data frame (extended id, remote or error frame).
    #[error("not a CANopen data frame (extended, remote or error frame)")]
    NotCanopen,
}

fn expect_len(f: &CanFrame, expected: u8) -> Result<&[u8], DecodeError> {
    if !f.is_standard_data() {
        return Err(DecodeError::NotCanopen);
    }
    let d = f.data();
    if d.len() != usize::from(expected) {
        return Err(DecodeError::BadLength { cob_id: f.id() as u16, len: d.len() as u8, expected });
    }
    Ok(d)
}

fn frame(cob: u16, data: &[u8]) -> CanFrame {
    // COB-IDs built here are at most 0x77F and payloads at most 8 bytes, so this cannot fail; the
    // default frame is never produced.
    CanFrame::new(cob, data).unwrap_or_default()
}

/// NMT commands (CiA 301 §7.2.8.3.1).
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtCommand {
    /// Start remote node (-> Operational).
    Start = 0x01,
    /// Stop remote node (-> Stopped).
    Stop = 0x02,
    /// Enter pre-operational.
    EnterPreOperational = 0x80,
    /// Reset node.
    ResetNode = 0x81,
    /// Reset communication.
    ResetCommunication = 0x82,
}

impl NmtCommand {
    fn from_byte(b: u8) -> Result<Self, DecodeError> {
        Ok(match b {
            0x01 => Self::Start,
            0x02 => Self::Stop,
            0x80 => Self::EnterPreOperational,
            0x81 => Self::ResetNode,
            0x82 => Self::ResetCommunication,
            other => return Err(DecodeError::BadNmtCommand(other)),
        })
    }
}

/// NMT state as carried in heartbeats (CiA 301 §7.2.8.3.2).
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NmtState {
    /// Boot-up message (the node just entered pre-operational).
    #[default]
    BootUp = 0x00,
    /// Stopped.
    Stopped = 0x04,
    /// Operational: PDOs active.
    Operational = 0x05,
    /// Pre-operational: SDO/NMT only.
    PreOperational = 0x7F,
}

impl NmtState {
    fn from_byte(b: u8) -> Result<Self, DecodeError> {
        Ok(match b {
            0x00 => Self::BootUp,
            0x04 => Self::Stopped,
            0x05 => Self::Operational,
            0x7F => Self::PreOperational,
            other => return Err(DecodeError::BadNmtState(other)),
        })
    }
}

/// Encodes an NMT command to `node` (0 = all nodes).
pub fn encode_nmt(cmd: NmtCommand, node: u8) -> CanFrame {
    frame(COB_NMT, &[cmd as u8, node])
}

/// Decodes an NMT frame into (command, addressed node; 0 = all).
pub fn decode_nmt(f: &CanFrame) -> Result<(NmtCommand, u8), DecodeError> {
    let d = expect_len(f, 2)?;
    Ok((NmtCommand::from_byte(d[0])?, d[1]))
}

/// Encodes a SYNC frame (no counter).
pub fn encode_sync() -> CanFrame {
    frame(COB_SYNC, &[])
}

/// Encodes a heartbeat (or, with [`NmtState::BootUp`], the boot-up message) of `node`.
pub fn encode_heartbeat(node: u8, state: NmtState) -> CanFrame {
    frame(COB_HEARTBEAT + u16::from(node & 0x7F), &[state as u8])
}

/// Decodes a heartbeat payload.
pub fn decode_heartbeat(f: &CanFrame) -> Result<NmtState, DecodeError> {
    NmtState::from_byte(expect_len(f, 1)?[0])
}

/// An emergency message.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Emcy {
    /// Error code (CiA 301 / CiA 402 table); [`EMCY_NO_ERROR`] announces an error reset.
    pub code: u16,
    /// Error register, object 0x1001.
    pub register: u8,
    /// Manufacturer-specific bytes.
    pub vendor: [u8; 5],
}

/// Encodes an EMCY of `node`.
pub fn encode_emcy(node: u8, e: &Emcy) -> CanFrame {
    let c = e.code.to_le_bytes();
    let v = e.vendor;
    frame(COB_EMCY + u16::from(node & 0x7F), &[c[0], c[1], e.register, v[0], v[1], v[2], v[3], v[4]])
}

/// Decodes an EMCY payload (exactly 8 bytes).
pub fn decode_emcy(f: &CanFrame) -> Result<Emcy, DecodeError> {
    let d = expect_len(f, 8)?;
    Ok(Emcy {
        code: u16::from_le_bytes([d[0], d[1]]),
        register: d[2],
        vendor: [d[3], d[4], d[5], d[6], d[7]],
    })
}

/// RPDO1 contents: what the master commands a drive.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Rpdo1 {
    /// Controlword, object 0x6040.
    pub controlword: u16,
    /// Target velocity, object 0x60FF, in encoder increments per second at the motor shaft.
    pub target_velocity: i32,
}

/// Encodes RPDO1 for `node`.
pub fn encode_rpdo1(node: u8, p: &Rpdo1) -> CanFrame {
    let c = p.controlword.to_le_bytes();
    let v = p.target_velocity.to_le_bytes();
    frame(COB_RPDO1 + u16::from(node & 0x7F), &[c[0], c[1], v[0], v[1], v[2], v[3]])
}

/// Decodes RPDO1 (exactly 6 bytes).
pub fn decode_rpdo1(f: &CanFrame) -> Result<Rpdo1, DecodeError> {
    let d = expect_len(f, 6)?;
    Ok(Rpdo1 {
        controlword: u16::from_le_bytes([d[0], d[1]]),
        target_velocity: i32::from_le_bytes([d[2], d[3], d[4], d[5]]),
    })
}

/// TPDO1 contents: statusword and velocity actual.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Tpdo1 {
    /// Statusword, object 0x6041.
    pub statusword: u16,
    /// Velocity actual value, object 0x606C, increments per second.
    pub velocity_actual: i32,
}

/// Encodes TPDO1 of `node`.
pub fn encode_tpdo1(node: u8, p: &Tpdo1) -> CanFrame {
    let s = p.statusword.to_le_bytes();
    let v = p.velocity_actual.to_le_bytes();
    frame(COB_TPDO1 + u16::from(node & 0x7F), &[s[0], s[1], v[0], v[1], v[2], v[3]])
}

/// Decodes TPDO1 (exactly 6 bytes).
pub fn decode_tpdo1(f: &CanFrame) -> Result<Tpdo1, DecodeError> {
    let d = expect_len(f, 6)?;
    Ok(Tpdo1 {
        statusword: u16::from_le_bytes([d[0], d[1]]),
        velocity_actual: i32::from_le_bytes([d[2], d[3], d[4], d[5]]),
    })
}

/// Encodes TPDO2 (position actual value 0x6064, increments) of `node`.
pub fn encode_tpdo2(node: u8, position_actual: i32) -> CanFrame {
    frame(COB_TPDO2 + u16::from(node & 0x7F), &position_actual.to_le_bytes())
}

/// Decodes TPDO2 (exactly 4 bytes) into the position actual value.
pub fn decode_tpdo2(f: &CanFrame) -> Result<i32, DecodeError> {
    let d = expect_len(f, 4)?;
    Ok(i32::from_le_bytes([d[0], d[1], d[2], d[3]]))
}

/// Which service a standard COB-ID belongs to, with the node id where it has one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Service {
    /// NMT command.
    Nmt,
    /// SYNC.
    Sync,
    /// EMCY of a node.
    Emcy(u8),
    /// TPDO1 of a node.
    Tpdo1(u8),
    /// TPDO2 of a node.
    Tpdo2(u8),
    /// RPDO1 of a node.
    Rpdo1(u8),
    /// Heartbeat of a node.
    Heartbeat(u8),
    /// Anything else (SDO, other PDOs, foreign traffic).
    Other,
}

/// Classifies an 11-bit COB-ID by the predefined connection set.
pub fn classify(cob_id: u32) -> Service {
    if cob_id > 0x7FF {
        return Service::Other;
    }
    let func = (cob_id & 0x780) as u16;
    let node = (cob_id & 0x7F) as u8;
    match (func, node) {
        (COB_NMT, 0) => Service::Nmt,
        (COB_SYNC, 0) => Service::Sync,
        (COB_EMCY, n) => Service::Emcy(n),
        (COB_TPDO1, n) if n != 0 => Service::Tpdo1(n),
        (COB_TPDO2, n) if n != 0 => Service::Tpdo2(n),
        (COB_RPDO1, n) if n != 0 => Service::Rpdo1(n),
        (COB_HEARTBEAT, n) if n != 0 => Service::Heartbeat(n),
        _ => Service::Other,
    }
}
