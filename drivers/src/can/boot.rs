//! Boot-up of one drive (after CiA 302's "boot slave" procedure), stepped by the master once a
//! cycle, never blocking, allocation-free:
//!
//! 1. NMT reset communication to the node, so a drive that was running with some other
//!    configuration starts from its defaults; then wait for its boot-up message (a pre-operational
//!    heartbeat counts too) for [`BootTimeouts::boot_up_cycles`] cycles, else
//!    [`BootError::BootUpMissing`];
//! 2. SDO read 0x1000 device type: the profile (low 16 bits) must be 402, else
//!    [`BootError::WrongDeviceType`];
//! 3. SDO read 0x1018:01 vendor-ID and 0x1018:02 product code; where the description names them
//!    they must match, else [`BootError::IdentityMismatch`];
//! 4. every SDO write of the [`DeviceConfig`] in its order (heartbeat producer time, PDOs disabled ->
//!    mapped -> enabled, mode of operation);
//! 5. ready: the master sends NMT start once every drive is ready.
//!
//! Any SDO abort or timeout ends the boot with [`BootError::Sdo`], which names the node, the
//! object and the abort code. A failed boot sends nothing more; the master never starts the drive.

use thiserror::Error;

use super::canopen::{self, NmtCommand, NmtState, Service};
use super::eds::DeviceConfig;
use super::frame::CanFrame;
use super::sdo::{SdoClient, SdoError};

/// CiA 402's device profile number.
pub const PROFILE_402: u16 = 402;

/// Why a drive did not boot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum BootError {
    /// No boot-up message (nor any pre-operational heartbeat) in time.
    #[error("node {node}: no boot-up message within {cycles} cycles of the NMT reset (is the drive powered and on the bus?)")]
    BootUpMissing {
        /// The node.
        node: u8,
        /// The wait, cycles.
        cycles: u32,
    },
    /// 0x1000 names another profile than CiA 402.
    #[error("node {node}: device type 0x1000 = {found:#010x}, profile {}, not CiA 402: the drive is not configured and will not be driven", found & 0xFFFF)]
    WrongDeviceType {
        /// The node.
        node: u8,
        /// The device type read.
        found: u32,
    },
    /// 0x1018 does not name the device the description is for.
    #[error("node {node}: identity 0x1018 reports vendor {vendor:#010x} product {product:#010x}, the description is for vendor {want_vendor:#010x} product {want_product:#010x}")]
    IdentityMismatch {
        /// The node.
        node: u8,
        /// Vendor-ID read.
        vendor: u32,
        /// Product code read.
        product: u32,
        /// Vendor-ID expected (0: any).
        want_vendor: u32,
        /// Product code expected (0: any).
        want_product: u32,
    },
    /// An SDO transfer failed.
    #[error("boot: {0}")]
    Sdo(#[from] SdoError),
}

impl BootError {
    /// The node the error is about.
    pub fn node(&self) -> u8 {
        match *self {
            Self::BootUpMissing { node, .. }
            | Self::WrongDeviceType { node, .. }
            | Self::IdentityMismatch { node, .. } => node,
            Self::Sdo(
                SdoError::Abort { node, .. }
                | SdoError::Timeout { node, .. }
                | SdoError::Protocol { node, .. }
                | SdoError::TooLong { node, .. }
                | SdoError::Busy { node },
            ) => node,
        }
    }
}

/// Boot timeouts, in master cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BootTimeouts {
    /// Wait for the boot-up message after the NMT reset.
    pub boot_up_cycles: u32,
    /// One SDO transfer's timeout (no answer for this many cycles).
    pub sdo_cycles: u32,
}

impl Default for BootTimeouts {
    /// 20 cycles (2 s at 10 Hz) for the boot-up, 3 cycles per SDO transfer.
    fn default() -> Self {
        Self { boot_up_cycles: 20, sdo_cycles: 3 }
    }
}

/// Where a drive's boot is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BootPhase {
    /// The NMT reset is to be sent.
    #[default]
    Reset,
    /// Waiting for the boot-up message, `cycles` so far.
    WaitBootUp {
        /// Cycles waited.
        cycles: u32,
    },
    /// Reading 0x1000.
    DeviceType,
    /// Reading 0x1018:01.
    Vendor,
    /// Reading 0x1018:02.
    Product,
    /// Writing the description's `n`-th object.
    Write(usize),
    /// Configured; waiting for NMT start.
    Ready,
    /// Failed.
    Failed(BootError),
}

/// The boot of one drive.
#[derive(Debug, Clone)]
pub struct DriveBoot {
    node: u8,
    cfg: DeviceConfig,
    timeouts: BootTimeouts,
    sdo: SdoClient,
    phase: BootPhase,
    vendor: u32,
    product: u32,
    device_type: u32,
    transfers: u32,
}

impl DriveBoot {
    /// The boot of `node` with `cfg`.
    pub fn new(node: u8, cfg: DeviceConfig, timeouts: BootTimeouts) -> Self {
        Self {
            node,
            cfg,
            timeouts,
            sdo: SdoClient::new(node, timeouts.sdo_cycles),
            phase: BootPhase::Reset,
            vendor: 0,
            product: 0,
            device_type: 0,
            transfers: 0,
        }
    }

    /// The phase.
    pub fn phase(&self) -> BootPhase {
        self.phase
    }
    /// Configured and waiting for (or past) NMT start?
    pub fn ready(&self) -> bool {
        self.phase == BootPhase::Ready
    }
    /// The error, if the boot failed.
    pub fn error(&self) -> Option<BootError> {
        match self.phase {
            BootPhase::Failed(e) => Some(e),
            _ => None,
        }
    }
    /// The description.
    pub fn config(&self) -> &DeviceConfig {
        &self.cfg
    }
    /// Device type, vendor-ID and product code read from the drive (0 until read).
    pub fn identity(&self) -> (u32, u32, u32) {
        (self.device_type, self.vendor, self.product)
    }
    /// SDO transfers completed.
    pub fn transfers(&self) -> u32 {
        self.transfers
    }

    /// Starts again from the NMT reset (after a failure, or when the drive rebooted by itself).
    pub fn restart(&mut self) {
        self.sdo.cancel();
        self.phase = BootPhase::Reset;
    }

    /// Starts again from the configuration (the drive sent a boot-up message: it is
    /// pre-operational with its defaults).
    pub fn reconfigure(&mut self) -> Option<CanFrame> {
        self.sdo.cancel();
        self.begin()
    }

    fn fail(&mut self, e: BootError) {
        self.sdo.cancel();
        self.phase = BootPhase::Failed(e);
    }

    fn begin(&mut self) -> Option<CanFrame> {
        self.phase = BootPhase::DeviceType;
        self.request()
    }

    /// The request of the current phase.
    fn request(&mut self) -> Option<CanFrame> {
        let r = match self.phase {
            BootPhase::DeviceType => self.sdo.upload(0x1000, 0),
            BootPhase::Vendor => self.sdo.upload(0x1018, 1),
            BootPhase::Product => self.sdo.upload(0x1018, 2),
            BootPhase::Write(i) => match self.cfg.writes.get(i) {
                Some(w) => {
                    let (b, n) = w.bytes();
                    self.sdo.download(w.index, w.sub, &b[..n])
                }
                None => {
                    self.phase = BootPhase::Ready;
                    return None;
                }
            },
            _ => return None,
        };
        match r {
            Ok(f) => Some(f),
            Err(e) => {
                self.fail(e.into());
                None
            }
        }
    }

    /// The transfer of the current phase completed: check what was read and move on.
    fn advance(&mut self) -> Option<CanFrame> {
        self.transfers += 1;
        let node = self.node;
        self.phase = match self.phase {
            BootPhase::DeviceType => {
                self.device_type = self.sdo.data_u32();
                if self.device_type & 0xFFFF != u32::from(PROFILE_402) {
                    self.fail(BootError::WrongDeviceType { node, found: self.device_type });
                    return None;
                }
                BootPhase::Vendor
            }
            BootPhase::Vendor => {
                self.vendor = self.sdo.data_u32();
                BootPhase::Product
            }
            BootPhase::Product => {
                self.product = self.sdo.data_u32();
                let (wv, wp) = (self.cfg.vendor_id, self.cfg.product_code);
                if wv.is_some_and(|v| v != self.vendor) || wp.is_some_and(|p| p != self.product) {
                    self.fail(BootError::IdentityMismatch {
                        node,
                        vendor: self.vendor,
                        product: self.product,
                        want_vendor: wv.unwrap_or(0),
                        want_product: wp.unwrap_or(0),
                    });
                    return None;
                }
                BootPhase::Write(0)
            }
            BootPhase::Write(i) => BootPhase::Write(i + 1),
            p => p,
        };
        self.request()
    }

    /// Feeds a frame from the bus; returns a frame to send. Takes the node's heartbeats (boot-up)
    /// and SDO responses; everything else is ignored.
    pub fn on_frame(&mut self, f: &CanFrame) -> Option<CanFrame> {
        if !f.is_standard_data() {
            return None;
        }
        if canopen::classify(f.id()) == Service::Heartbeat(self.node) {
            let state = canopen::decode_heartbeat(f).ok()?;
            return match (self.phase, state) {
                (BootPhase::WaitBootUp { .. }, NmtState::BootUp | NmtState::PreOperational) => self.begin(),
                _ => None,
            };
        }
        if f.id() != u32::from(self.sdo.response_cob_id()) {
            return None;
        }
        let step = self.sdo.on_frame(f);
        match step.done {
            Some(Ok(())) => self.advance(),
            Some(Err(e)) => {
                self.fail(e.into());
                step.send
            }
            None => step.send,
        }
    }

    /// One master cycle: sends the NMT reset, counts the boot-up wait and the SDO timeout.
    pub fn step(&mut self) -> Option<CanFrame> {
        match self.phase {
            BootPhase::Reset => {
                self.phase = BootPhase::WaitBootUp { cycles: 0 };
                Some(canopen::encode_nmt(NmtCommand::ResetCommunication, self.node))
            }
            BootPhase::WaitBootUp { cycles } => {
                let cycles = cycles + 1;
                if cycles > self.timeouts.boot_up_cycles {
                    self.fail(BootError::BootUpMissing {
                        node: self.node,
                        cycles: self.timeouts.boot_up_cycles,
                    });
                } else {
                    self.phase = BootPhase::WaitBootUp { cycles };
                }
                None
            }
            BootPhase::DeviceType | BootPhase::Vendor | BootPhase::Product | BootPhase::Write(_) => {
                let step = self.sdo.tick();
                if let Some(Err(e)) = step.done {
                    self.fail(e.into());
                }
                step.send
            }
            BootPhase::Ready | BootPhase::Failed(_) => None,
        }
    }
}
