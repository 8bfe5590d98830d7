//! CAN: the base driver (a hand-written CANopen master for two CiA 402 drives), a simulated CiA 402
//! drive, the buses it runs on, and candump logging.
//!
//! - [`frame`]: [`CanFrame`] (our fixed-size `#[repr(C)]` frame) and the [`CanBus`] trait.
//! - [`canopen`]: NMT, SYNC, EMCY, heartbeat and PDO codecs; the COB-ID table.
//! - [`sdo`]: the SDO client (and the simulated drive's server), expedited and segmented, with
//!   typed abort codes and timeouts counted in cycles.
//! - [`eds`]: EDS/DCF device descriptions (INI) and the boot configuration of a drive.
//! - [`boot`]: the boot-up of one drive over NMT and SDO, stepped by the master.
//! - [`drive_od`]: the simulated drive's object dictionary.
//! - [`cia402`]: the drive state machine.
//! - [`master`]: [`BaseDriver`], the stage that turns `(v, w)` into wheel commands and feedback into
//!   odometry, with its own 250 ms command timeout.
//! - [`drive_sim`]: [`SimDrive`], a simulated drive node with fault injection.
//! - [`bus_mem`]: the in-memory bus; [`bus_ipc`]: the iceoryx2 shared-memory bus between processes;
//!   `bus_socketcan` (feature `socketcan`): Linux SocketCAN.
//! - [`bus_socketcand`]: a socketcand-compatible CAN-over-TCP server on loopback, for peers such as
//!   python-can and python `canopen`.
//! - [`candump`]: a logging bus wrapper and a parser for candump log lines.

pub mod boot;
pub mod bus_ipc;
pub mod bus_mem;
#[cfg(feature = "socketcan")]
pub mod bus_socketcan;
pub mod bus_socketcand;
pub mod candump;
pub mod canopen;
pub mod cia402;
pub mod drive_od;
pub mod drive_sim;
pub mod eds;
pub mod frame;
pub mod master;
pub mod sdo;

pub use bus_ipc::IpcCanBus;
pub use bus_mem::{MemBus, MemPort};
pub use candump::{CandumpLogger, CandumpWriter};
pub use drive_sim::{SimDrive, SimDriveConfig};
pub use frame::{BusError, CanBus, CanFrame};
pub use master::{BaseCommand, BaseConfig, BaseDriver, BaseState, StopCause};
