//! The iceoryx2 side of the multi-process stack, shared by the launcher and the nodes: ports for a
//! topic by index (typed through [`crate::messages::with_payload`], the one topic-to-type
//! dispatch), the run's service names, and the bounded wait for one cycle's message.

use std::time::{Duration, Instant};

use anyhow::bail;
use sang_runtime::ipc::{IpcError, IpcNode, IpcPublisher, IpcSubscriber, IpcWake, Woken};
use sang_runtime::message::{Payload, Stamped};
use sang_runtime::topics;

use crate::messages::{with_payload, PayloadVisitor};

/// How long a node waits for a clock tick between checks that its launcher is alive.
pub(crate) const TICK_CHECK: Duration = Duration::from_millis(100);
/// A node whose clock has been silent this long ends (the launcher hung without ending the run);
/// the launcher's own wait for the nodes to connect is bounded the same way.
pub(crate) const CLOCK_SILENCE: Duration = Duration::from_secs(30);

/// A publisher of one topic, taking the message as bytes.
pub(crate) trait AnyPub {
    fn send_bytes(&self, bytes: &[u8]) -> anyhow::Result<()>;
}
/// A subscriber of one topic, giving the message as bytes.
pub(crate) trait AnySub {
    /// The oldest pending message's bytes into `out`; `false` when none.
    fn recv_bytes(&self, out: &mut Vec<u8>) -> Result<bool, IpcError>;
}
impl<T: Payload> AnyPub for IpcPublisher<T> {
    fn send_bytes(&self, bytes: &[u8]) -> anyhow::Result<()> {
        let m = Stamped::<T>::from_bytes(bytes)?;
        self.send(&m)?;
        Ok(())
    }
}
impl<T: Payload> AnySub for IpcSubscriber<T> {
    fn recv_bytes(&self, out: &mut Vec<u8>) -> Result<bool, IpcError> {
        let mut m = Stamped::<T>::default();
        let got = self.receive_into(&mut m)?;
        if got {
            out.clear();
            out.extend_from_slice(m.as_bytes());
        }
        Ok(got)
    }
}

pub(crate) fn service(prefix: &str, t: usize) -> String {
    format!("{prefix}/{}", topics::ALL[t].name)
}

pub(crate) fn wake_service(prefix: &str) -> String {
    format!("{prefix}/wake")
}

struct MakePublisher<'a>(&'a IpcNode, &'a str);
impl PayloadVisitor for MakePublisher<'_> {
    type Output = Result<Box<dyn AnyPub>, IpcError>;
    fn visit<T: Payload>(self) -> Self::Output {
        Ok(Box::new(self.0.publisher::<T>(self.1)?))
    }
}

struct MakeSubscriber<'a>(&'a IpcNode, &'a str);
impl PayloadVisitor for MakeSubscriber<'_> {
    type Output = Result<Box<dyn AnySub>, IpcError>;
    fn visit<T: Payload>(self) -> Self::Output {
        Ok(Box::new(self.0.subscriber::<T>(self.1)?))
    }
}

pub(crate) fn publisher(node: &IpcNode, prefix: &str, t: usize) -> anyhow::Result<Box<dyn AnyPub>> {
    let n = service(prefix, t);
    match with_payload(t, MakePublisher(node, &n)) {
        Some(p) => Ok(p?),
        None => bail!("topic {} is not carried between nodes", topics::ALL[t].name),
    }
}

pub(crate) fn subscriber(node: &IpcNode, prefix: &str, t: usize) -> anyhow::Result<Box<dyn AnySub>> {
    let n = service(prefix, t);
    match with_payload(t, MakeSubscriber(node, &n)) {
        Some(s) => Ok(s?),
        None => bail!("topic {} is not carried between nodes", topics::ALL[t].name),
    }
}

pub(crate) fn cycle_of(bytes: &[u8]) -> u64 {
    bytes.get(..8).and_then(|b| b.try_into().ok()).map_or(u64::MAX, u64::from_le_bytes)
}

/// How a wait for one input ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Input {
    /// The wanted cycle's message (or, when not strict, a newer one) is in the buffer.
    Arrived,
    /// The deadline passed; `older`: an older message arrived meanwhile and is in the buffer (the
    /// freshest there is).
    Missing { older: bool },
    /// SIGINT/SIGTERM.
    Interrupted,
}

/// Waits until `deadline` for `sub`'s message of cycle `k`, sleeping on `wake` between checks (older
/// messages are passed over). `strict`: a newer cycle is a protocol error (lockstep), else it is
/// taken (real time, after falling behind).
pub(crate) struct Waiter<'a> {
    pub(crate) node: &'a IpcNode,
    pub(crate) wake: &'a IpcWake,
    pub(crate) strict: bool,
}

impl Waiter<'_> {
    pub(crate) fn wait_for(
        &self,
        sub: &dyn AnySub,
        k: u64,
        buf: &mut Vec<u8>,
        deadline: Instant,
        what: &str,
    ) -> anyhow::Result<Input> {
        let Self { node, wake, strict } = *self;
        let mut older = false;
        loop {
            while sub.recv_bytes(buf)? {
                let c = cycle_of(buf);
                if c == k || (c > k && !strict) {
                    return Ok(Input::Arrived);
                }
                if c > k {
                    bail!("{what}: cycle {c} arrived while waiting for cycle {k}");
                }
                older = true;
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(Input::Missing { older });
            }
            if wake.wait(node, deadline - now)? == Woken::Interrupted {
                return Ok(Input::Interrupted);
            }
        }
    }
}
