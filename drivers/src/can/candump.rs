//! candump log format (`candump -L`, as can-utils and python-can read it): one frame per line,
//!
//! ```text
//! (0000000001.300000) can0 201#02000000000000
//! ```
//!
//! timestamp in seconds with six decimals in parentheses, interface name, identifier in hex (three
//! digits for 11-bit, eight for 29-bit ids), `#`, then the data bytes in upper-case hex; `R` (optionally
//! followed by a DLC digit) for a remote frame. Error frames carry `CAN_ERR_FLAG` (0x20000000) in an
//! eight-digit id. [`CandumpWriter`] is the sink; [`CandumpLogger`] (owning) and [`Logged`] (lent per
//! call, [`CandumpWriter::wrap`]) wrap any [`CanBus`] and log every frame sent and received through it;
//! around the master's endpoint that is every frame on the bus. [`parse_line`] reads lines back
//! (accepting python-can's optional trailing ` R`/` T` direction). A received frame is stamped with the
//! time of the cycle that read it, a sent frame with the time of the cycle that sent it.

use std::io::Write;
use std::time::Duration;

use thiserror::Error;

use super::frame::{BusError, CanBus, CanFrame};

/// Linux `CAN_ERR_FLAG`: marks an error frame in the id word.
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// Longest interface name kept (Linux `IFNAMSIZ - 1`).
pub const MAX_IFACE_LEN: usize = 15;

/// A candump log sink: interface name, the time to stamp, and counters.
///
/// Time is not read from a clock: the owner calls [`CandumpWriter::set_time`] each cycle (simulated or
/// executor time), and `epoch` is added to it so logs can carry wall-clock-like stamps. Writing uses
/// `core::fmt` into `W` and allocates nothing itself; give it a buffered file or a pre-sized buffer. A
/// failed write is counted ([`CandumpWriter::write_errors`]) and never fails the bus operation.
#[derive(Debug)]
pub struct CandumpWriter<W> {
    out: W,
    iface: [u8; MAX_IFACE_LEN],
    iface_len: usize,
    now: Duration,
    epoch: Duration,
    lines: u64,
    write_errors: u64,
}

impl<W: Write> CandumpWriter<W> {
    /// Logs to `out` under interface name `iface` (cut to 15 bytes; spaces and non-ASCII bytes become
    /// `_`; empty becomes `can0`).
    pub fn new(out: W, iface: &str) -> Self {
        let mut name = [b'_'; MAX_IFACE_LEN];
        let mut n = 0;
        for b in iface.bytes().take(MAX_IFACE_LEN) {
            name[n] = if b.is_ascii_graphic() { b } else { b'_' };
            n += 1;
        }
        if n == 0 {
            name[..4].copy_from_slice(b"can0");
            n = 4;
        }
        Self {
            out,
            iface: name,
            iface_len: n,
            now: Duration::ZERO,
            epoch: Duration::ZERO,
            lines: 0,
            write_errors: 0,
        }
    }

    /// Adds `epoch` to every stamp (e.g. a start time since the Unix epoch).
    pub fn with_epoch(mut self, epoch: Duration) -> Self {
        self.epoch = epoch;
        self
    }
    /// Changes the epoch added to every stamp (an executor on the wall clock sets it each cycle so
    /// that stamps are the wall-clock time at which the cycle ran).
    pub fn set_epoch(&mut self, epoch: Duration) {
        self.epoch = epoch;
    }
    /// Sets the time stamped on the next frames.
    pub fn set_time(&mut self, now: Duration) {
        self.now = now;
    }
    /// Lines written.
    pub fn lines(&self) -> u64 {
        self.lines
    }
    /// Writes that failed.
    pub fn write_errors(&self) -> u64 {
        self.write_errors
    }
    /// The sink.
    pub fn writer(&self) -> &W {
        &self.out
    }
    /// The sink, mutably.
    pub fn writer_mut(&mut self) -> &mut W {
        &mut self.out
    }
    /// Flushes and returns the sink.
    pub fn into_inner(mut self) -> W {
        if self.out.flush().is_err() {
            self.write_errors += 1;
        }
        self.out
    }

    /// Writes one line for `f` at the current time.
    pub fn log(&mut self, f: &CanFrame) {
        let t = self.epoch.saturating_add(self.now);
        let iface = core::str::from_utf8(&self.iface[..self.iface_len]).unwrap_or("can0");
        if write_line(&mut self.out, t, iface, f).is_ok() {
            self.lines += 1;
        } else {
            self.write_errors += 1;
        }
    }

    /// Lends a logging view of `bus` for a call: every frame sent or received through it is logged.
    /// For buses lent per call (like [`super::bus_mem::MemPort`]).
    pub fn wrap<B: CanBus>(&mut self, bus: B) -> Logged<'_, B, W> {
        Logged { bus, log: self }
    }
}

fn logged_send<B: CanBus, W: Write>(
    bus: &mut B,
    log: &mut CandumpWriter<W>,
    f: &CanFrame,
) -> Result<(), BusError> {
    let r = bus.send(f);
    if r.is_ok() {
        log.log(f);
    }
    r
}

fn logged_recv<B: CanBus, W: Write>(
    bus: &mut B,
    log: &mut CandumpWriter<W>,
) -> Result<Option<CanFrame>, BusError> {
    let r = bus.try_recv();
    if let Ok(Some(f)) = &r {
        log.log(f);
    }
    r
}

/// A bus lent together with a [`CandumpWriter`] (see [`CandumpWriter::wrap`]).
#[derive(Debug)]
pub struct Logged<'a, B, W> {
    bus: B,
    log: &'a mut CandumpWriter<W>,
}

impl<B: CanBus, W: Write> CanBus for Logged<'_, B, W> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        logged_send(&mut self.bus, self.log, frame)
    }
    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        logged_recv(&mut self.bus, self.log)
    }
}

/// A [`CanBus`] that owns its inner bus and a [`CandumpWriter`]: every frame it sends and receives is
/// logged. Wrapped around the master's endpoint it logs every frame on the bus.
#[derive(Debug)]
pub struct CandumpLogger<B, W> {
    inner: B,
    log: CandumpWriter<W>,
}

impl<B: CanBus, W: Write> CandumpLogger<B, W> {
    /// Wraps `inner`, logging through `log`.
    pub fn new(inner: B, log: CandumpWriter<W>) -> Self {
        Self { inner, log }
    }
    /// Sets the time stamped on the next frames.
    pub fn set_time(&mut self, now: Duration) {
        self.log.set_time(now);
    }
    /// The log.
    pub fn log_mut(&mut self) -> &mut CandumpWriter<W> {
        &mut self.log
    }
    /// The wrapped bus.
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }
    /// Splits into bus and log.
    pub fn into_parts(self) -> (B, CandumpWriter<W>) {
        (self.inner, self.log)
    }
}

impl<B: CanBus, W: Write> CanBus for CandumpLogger<B, W> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        logged_send(&mut self.inner, &mut self.log, frame)
    }
    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        logged_recv(&mut self.inner, &mut self.log)
    }
}

/// Writes one candump log line for `f` at time `t`.
pub fn write_line<W: Write>(out: &mut W, t: Duration, iface: &str, f: &CanFrame) -> std::io::Result<()> {
    write!(out, "({:010}.{:06}) {} ", t.as_secs(), t.subsec_micros(), iface)?;
    if f.is_error() {
        write!(out, "{:08X}#", f.id() | CAN_ERR_FLAG)?;
    } else if f.is_extended() {
        write!(out, "{:08X}#", f.id())?;
    } else {
        write!(out, "{:03X}#", f.id())?;
    }
    if f.is_remote() {
        if f.dlc() > 0 {
            write!(out, "R{}", f.dlc())?;
        } else {
            write!(out, "R")?;
        }
    } else {
        for b in f.data() {
            write!(out, "{b:02X}")?;
        }
    }
    out.write_all(b"\n")
}

/// One parsed log line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogEntry<'a> {
    /// The timestamp.
    pub time: Duration,
    /// The interface name.
    pub iface: &'a str,
    /// The frame.
    pub frame: CanFrame,
}

/// A line that is not in candump log format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ParseError {
    /// Missing `(sec.usec)` timestamp.
    #[error("candump line: bad or missing timestamp")]
    BadTimestamp,
    /// Missing interface or `ID#DATA` field.
    #[error("candump line: missing field")]
    MissingField,
    /// The id is not hex or too large.
    #[error("candump line: bad identifier")]
    BadId,
    /// Data is not an even number of hex digits, or more than eight bytes.
    #[error("candump line: bad data")]
    BadData,
}

fn hex_nibble(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

/// Parses one candump log line.
pub fn parse_line(line: &str) -> Result<LogEntry<'_>, ParseError> {
    let mut it = line.split_ascii_whitespace();
    let ts = it.next().ok_or(ParseError::MissingField)?;
    let iface = it.next().ok_or(ParseError::MissingField)?;
    let body = it.next().ok_or(ParseError::MissingField)?;
    let ts = ts.strip_prefix('(').and_then(|s| s.strip_suffix(')')).ok_or(ParseError::BadTimestamp)?;
    let (sec, frac) = ts.split_once('.').ok_or(ParseError::BadTimestamp)?;
    let sec: u64 = sec.parse().map_err(|_| ParseError::BadTimestamp)?;
    if frac.is_empty() || frac.len() > 9 || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return Err(ParseError::BadTimestamp);
    }
    let mut nanos: u32 = frac.parse().map_err(|_| ParseError::BadTimestamp)?;
    for _ in frac.len()..9 {
        nanos *= 10;
    }
    let time = Duration::new(sec, nanos);

    let (id_s, data_s) = body.split_once('#').ok_or(ParseError::MissingField)?;
    if id_s.is_empty() || id_s.len() > 8 {
        return Err(ParseError::BadId);
    }
    let raw_id = u32::from_str_radix(id_s, 16).map_err(|_| ParseError::BadId)?;
    let extended = id_s.len() > 3;
    let is_err = extended && raw_id & CAN_ERR_FLAG != 0;

    let frame = if let Some(rest) = data_s.strip_prefix(['R', 'r']) {
        let dlc: u8 = if rest.is_empty() { 0 } else { rest.parse().map_err(|_| ParseError::BadData)? };
        if extended {
            return Err(ParseError::BadId);
        }
        CanFrame::new_remote(raw_id as u16, dlc).map_err(|_| ParseError::BadData)?
    } else {
        let b = data_s.as_bytes();
        if b.len() % 2 != 0 || b.len() > 16 {
            return Err(ParseError::BadData);
        }
        let mut data = [0u8; 8];
        for (i, pair) in b.chunks_exact(2).enumerate() {
            let hi = hex_nibble(pair[0]).ok_or(ParseError::BadData)?;
            let lo = hex_nibble(pair[1]).ok_or(ParseError::BadData)?;
            data[i] = hi << 4 | lo;
        }
        let data = &data[..b.len() / 2];
        if is_err {
            CanFrame::new_error(raw_id & !CAN_ERR_FLAG, data)
        } else if extended {
            CanFrame::new_extended(raw_id, data)
        } else if raw_id > 0x7FF {
            return Err(ParseError::BadId);
        } else {
            CanFrame::new(raw_id as u16, data)
        }
        .map_err(|_| ParseError::BadId)?
    };
    Ok(LogEntry { time, iface, frame })
}
