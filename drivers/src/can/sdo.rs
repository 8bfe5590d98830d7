//! SDO (CiA 301 §7.2.4): the service data object protocol, client and frame codec, expedited and
//! segmented transfers (block transfer is not implemented; a server that is asked for it aborts).
//!
//! | frame | COB-ID | byte 0 | bytes 1-3 | bytes 4-7 |
//! | --- | --- | --- | --- | --- |
//! | request | `0x600 + node` | client command specifier | index `u16` LE, sub-index | data / size / abort code |
//! | response | `0x580 + node` | server command specifier | index, sub-index (initiate and abort only) | data / size / abort code |
//!
//! [`SdoClient`] is a non-blocking, allocation-free state machine for one server: start a transfer
//! with [`SdoClient::upload`] or [`SdoClient::download`] (each returns the first request frame), feed
//! it every frame from the server's response COB-ID with [`SdoClient::on_frame`] and call
//! [`SdoClient::tick`] once per step of the owner (a control cycle): a transfer with no answer for
//! [`SdoClient::timeout_ticks`] ticks ends in [`SdoError::Timeout`] and the client sends the server
//! the abort "SDO protocol timed out". Time is counted in ticks, not read from a clock, so a run is
//! deterministic. An unexpected response (another object, a wrong toggle bit, an unknown command)
//! ends the transfer with [`SdoError::Protocol`] and an abort frame to the server, as CiA 301 asks.
//!
//! # Why hand-written
//! `canopen-rs` (0.6, one author, API still changing) has a sans-I/O SDO client, but it does not
//! check that a response names the object that was asked for, never tells its caller to send the
//! server an abort when it gives up, has no notion of a timeout, needs the data type up front to
//! decode an upload, and depends on another major version of `heapless`. The protocol is small and
//! fully specified, so the client is written here against CiA 301; the tests run it against our
//! simulated drive's server and, where python's `canopen` is installed, against that.

use thiserror::Error;

use super::frame::CanFrame;

/// Base COB-ID of SDO responses, server -> client (plus node id).
pub const COB_SDO_TX: u16 = 0x580;
/// Base COB-ID of SDO requests, client -> server (plus node id).
pub const COB_SDO_RX: u16 = 0x600;
/// Largest value one transfer carries (the client's and the simulated server's buffers).
pub const SDO_MAX_LEN: usize = 32;

/// Client command specifier: download segment.
const CCS_DOWNLOAD_SEGMENT: u8 = 0;
/// Client command specifier: initiate download.
const CCS_DOWNLOAD_INITIATE: u8 = 1;
/// Client command specifier: initiate upload.
const CCS_UPLOAD_INITIATE: u8 = 2;
/// Client command specifier: upload segment.
const CCS_UPLOAD_SEGMENT: u8 = 3;
/// Command specifier: abort transfer (both directions).
const CS_ABORT: u8 = 4;
/// Server command specifier: upload segment.
const SCS_UPLOAD_SEGMENT: u8 = 0;
/// Server command specifier: download segment.
const SCS_DOWNLOAD_SEGMENT: u8 = 1;
/// Server command specifier: initiate upload.
const SCS_UPLOAD_INITIATE: u8 = 2;
/// Server command specifier: initiate download.
const SCS_DOWNLOAD_INITIATE: u8 = 3;

/// An SDO abort code (CiA 301 table 22), kept raw; [`AbortCode::meaning`] names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct AbortCode(pub u32);

impl AbortCode {
    /// Toggle bit not alternated.
    pub const TOGGLE_BIT: Self = Self(0x0503_0000);
    /// SDO protocol timed out.
    pub const TIMEOUT: Self = Self(0x0504_0000);
    /// Client/server command specifier not valid or unknown.
    pub const COMMAND_SPECIFIER: Self = Self(0x0504_0001);
    /// Out of memory.
    pub const OUT_OF_MEMORY: Self = Self(0x0504_0005);
    /// Unsupported access to an object.
    pub const UNSUPPORTED_ACCESS: Self = Self(0x0601_0000);
    /// Attempt to read a write-only object.
    pub const WRITE_ONLY: Self = Self(0x0601_0001);
    /// Attempt to write a read-only object.
    pub const READ_ONLY: Self = Self(0x0601_0002);
    /// Object does not exist in the object dictionary.
    pub const NO_OBJECT: Self = Self(0x0602_0000);
    /// Object cannot be mapped to the PDO.
    pub const NOT_MAPPABLE: Self = Self(0x0604_0041);
    /// The number and length of the objects to be mapped would exceed the PDO length.
    pub const PDO_TOO_LONG: Self = Self(0x0604_0042);
    /// General parameter incompatibility.
    pub const PARAM_INCOMPATIBLE: Self = Self(0x0604_0043);
    /// Data type does not match, length of service parameter does not match.
    pub const LENGTH_MISMATCH: Self = Self(0x0607_0010);
    /// Data type does not match, length of service parameter too high.
    pub const LENGTH_TOO_HIGH: Self = Self(0x0607_0012);
    /// Data type does not match, length of service parameter too low.
    pub const LENGTH_TOO_LOW: Self = Self(0x0607_0013);
    /// Sub-index does not exist.
    pub const NO_SUB_INDEX: Self = Self(0x0609_0011);
    /// Invalid value for parameter (download only).
    pub const INVALID_VALUE: Self = Self(0x0609_0030);
    /// General error.
    pub const GENERAL: Self = Self(0x0800_0000);
    /// Data cannot be transferred or stored to the application because of the present device state.
    pub const DEVICE_STATE: Self = Self(0x0800_0022);

    /// The code's meaning as CiA 301 words it; "unknown abort code" for codes it does not define.
    pub fn meaning(self) -> &'static str {
        match self.0 {
            0x0503_0000 => "toggle bit not alternated",
            0x0504_0000 => "SDO protocol timed out",
            0x0504_0001 => "client/server command specifier not valid or unknown",
            0x0504_0002 => "invalid block size",
            0x0504_0003 => "invalid sequence number",
            0x0504_0004 => "CRC error",
            0x0504_0005 => "out of memory",
            0x0601_0000 => "unsupported access to an object",
            0x0601_0001 => "attempt to read a write only object",
            0x0601_0002 => "attempt to write a read only object",
            0x0602_0000 => "object does not exist in the object dictionary",
            0x0604_0041 => "object cannot be mapped to the PDO",
            0x0604_0042 => "the number and length of the objects to be mapped would exceed PDO length",
            0x0604_0043 => "general parameter incompatibility reason",
            0x0604_0047 => "general internal incompatibility in the device",
            0x0606_0000 => "access failed due to a hardware error",
            0x0607_0010 => "data type does not match, length of service parameter does not match",
            0x0607_0012 => "data type does not match, length of service parameter too high",
            0x0607_0013 => "data type does not match, length of service parameter too low",
            0x0609_0011 => "sub-index does not exist",
            0x0609_0030 => "invalid value for parameter (download only)",
            0x0609_0031 => "value of parameter written too high (download only)",
            0x0609_0032 => "value of parameter written too low (download only)",
            0x0609_0036 => "maximum value is less than minimum value",
            0x060A_0023 => "resource not available: SDO connection",
            0x0800_0000 => "general error",
            0x0800_0020 => "data cannot be transferred or stored to the application",
            0x0800_0021 => "data cannot be transferred or stored to the application because of local control",
            0x0800_0022 => {
                "data cannot be transferred or stored to the application because of the present device state"
            }
            0x0800_0023 => "object dictionary dynamic generation fails or no object dictionary is present",
            0x0800_0024 => "no data available",
            _ => "unknown abort code",
        }
    }
}

impl core::fmt::Display for AbortCode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{:#010x} ({})", self.0, self.meaning())
    }
}

/// Which direction a transfer moved data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Read from the server (upload).
    Upload,
    /// Written to the server (download).
    Download,
}

impl core::fmt::Display for Direction {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Upload => "read",
            Self::Download => "write",
        })
    }
}

/// Why an SDO transfer failed. Every variant names the node and the object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SdoError {
    /// The server aborted the transfer.
    #[error("node {node}: SDO {dir} of {index:#06x}:{sub:02x} aborted by the drive: {code}")]
    Abort {
        /// The server's node id.
        node: u8,
        /// Read or write.
        dir: Direction,
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The abort code.
        code: AbortCode,
    },
    /// No response within the timeout; the client aborted with 0x05040000.
    #[error(
        "node {node}: SDO {dir} of {index:#06x}:{sub:02x} timed out after {ticks} cycles without an answer"
    )]
    Timeout {
        /// The server's node id.
        node: u8,
        /// Read or write.
        dir: Direction,
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The timeout, ticks.
        ticks: u32,
    },
    /// The server answered something the protocol does not allow here; the client aborted.
    #[error("node {node}: SDO {dir} of {index:#06x}:{sub:02x}: protocol error, {what}; aborted with {code}")]
    Protocol {
        /// The server's node id.
        node: u8,
        /// Read or write.
        dir: Direction,
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// What was wrong.
        what: &'static str,
        /// The abort code the client sent.
        code: AbortCode,
    },
    /// A value longer than [`SDO_MAX_LEN`] (to write, or announced by the server).
    #[error(
        "node {node}: SDO {dir} of {index:#06x}:{sub:02x}: {len} bytes exceed the client's {SDO_MAX_LEN}"
    )]
    TooLong {
        /// The server's node id.
        node: u8,
        /// Read or write.
        dir: Direction,
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The length.
        len: usize,
    },
    /// A transfer was started while another one runs (one at a time per server).
    #[error("node {node}: SDO transfer started while another is in progress")]
    Busy {
        /// The server's node id.
        node: u8,
    },
}

/// The first eight bytes of an SDO frame, the command byte and the multiplexer.
/// The next segment of a segmented transfer (CiA 301 7.2.4.3.4 / .3.7: the same layout for a
/// client's download and a server's upload, only the command specifier differs): up to 7 bytes of
/// `buf` from `*pos`, which it advances. Returns the frame's data and whether it is the last.
fn next_segment(cs: u8, toggle: bool, buf: &[u8], pos: &mut usize) -> ([u8; 8], bool) {
    let rest = buf.len() - *pos;
    let n = rest.min(7);
    let last = rest <= 7;
    let mut b = [0u8; 8];
    b[0] = (cs << 5) | if toggle { 0x10 } else { 0 } | (((7 - n) as u8) << 1) | u8::from(last);
    b[1..1 + n].copy_from_slice(&buf[*pos..*pos + n]);
    *pos += n;
    (b, last)
}

fn sdo_frame(cob: u16, data: [u8; 8]) -> CanFrame {
    // COB-IDs here are at most 0x67F: cannot fail.
    CanFrame::new(cob, &data).unwrap_or_default()
}

fn mux(index: u16, sub: u8) -> [u8; 3] {
    let i = index.to_le_bytes();
    [i[0], i[1], sub]
}

/// Encodes an abort frame of `index:sub` with `code`, on COB-ID `cob` (request or response side).
pub fn encode_abort(cob: u16, index: u16, sub: u8, code: AbortCode) -> CanFrame {
    let m = mux(index, sub);
    let c = code.0.to_le_bytes();
    sdo_frame(cob, [CS_ABORT << 5, m[0], m[1], m[2], c[0], c[1], c[2], c[3]])
}

/// The multiplexer (index, sub-index) of an initiate or abort frame.
pub fn decode_mux(d: &[u8]) -> (u16, u8) {
    if d.len() < 4 {
        return (0, 0);
    }
    (u16::from_le_bytes([d[1], d[2]]), d[3])
}

/// Encodes an initiate-upload request of `index:sub` to `node`.
pub fn encode_upload_request(node: u8, index: u16, sub: u8) -> CanFrame {
    let m = mux(index, sub);
    sdo_frame(COB_SDO_RX + u16::from(node & 0x7F), [CCS_UPLOAD_INITIATE << 5, m[0], m[1], m[2], 0, 0, 0, 0])
}

/// Encodes an expedited initiate-download request of 1..=4 bytes of `data`; `None` for other lengths.
pub fn encode_expedited_download(node: u8, index: u16, sub: u8, data: &[u8]) -> Option<CanFrame> {
    if data.is_empty() || data.len() > 4 {
        return None;
    }
    let m = mux(index, sub);
    let n = (4 - data.len()) as u8;
    let mut b = [(CCS_DOWNLOAD_INITIATE << 5) | (n << 2) | 0x03, m[0], m[1], m[2], 0, 0, 0, 0];
    b[4..4 + data.len()].copy_from_slice(data);
    Some(sdo_frame(COB_SDO_RX + u16::from(node & 0x7F), b))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Idle,
    /// Waiting for the initiate-download response.
    DownloadInitiate,
    /// Waiting for the response to the segment sent with `toggle`.
    DownloadSegment {
        toggle: bool,
    },
    /// Waiting for the initiate-upload response.
    UploadInitiate,
    /// Waiting for the segment requested with `toggle`.
    UploadSegment {
        toggle: bool,
    },
}

/// What [`SdoClient::on_frame`] or [`SdoClient::tick`] asks of its owner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SdoStep {
    /// A frame to send (the next request, or an abort).
    pub send: Option<CanFrame>,
    /// The transfer ended: `Ok` (an upload's data is in [`SdoClient::data`]) or the error.
    pub done: Option<Result<(), SdoError>>,
}

/// A non-blocking, allocation-free SDO client for one server (see the module docs).
#[derive(Debug, Clone)]
pub struct SdoClient {
    node: u8,
    timeout_ticks: u32,
    phase: Phase,
    dir: Direction,
    index: u16,
    sub: u8,
    left: u32,
    buf: heapless::Vec<u8, SDO_MAX_LEN>,
    pos: usize,
    size: Option<usize>,
}

impl SdoClient {
    /// A client of the server on `node`, giving up on a transfer after `timeout_ticks` ticks
    /// without an answer (at least 1).
    pub fn new(node: u8, timeout_ticks: u32) -> Self {
        Self {
            node,
            timeout_ticks: timeout_ticks.max(1),
            phase: Phase::Idle,
            dir: Direction::Upload,
            index: 0,
            sub: 0,
            left: 0,
            buf: heapless::Vec::new(),
            pos: 0,
            size: None,
        }
    }

    /// The server's node id.
    pub fn node(&self) -> u8 {
        self.node
    }
    /// The per-transfer timeout, ticks.
    pub fn timeout_ticks(&self) -> u32 {
        self.timeout_ticks
    }
    /// COB-ID of the requests this client sends.
    pub fn request_cob_id(&self) -> u16 {
        COB_SDO_RX + u16::from(self.node & 0x7F)
    }
    /// COB-ID of the responses this client takes.
    pub fn response_cob_id(&self) -> u16 {
        COB_SDO_TX + u16::from(self.node & 0x7F)
    }
    /// Is a transfer in progress?
    pub fn busy(&self) -> bool {
        self.phase != Phase::Idle
    }
    /// The data of the last completed upload.
    pub fn data(&self) -> &[u8] {
        &self.buf
    }
    /// The last completed upload as a little-endian unsigned integer (up to 4 bytes; longer data
    /// gives its first four).
    pub fn data_u32(&self) -> u32 {
        let mut b = [0u8; 4];
        let n = self.buf.len().min(4);
        b[..n].copy_from_slice(&self.buf[..n]);
        u32::from_le_bytes(b)
    }

    fn begin(&mut self, dir: Direction, index: u16, sub: u8) -> Result<(), SdoError> {
        if self.busy() {
            return Err(SdoError::Busy { node: self.node });
        }
        self.dir = dir;
        self.index = index;
        self.sub = sub;
        self.left = self.timeout_ticks;
        self.buf.clear();
        self.pos = 0;
        self.size = None;
        Ok(())
    }

    /// Starts reading `index:sub`; returns the request to send.
    pub fn upload(&mut self, index: u16, sub: u8) -> Result<CanFrame, SdoError> {
        self.begin(Direction::Upload, index, sub)?;
        self.phase = Phase::UploadInitiate;
        Ok(encode_upload_request(self.node, index, sub))
    }

    /// Starts writing `data` to `index:sub` (expedited up to 4 bytes, segmented above); returns
    /// the request to send.
    pub fn download(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<CanFrame, SdoError> {
        let node = self.node;
        if data.len() > SDO_MAX_LEN || data.is_empty() {
            return Err(SdoError::TooLong { node, dir: Direction::Download, index, sub, len: data.len() });
        }
        self.begin(Direction::Download, index, sub)?;
        // Cannot fail: the length was checked against the capacity.
        let _ = self.buf.extend_from_slice(data);
        self.phase = Phase::DownloadInitiate;
        if let Some(f) = encode_expedited_download(node, index, sub, data) {
            return Ok(f);
        }
        let m = mux(index, sub);
        let n = (data.len() as u32).to_le_bytes();
        // Segmented, size indicated.
        Ok(sdo_frame(
            self.request_cob_id(),
            [(CCS_DOWNLOAD_INITIATE << 5) | 0x01, m[0], m[1], m[2], n[0], n[1], n[2], n[3]],
        ))
    }

    /// Gives up on the running transfer without an error report (e.g. the node rebooted): sends
    /// nothing, the owner may send [`SdoClient::abort_frame`].
    pub fn cancel(&mut self) {
        self.phase = Phase::Idle;
    }

    /// An abort of the current (or last) object with `code`, from the client.
    pub fn abort_frame(&self, code: AbortCode) -> CanFrame {
        encode_abort(self.request_cob_id(), self.index, self.sub, code)
    }

    fn fail(&mut self, what: &'static str, code: AbortCode) -> SdoStep {
        self.phase = Phase::Idle;
        let (node, dir, index, sub) = (self.node, self.dir, self.index, self.sub);
        SdoStep {
            send: Some(self.abort_frame(code)),
            done: Some(Err(SdoError::Protocol { node, dir, index, sub, what, code })),
        }
    }

    fn finish(&mut self) -> SdoStep {
        self.phase = Phase::Idle;
        SdoStep { send: None, done: Some(Ok(())) }
    }

    fn send(&mut self, data: [u8; 8]) -> SdoStep {
        self.left = self.timeout_ticks;
        SdoStep { send: Some(sdo_frame(self.request_cob_id(), data)), done: None }
    }

    /// One tick of the owner: counts the running transfer's timeout down; at zero, ends it with
    /// [`SdoError::Timeout`] and the abort to send.
    pub fn tick(&mut self) -> SdoStep {
        if !self.busy() {
            return SdoStep::default();
        }
        self.left = self.left.saturating_sub(1);
        if self.left > 0 {
            return SdoStep::default();
        }
        self.phase = Phase::Idle;
        let (node, dir, index, sub, ticks) = (self.node, self.dir, self.index, self.sub, self.timeout_ticks);
        SdoStep {
            send: Some(self.abort_frame(AbortCode::TIMEOUT)),
            done: Some(Err(SdoError::Timeout { node, dir, index, sub, ticks })),
        }
    }

    /// Feeds a frame; frames not on this server's response COB-ID, and any frame while idle, are
    /// ignored (an empty step).
    pub fn on_frame(&mut self, f: &CanFrame) -> SdoStep {
        if !f.is_standard_data() || f.id() != u32::from(self.response_cob_id()) || !self.busy() {
            return SdoStep::default();
        }
        let d = f.data();
        if d.len() != 8 {
            return self.fail("response is not 8 bytes long", AbortCode::GENERAL);
        }
        let cs = d[0] >> 5;
        if cs == CS_ABORT {
            if decode_mux(d) != (self.index, self.sub) {
                // An abort of some other transfer: not ours (a stale one); keep waiting.
                return SdoStep::default();
            }
            self.phase = Phase::Idle;
            let code = AbortCode(u32::from_le_bytes([d[4], d[5], d[6], d[7]]));
            let (node, dir, index, sub) = (self.node, self.dir, self.index, self.sub);
            return SdoStep { send: None, done: Some(Err(SdoError::Abort { node, dir, index, sub, code })) };
        }
        match self.phase {
            Phase::Idle => SdoStep::default(),
            Phase::DownloadInitiate => {
                if cs != SCS_DOWNLOAD_INITIATE {
                    return self.fail("expected an initiate-download response", AbortCode::COMMAND_SPECIFIER);
                }
                if decode_mux(d) != (self.index, self.sub) {
                    return self.fail("the response names another object", AbortCode::GENERAL);
                }
                if self.buf.len() <= 4 {
                    return self.finish();
                }
                self.next_download_segment(false)
            }
            Phase::DownloadSegment { toggle } => {
                if cs != SCS_DOWNLOAD_SEGMENT {
                    return self.fail("expected a download-segment response", AbortCode::COMMAND_SPECIFIER);
                }
                if (d[0] & 0x10 != 0) != toggle {
                    return self.fail("toggle bit not alternated", AbortCode::TOGGLE_BIT);
                }
                if self.pos >= self.buf.len() {
                    return self.finish();
                }
                self.next_download_segment(!toggle)
            }
            Phase::UploadInitiate => {
                if cs != SCS_UPLOAD_INITIATE {
                    return self.fail("expected an initiate-upload response", AbortCode::COMMAND_SPECIFIER);
                }
                if decode_mux(d) != (self.index, self.sub) {
                    return self.fail("the response names another object", AbortCode::GENERAL);
                }
                let (e, s) = (d[0] & 0x02 != 0, d[0] & 0x01 != 0);
                if e {
                    let n = if s { 4 - usize::from((d[0] >> 2) & 0x03) } else { 4 };
                    // At most 4 <= SDO_MAX_LEN: cannot fail.
                    let _ = self.buf.extend_from_slice(&d[4..4 + n]);
                    return self.finish();
                }
                if s {
                    let len = u32::from_le_bytes([d[4], d[5], d[6], d[7]]) as usize;
                    if len > SDO_MAX_LEN {
                        self.phase = Phase::Idle;
                        let (node, dir, index, sub) = (self.node, self.dir, self.index, self.sub);
                        return SdoStep {
                            send: Some(self.abort_frame(AbortCode::OUT_OF_MEMORY)),
                            done: Some(Err(SdoError::TooLong { node, dir, index, sub, len })),
                        };
                    }
                    self.size = Some(len);
                }
                self.phase = Phase::UploadSegment { toggle: false };
                self.send([CCS_UPLOAD_SEGMENT << 5, 0, 0, 0, 0, 0, 0, 0])
            }
            Phase::UploadSegment { toggle } => {
                if cs != SCS_UPLOAD_SEGMENT {
                    return self.fail("expected an upload segment", AbortCode::COMMAND_SPECIFIER);
                }
                if (d[0] & 0x10 != 0) != toggle {
                    return self.fail("toggle bit not alternated", AbortCode::TOGGLE_BIT);
                }
                let n = 7 - usize::from((d[0] >> 1) & 0x07);
                let last = d[0] & 0x01 != 0;
                if self.buf.extend_from_slice(&d[1..1 + n]).is_err() {
                    return self.fail("more data than the client holds", AbortCode::OUT_OF_MEMORY);
                }
                if last {
                    if self.size.is_some_and(|s| s != self.buf.len()) {
                        return self.fail(
                            "segments do not add up to the announced size",
                            AbortCode::LENGTH_MISMATCH,
                        );
                    }
                    return self.finish();
                }
                self.phase = Phase::UploadSegment { toggle: !toggle };
                self.send([(CCS_UPLOAD_SEGMENT << 5) | if toggle { 0 } else { 0x10 }, 0, 0, 0, 0, 0, 0, 0])
            }
        }
    }

    fn next_download_segment(&mut self, toggle: bool) -> SdoStep {
        let (b, _) = next_segment(CCS_DOWNLOAD_SEGMENT, toggle, &self.buf, &mut self.pos);
        self.phase = Phase::DownloadSegment { toggle };
        self.send(b)
    }
}

/// Server side: what a request asks, decoded by [`SdoServer`] for an object dictionary.
pub trait ObjectDictionary {
    /// Reads `index:sub` into `out`; returns the length, or the abort code.
    fn read(&self, index: u16, sub: u8, out: &mut [u8; SDO_MAX_LEN]) -> Result<usize, AbortCode>;
    /// Writes `data` to `index:sub`, or refuses with an abort code.
    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode>;
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ServerPhase {
    Idle,
    Upload { toggle: bool },
    Download { toggle: bool },
}

/// An SDO server for one node: expedited and segmented upload and download against an
/// [`ObjectDictionary`]; block transfer and anything unknown is aborted with 0x05040001.
#[derive(Debug, Clone)]
pub struct SdoServer {
    node: u8,
    phase: ServerPhase,
    index: u16,
    sub: u8,
    buf: heapless::Vec<u8, SDO_MAX_LEN>,
    pos: usize,
    size: usize,
}

impl SdoServer {
    /// A server on `node`.
    pub fn new(node: u8) -> Self {
        Self { node, phase: ServerPhase::Idle, index: 0, sub: 0, buf: heapless::Vec::new(), pos: 0, size: 0 }
    }

    /// Drops any transfer in progress (NMT reset).
    pub fn reset(&mut self) {
        self.phase = ServerPhase::Idle;
    }

    fn cob(&self) -> u16 {
        COB_SDO_TX + u16::from(self.node & 0x7F)
    }

    fn abort(&mut self, index: u16, sub: u8, code: AbortCode) -> Option<CanFrame> {
        self.phase = ServerPhase::Idle;
        Some(encode_abort(self.cob(), index, sub, code))
    }

    /// Handles a request frame (COB-ID `0x600 + node`; others are ignored); returns the response.
    pub fn handle<D: ObjectDictionary>(&mut self, od: &mut D, f: &CanFrame) -> Option<CanFrame> {
        if !f.is_standard_data() || f.id() != u32::from(COB_SDO_RX + u16::from(self.node & 0x7F)) {
            return None;
        }
        let d = f.data();
        if d.len() != 8 {
            // CiA 301: SDO frames are 8 bytes; a shorter one cannot even name its object.
            let (i, s) = (self.index, self.sub);
            return self.abort(i, s, AbortCode::GENERAL);
        }
        let cs = d[0] >> 5;
        let (index, sub) = decode_mux(d);
        match cs {
            CS_ABORT => {
                self.phase = ServerPhase::Idle;
                None
            }
            CCS_UPLOAD_INITIATE => {
                let mut out = [0u8; SDO_MAX_LEN];
                let n = match od.read(index, sub, &mut out) {
                    Ok(n) => n.min(SDO_MAX_LEN),
                    Err(code) => return self.abort(index, sub, code),
                };
                let m = mux(index, sub);
                if n <= 4 && n > 0 {
                    self.phase = ServerPhase::Idle;
                    let mut b = [
                        (SCS_UPLOAD_INITIATE << 5) | (((4 - n) as u8) << 2) | 0x03,
                        m[0],
                        m[1],
                        m[2],
                        0,
                        0,
                        0,
                        0,
                    ];
                    b[4..4 + n].copy_from_slice(&out[..n]);
                    return Some(sdo_frame(self.cob(), b));
                }
                self.buf.clear();
                let _ = self.buf.extend_from_slice(&out[..n]);
                self.pos = 0;
                self.index = index;
                self.sub = sub;
                self.phase = ServerPhase::Upload { toggle: false };
                let s = (n as u32).to_le_bytes();
                Some(sdo_frame(
                    self.cob(),
                    [(SCS_UPLOAD_INITIATE << 5) | 0x01, m[0], m[1], m[2], s[0], s[1], s[2], s[3]],
                ))
            }
            CCS_UPLOAD_SEGMENT => {
                let ServerPhase::Upload { toggle } = self.phase else {
                    let (i, s) = (self.index, self.sub);
                    return self.abort(i, s, AbortCode::COMMAND_SPECIFIER);
                };
                if (d[0] & 0x10 != 0) != toggle {
                    let (i, s) = (self.index, self.sub);
                    return self.abort(i, s, AbortCode::TOGGLE_BIT);
                }
                let (b, last) = next_segment(SCS_UPLOAD_SEGMENT, toggle, &self.buf, &mut self.pos);
                self.phase = if last { ServerPhase::Idle } else { ServerPhase::Upload { toggle: !toggle } };
                Some(sdo_frame(self.cob(), b))
            }
            CCS_DOWNLOAD_INITIATE => {
                let (e, s) = (d[0] & 0x02 != 0, d[0] & 0x01 != 0);
                let m = mux(index, sub);
                let ok = sdo_frame(self.cob(), [SCS_DOWNLOAD_INITIATE << 5, m[0], m[1], m[2], 0, 0, 0, 0]);
                if e {
                    let n = if s { 4 - usize::from((d[0] >> 2) & 0x03) } else { 4 };
                    self.phase = ServerPhase::Idle;
                    return match od.write(index, sub, &d[4..4 + n]) {
                        Ok(()) => Some(ok),
                        Err(code) => self.abort(index, sub, code),
                    };
                }
                let size =
                    if s { u32::from_le_bytes([d[4], d[5], d[6], d[7]]) as usize } else { SDO_MAX_LEN };
                if size > SDO_MAX_LEN {
                    return self.abort(index, sub, AbortCode::OUT_OF_MEMORY);
                }
                self.buf.clear();
                self.size = size;
                self.index = index;
                self.sub = sub;
                self.phase = ServerPhase::Download { toggle: false };
                Some(ok)
            }
            CCS_DOWNLOAD_SEGMENT => {
                let ServerPhase::Download { toggle } = self.phase else {
                    let (i, s) = (self.index, self.sub);
                    return self.abort(i, s, AbortCode::COMMAND_SPECIFIER);
                };
                let (i, s) = (self.index, self.sub);
                if (d[0] & 0x10 != 0) != toggle {
                    return self.abort(i, s, AbortCode::TOGGLE_BIT);
                }
                let n = 7 - usize::from((d[0] >> 1) & 0x07);
                if self.buf.extend_from_slice(&d[1..1 + n]).is_err() {
                    return self.abort(i, s, AbortCode::OUT_OF_MEMORY);
                }
                let resp = sdo_frame(
                    self.cob(),
                    [(SCS_DOWNLOAD_SEGMENT << 5) | if toggle { 0x10 } else { 0 }, 0, 0, 0, 0, 0, 0, 0],
                );
                if d[0] & 0x01 == 0 {
                    self.phase = ServerPhase::Download { toggle: !toggle };
                    return Some(resp);
                }
                self.phase = ServerPhase::Idle;
                if self.size != SDO_MAX_LEN && self.buf.len() != self.size {
                    return self.abort(i, s, AbortCode::LENGTH_MISMATCH);
                }
                let data = self.buf.clone();
                match od.write(i, s, &data) {
                    Ok(()) => Some(resp),
                    Err(code) => self.abort(i, s, code),
                }
            }
            _ => self.abort(index, sub, AbortCode::COMMAND_SPECIFIER),
        }
    }
}
