//! A socketcand-compatible CAN-over-TCP server on loopback, so that tools that speak socketcand
//! (python-can's `socketcand` interface, and through it python's `canopen`) sit on the other end of
//! the project's bus: [`SocketcandServer`] is a [`CanBus`] whose one peer is the TCP client.
//!
//! The subset of socketcand's ASCII protocol that python-can uses, in raw mode:
//!
//! | direction | text |
//! | --- | --- |
//! | server -> client on connect | `< hi >` |
//! | client -> server | `< open can0 >`, answered `< ok >`; `< rawmode >`, answered `< ok >` |
//! | client -> server, a frame | `< send 123 3 11 22 33 >` (id hex; length; bytes hex, 1-2 digits) |
//! | server -> client, a frame | `< frame 123 12.000000 112233 >` (id hex, 3 digits if 11-bit; time s.us; data hex) |
//!
//! Lockstep with a peer that runs on its own thread: [`SocketcandServer::barrier`] sends the peer
//! a marker frame and reads until the peer echoes it. A peer that handles frames in order (python-
//! can's notifier does) has by then sent every answer to what it was sent before the marker, so a
//! test steps both sides in simulated time without any wall-clock threshold.
//!
//! # Why hand-written
//! socketcand itself is a Linux daemon that bridges to a SocketCAN interface (it needs `vcan`,
//! i.e. root and a kernel module); no crate implements its server side. The protocol subset is a
//! few lines of text, so it is written here. Loopback only: the server binds 127.0.0.1.

use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::time::{Duration, Instant};

use super::frame::{BusError, CanBus, CanFrame};

/// Frames read from the peer and not yet taken with [`CanBus::try_recv`], at most.
pub const RX_CAPACITY: usize = 1024;

/// Why the server or its peer failed.
#[derive(Debug, thiserror::Error)]
pub enum SocketcandError {
    /// A socket operation failed.
    #[error("socketcand: {what}: {error}")]
    Io {
        /// What was being done.
        what: &'static str,
        /// The error.
        error: std::io::Error,
    },
    /// The peer did not do what the protocol asks in time (the wait is a failure bound, not a
    /// measurement).
    #[error("socketcand: no {what} from the peer within {waited:?}")]
    Timeout {
        /// What was awaited.
        what: &'static str,
        /// How long.
        waited: Duration,
    },
    /// The peer closed the connection.
    #[error("socketcand: the peer closed the connection")]
    Closed,
    /// The peer sent text the protocol does not allow.
    #[error("socketcand: bad message from the peer: {0:?}")]
    Bad(String),
}

fn io(what: &'static str) -> impl FnOnce(std::io::Error) -> SocketcandError {
    move |error| SocketcandError::Io { what, error }
}

/// A listening server; [`SocketcandListener::accept`] gives the connected [`SocketcandServer`].
#[derive(Debug)]
pub struct SocketcandListener {
    listener: TcpListener,
}

impl SocketcandListener {
    /// Listens on 127.0.0.1 on a free port.
    pub fn bind() -> Result<Self, SocketcandError> {
        let listener = TcpListener::bind(("127.0.0.1", 0)).map_err(io("binding 127.0.0.1"))?;
        Ok(Self { listener })
    }
    /// The port.
    pub fn port(&self) -> Result<u16, SocketcandError> {
        Ok(self.listener.local_addr().map_err(io("local address"))?.port())
    }
    /// Accepts one client within `wait` and runs the handshake (`hi`, `open`, `rawmode`).
    pub fn accept(self, wait: Duration) -> Result<SocketcandServer, SocketcandError> {
        self.listener.set_nonblocking(true).map_err(io("listener"))?;
        let deadline = Instant::now() + wait;
        let stream = loop {
            match self.listener.accept() {
                Ok((s, _)) => break s,
                Err(e) if e.kind() == ErrorKind::WouldBlock => {
                    if Instant::now() > deadline {
                        return Err(SocketcandError::Timeout { what: "connection", waited: wait });
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e) => return Err(SocketcandError::Io { what: "accept", error: e }),
            }
        };
        stream.set_nonblocking(false).map_err(io("stream"))?;
        stream.set_nodelay(true).map_err(io("stream"))?;
        let mut s = SocketcandServer {
            stream,
            text: Vec::with_capacity(4096),
            rx: VecDeque::with_capacity(RX_CAPACITY),
            time: Duration::ZERO,
            dropped: 0,
            sent: 0,
            received: 0,
        };
        s.write_text(b"< hi >")?;
        s.expect(|m| m.starts_with("< open "), "open", wait)?;
        s.write_text(b"< ok >")?;
        s.expect(|m| m == "< rawmode >", "rawmode", wait)?;
        s.write_text(b"< ok >")?;
        Ok(s)
    }
}

/// A connected socketcand server: a [`CanBus`] to its one TCP peer.
#[derive(Debug)]
pub struct SocketcandServer {
    stream: TcpStream,
    /// Text received and not yet parsed.
    text: Vec<u8>,
    rx: VecDeque<CanFrame>,
    time: Duration,
    dropped: u64,
    sent: u64,
    received: u64,
}

impl SocketcandServer {
    /// The time stamp put on frames sent to the peer from now on.
    pub fn set_time(&mut self, t: Duration) {
        self.time = t;
    }
    /// Frames dropped because the receive queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
    /// Frames sent to and received from the peer.
    pub fn counts(&self) -> (u64, u64) {
        (self.sent, self.received)
    }

    fn write_text(&mut self, t: &[u8]) -> Result<(), SocketcandError> {
        self.stream.write_all(t).map_err(io("send"))
    }

    /// Reads once (blocking up to `wait`) and parses every whole message; `on` sees the
    /// messages that are not frames. Returns false on timeout.
    fn read_some(
        &mut self,
        wait: Duration,
        mut on: impl FnMut(&str) -> Result<(), SocketcandError>,
        mut frame: impl FnMut(&mut Self, CanFrame),
    ) -> Result<bool, SocketcandError> {
        self.stream.set_read_timeout(Some(wait.max(Duration::from_millis(1)))).map_err(io("stream"))?;
        let mut buf = [0u8; 4096];
        let n = match self.stream.read(&mut buf) {
            Ok(0) => return Err(SocketcandError::Closed),
            Ok(n) => n,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => return Ok(false),
            Err(e) => return Err(SocketcandError::Io { what: "receive", error: e }),
        };
        self.text.extend_from_slice(&buf[..n]);
        let mut start = 0;
        while let Some(end) = self.text[start..].iter().position(|&b| b == b'>') {
            let got = {
                let raw = &self.text[start..=start + end];
                let msg = std::str::from_utf8(raw).map_err(|_| SocketcandError::Bad(format!("{raw:?}")))?;
                let msg = msg.trim();
                if msg.starts_with("< send ") {
                    Some(parse_send(msg).ok_or_else(|| SocketcandError::Bad(msg.to_owned()))?)
                } else {
                    on(msg)?;
                    None
                }
            };
            start += end + 1;
            if let Some(f) = got {
                self.received += 1;
                frame(self, f);
            }
        }
        self.text.drain(..start);
        Ok(true)
    }

    fn expect(
        &mut self,
        ok: impl Fn(&str) -> bool,
        what: &'static str,
        wait: Duration,
    ) -> Result<(), SocketcandError> {
        let deadline = Instant::now() + wait;
        let mut seen = false;
        while !seen {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(SocketcandError::Timeout { what, waited: wait });
            }
            let on = |m: &str| {
                if !ok(m) {
                    return Err(SocketcandError::Bad(m.to_owned()));
                }
                seen = true;
                Ok(())
            };
            self.read_some(left, on, |_, _| {})?;
        }
        Ok(())
    }

    fn queue(&mut self, f: CanFrame) {
        if self.rx.len() >= RX_CAPACITY {
            self.dropped += 1;
        } else {
            self.rx.push_back(f);
        }
    }

    /// Sends the peer `marker` and reads (queueing every other frame for [`CanBus::try_recv`])
    /// until the peer sends a frame with `echo_id`; fails if that takes longer than `wait`.
    pub fn barrier(
        &mut self,
        marker: &CanFrame,
        echo_id: u32,
        wait: Duration,
    ) -> Result<(), SocketcandError> {
        self.send(marker).map_err(|_| SocketcandError::Closed)?;
        self.pump_until(|f| f.id() == echo_id, "barrier echo", wait).map(|_| ())
    }

    /// Reads (queueing every frame that `stop` does not match) until a frame matches `stop`, which
    /// is returned; fails if that takes longer than `wait`.
    pub fn pump_until(
        &mut self,
        stop: impl Fn(&CanFrame) -> bool,
        what: &'static str,
        wait: Duration,
    ) -> Result<CanFrame, SocketcandError> {
        let deadline = Instant::now() + wait;
        let mut found = None;
        while found.is_none() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(SocketcandError::Timeout { what, waited: wait });
            }
            self.read_some(
                left,
                |m| Err(SocketcandError::Bad(m.to_owned())),
                |s, f| {
                    if found.is_none() && stop(&f) {
                        found = Some(f);
                    } else {
                        s.queue(f);
                    }
                },
            )?;
        }
        found.ok_or(SocketcandError::Closed)
    }

    /// Waits (up to `wait`) for the peer to close the connection, queueing what it still sends.
    pub fn wait_closed(&mut self, wait: Duration) -> Result<(), SocketcandError> {
        let deadline = Instant::now() + wait;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(SocketcandError::Timeout { what: "close", waited: wait });
            }
            match self.read_some(left, |m| Err(SocketcandError::Bad(m.to_owned())), |s, f| s.queue(f)) {
                Err(SocketcandError::Closed) => return Ok(()),
                Err(e) => return Err(e),
                Ok(_) => {}
            }
        }
    }
}

/// Parses `< send ID LEN B0 B1 ... >`.
fn parse_send(msg: &str) -> Option<CanFrame> {
    let body = msg.strip_prefix("< send ")?.strip_suffix('>')?.trim();
    let mut parts = body.split_ascii_whitespace();
    let id_text = parts.next()?;
    let id = u32::from_str_radix(id_text, 16).ok()?;
    let len = usize::from_str_radix(parts.next()?, 16).ok()?;
    let mut data = [0u8; 8];
    if len > 8 {
        return None;
    }
    for d in data.iter_mut().take(len) {
        *d = u8::from_str_radix(parts.next()?, 16).ok()?;
    }
    if parts.next().is_some() {
        return None;
    }
    if id_text.len() > 3 {
        CanFrame::new_extended(id, &data[..len]).ok()
    } else {
        CanFrame::new(u16::try_from(id).ok()?, &data[..len]).ok()
    }
}

impl CanBus for SocketcandServer {
    /// Writes `< frame ... >` to the peer (into a stack buffer: no allocation).
    fn send(&mut self, f: &CanFrame) -> Result<(), BusError> {
        let mut buf = [0u8; 64];
        let mut w = &mut buf[..];
        let t = self.time;
        let ok = if f.is_extended() {
            write!(w, "< frame {:08X} {}.{:06} ", f.id(), t.as_secs(), t.subsec_micros())
        } else {
            write!(w, "< frame {:03X} {}.{:06} ", f.id(), t.as_secs(), t.subsec_micros())
        };
        let ok = ok
            .and_then(|_| f.data().iter().try_for_each(|b| write!(w, "{b:02X}")))
            .and_then(|_| write!(w, " >"));
        let left = w.len();
        if ok.is_err() {
            return Err(BusError::Io(ErrorKind::InvalidData));
        }
        let n = buf.len() - left;
        self.stream.write_all(&buf[..n]).map_err(|e| BusError::Io(e.kind()))?;
        self.sent += 1;
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        Ok(self.rx.pop_front())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn send_lines_parse_as_python_can_writes_them() {
        // python-can: f"< send {id:03X} {len:X} {' '.join(f'{x:x}' for x in data)} >"
        let f = parse_send("< send 601 8 40 0 10 0 0 0 0 0 >").unwrap();
        assert_eq!((f.id(), f.data()), (0x601, &[0x40, 0, 0x10, 0, 0, 0, 0, 0][..]));
        let f = parse_send("< send 080 0  >").unwrap();
        assert_eq!((f.id(), f.data().len()), (0x80, 0));
        let f = parse_send("< send 18FF0001 2 a b >").unwrap();
        assert!(f.is_extended());
        assert_eq!(parse_send("< send 601 9 0 0 0 0 0 0 0 0 0 >"), None);
        assert_eq!(parse_send("< send 601 2 0 >"), None);
        assert_eq!(parse_send("< send 601 1 0 0 >"), None);
        assert_eq!(parse_send("< send zz 0 >"), None);
    }
}
