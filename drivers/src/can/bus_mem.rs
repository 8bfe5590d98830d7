//! An in-memory CAN bus for tests and lockstep simulation.
//!
//! [`MemBus`] is the medium: a fixed number of ports, each with a receive queue of fixed capacity, all
//! allocated at construction. A frame sent on one port is delivered to every other port (CAN is a
//! broadcast bus), in send order. Nodes take turns: `bus.port(i)` lends one port as a [`CanBus`] for one
//! call, so a single thread can step the master and the simulated drives in a fixed order with no
//! locks and no allocation. A full receive queue drops the frame for that receiver and counts an
//! overrun, as a CAN controller's receive FIFO does.

use super::frame::{BusError, CanBus, CanFrame};

/// A fixed-capacity ring buffer of frames.
#[derive(Debug)]
struct Queue {
    buf: Box<[CanFrame]>,
    head: usize,
    len: usize,
}

impl Queue {
    fn new(capacity: usize) -> Self {
        Self { buf: vec![CanFrame::default(); capacity.max(1)].into_boxed_slice(), head: 0, len: 0 }
    }
    fn push(&mut self, f: CanFrame) -> bool {
        if self.len == self.buf.len() {
            return false;
        }
        let i = (self.head + self.len) % self.buf.len();
        self.buf[i] = f;
        self.len += 1;
        true
    }
    fn pop(&mut self) -> Option<CanFrame> {
        if self.len == 0 {
            return None;
        }
        let f = self.buf[self.head];
        self.head = (self.head + 1) % self.buf.len();
        self.len -= 1;
        Some(f)
    }
}

/// Counters of one port.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PortStats {
    /// Frames this port sent.
    pub sent: u64,
    /// Frames this port received.
    pub received: u64,
    /// Frames dropped because this port's receive queue was full.
    pub overruns: u64,
}

/// The shared medium of an in-memory bus.
#[derive(Debug)]
pub struct MemBus {
    queues: Box<[Queue]>,
    stats: Box<[PortStats]>,
    bus_off: bool,
    frames: u64,
}

impl MemBus {
    /// A bus with `ports` ports, each able to hold `depth` unread frames.
    pub fn new(ports: usize, depth: usize) -> Self {
        let ports = ports.max(1);
        Self {
            queues: (0..ports).map(|_| Queue::new(depth)).collect(),
            stats: vec![PortStats::default(); ports].into_boxed_slice(),
            bus_off: false,
            frames: 0,
        }
    }

    /// Number of ports.
    pub fn ports(&self) -> usize {
        self.queues.len()
    }

    /// Lends port `i` (taken modulo the port count) as a bus endpoint.
    pub fn port(&mut self, i: usize) -> MemPort<'_> {
        let i = i % self.queues.len();
        MemPort { bus: self, index: i }
    }

    /// Fault injection: puts the whole bus into (or out of) bus-off. While bus-off every send and
    /// receive on every port fails with [`BusError::BusOff`] and queued frames are discarded.
    pub fn set_bus_off(&mut self, off: bool) {
        self.bus_off = off;
        if off {
            for q in self.queues.iter_mut() {
                q.head = 0;
                q.len = 0;
            }
        }
    }

    /// Is the bus off?
    pub fn is_bus_off(&self) -> bool {
        self.bus_off
    }

    /// Counters of port `i`.
    pub fn stats(&self, i: usize) -> PortStats {
        self.stats.get(i).copied().unwrap_or_default()
    }

    /// Frames put on the bus so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }
}

/// One port of a [`MemBus`], lent for a call.
#[derive(Debug)]
pub struct MemPort<'a> {
    bus: &'a mut MemBus,
    index: usize,
}

impl CanBus for MemPort<'_> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        if self.bus.bus_off {
            return Err(BusError::BusOff);
        }
        self.bus.frames += 1;
        self.bus.stats[self.index].sent += 1;
        for (j, q) in self.bus.queues.iter_mut().enumerate() {
            if j != self.index && !q.push(*frame) {
                self.bus.stats[j].overruns += 1;
            }
        }
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        if self.bus.bus_off {
            return Err(BusError::BusOff);
        }
        let f = self.bus.queues[self.index].pop();
        if f.is_some() {
            self.bus.stats[self.index].received += 1;
        }
        Ok(f)
    }
}
