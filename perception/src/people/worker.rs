//! A network run on a dedicated thread, so the cycle thread allocates nothing.
//!
//! tract allocates every tensor of every run (see [`super::onnx`] for the measured counts), and its
//! API has no caller-owned outputs. An [`InferenceWorker`] moves those allocations off the cycle
//! thread: it owns one [`Inference`] on a thread started at construction, and a call hands the input
//! to it through a buffer allocated once and takes the output back from another. The cycle thread's
//! side is a mutex, two condition variables and two copies of fixed length: no allocation (proved
//! by `perception/tests/people_alloc.rs` with the per-thread counting allocator).
//!
//! - **Same bits.** The worker runs the very computation the caller would have run in its own
//!   thread, on the same input, one call at a time; threads change nothing in floating point, so
//!   the output is bit-identical to an in-thread run (tested).
//! - **Not a hang.** A call waits at most its timeout ([`DEFAULT_TIMEOUT`] unless set) and then fails
//!   with [`OnnxError::WorkerTimeout`]. The late run is not cancelled (tract cannot be interrupted):
//!   until it ends, calls fail at once with [`OnnxError::WorkerBusy`] rather than queue, and its
//!   result is discarded. The timeout is there to detect a stuck worker, not to judge latency (the
//!   watchdog does that): a timeout changes a cycle's output, so it must lie far above any honest
//!   run, or lockstep runs would stop being deterministic on a loaded machine.
//! - **Not a panic.** A worker that panicked or exited makes every later call fail at once with
//!   [`OnnxError::WorkerDied`].
//! - **Bounded.** The worker counts the allocations of each run on its own thread
//!   ([`WorkerStats`]; zero unless the counting allocator is installed): a fixed model and input
//!   shape make a bounded count, measured in [`super::onnx`].
//!
//! The waits read the monotonic clock inside the condition variable; nothing of the computation does.

use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use sang_runtime::alloc_counter::allocations;

use super::onnx::OnnxError;

/// How long a call waits for the worker by default: far above an honest run of the shipped
/// networks (about 2 and 8 ms in a release build, tens of ms in a test build), so that only a stuck
/// worker trips it.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(2);

/// A computation with a fixed input and output length that the worker runs.
pub trait Inference: Send + 'static {
    /// Runs on `input` into `output` (the lengths the worker was built with).
    fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), OnnxError>;
}

/// What the worker has done so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WorkerStats {
    /// Runs finished (failed ones included).
    pub runs: u64,
    /// Runs that returned an error.
    pub failed: u64,
    /// Heap allocations on the worker's thread over all runs (zero without the counting allocator).
    pub allocations: u64,
    /// The most allocations of one run.
    pub allocations_max: u64,
    /// Allocations of the last run.
    pub allocations_last: u64,
}

/// The buffers and flags the caller and the worker share, behind one mutex.
#[derive(Debug)]
struct Slot {
    /// The caller's input; the worker swaps it for its own buffer when it takes a request.
    input: Box<[f32]>,
    /// The worker's output of request `done`; swapped in by the worker.
    output: Box<[f32]>,
    /// The result of request `done`.
    result: Result<(), OnnxError>,
    /// The last request posted (1, 2, ...; 0 = none).
    requested: u64,
    /// The last request finished; `done < requested` while the worker runs one.
    done: u64,
    stop: bool,
    /// The worker thread has ended (panic or exit).
    dead: bool,
    stats: WorkerStats,
}

#[derive(Debug)]
struct Shared {
    slot: Mutex<Slot>,
    /// Signalled when a request is posted or the worker must stop.
    to_worker: Condvar,
    /// Signalled when a request is done or the worker died.
    to_caller: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Slot> {
        // Neither side panics while holding the lock; if one did, the flags are still consistent.
        self.slot.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// Marks the worker dead when its thread ends, however it ends.
struct DeadOnExit(Arc<Shared>);

impl Drop for DeadOnExit {
    fn drop(&mut self) {
        self.0.lock().dead = true;
        self.0.to_caller.notify_all();
    }
}

/// One [`Inference`] on its own thread (see the module note).
#[derive(Debug)]
pub struct InferenceWorker {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    input_len: usize,
    output_len: usize,
    timeout: Duration,
}

impl InferenceWorker {
    /// Starts a thread named `name` that owns `inference`, with buffers for `input_len` inputs and
    /// `output_len` outputs.
    pub fn spawn<I: Inference>(
        name: &str,
        inference: I,
        input_len: usize,
        output_len: usize,
    ) -> Result<Self, OnnxError> {
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot {
                input: vec![0.0; input_len].into_boxed_slice(),
                output: vec![0.0; output_len].into_boxed_slice(),
                result: Ok(()),
                requested: 0,
                done: 0,
                stop: false,
                dead: false,
                stats: WorkerStats::default(),
            }),
            to_worker: Condvar::new(),
            to_caller: Condvar::new(),
        });
        let theirs = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || work(theirs, inference, input_len, output_len))
            .map_err(|e| OnnxError::WorkerStart(e.to_string()))?;
        Ok(Self { shared, thread: Some(thread), input_len, output_len, timeout: DEFAULT_TIMEOUT })
    }

    /// How long a call waits for the worker before it fails with [`OnnxError::WorkerTimeout`].
    pub fn set_timeout(&mut self, timeout: Duration) {
        self.timeout = timeout;
    }

    /// The call timeout.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// The worker's statistics.
    pub fn stats(&self) -> WorkerStats {
        self.shared.lock().stats
    }

    /// The worker's POSIX thread (for a bench to read its CPU-time clock from outside); `None`
    /// once it is detached.
    #[cfg(unix)]
    pub fn pthread(&self) -> Option<std::os::unix::thread::RawPthread> {
        use std::os::unix::thread::JoinHandleExt;
        self.thread.as_ref().map(JoinHandleExt::as_pthread_t)
    }

    /// Runs the worker's inference on `input` into `output`, waiting at most the timeout. Allocates
    /// nothing on the calling thread.
    pub fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), OnnxError> {
        if input.len() != self.input_len {
            return Err(OnnxError::InputSize { got: input.len(), expected: self.input_len });
        }
        if output.len() != self.output_len {
            return Err(OnnxError::OutputSize { got: output.len(), expected: self.output_len });
        }
        let mut slot = self.shared.lock();
        if slot.dead {
            return Err(OnnxError::WorkerDied);
        }
        if slot.done < slot.requested {
            // Still on a request an earlier call gave up on.
            return Err(OnnxError::WorkerBusy);
        }
        slot.input.copy_from_slice(input);
        slot.requested += 1;
        let seq = slot.requested;
        self.shared.to_worker.notify_one();
        let (mut slot, _) = self
            .shared
            .to_caller
            .wait_timeout_while(slot, self.timeout, |s| s.done < seq && !s.dead)
            .unwrap_or_else(PoisonError::into_inner);
        if slot.done == seq {
            std::mem::replace(&mut slot.result, Ok(()))?;
            output.copy_from_slice(&slot.output);
            Ok(())
        } else if slot.dead {
            Err(OnnxError::WorkerDied)
        } else {
            Err(OnnxError::WorkerTimeout { waited_ms: self.timeout.as_millis() as u64 })
        }
    }
}

impl Drop for InferenceWorker {
    fn drop(&mut self) {
        let idle = {
            let mut slot = self.shared.lock();
            slot.stop = true;
            slot.done == slot.requested
        };
        self.shared.to_worker.notify_all();
        // An idle worker ends at once; a stuck one is left to end on its own rather than hang the
        // drop (it holds only its own buffers and the shared slot).
        if let Some(thread) = self.thread.take() {
            if idle {
                let _ = thread.join();
            }
        }
    }
}

/// The worker thread: takes requests until told to stop.
fn work<I: Inference>(shared: Arc<Shared>, mut inference: I, input_len: usize, output_len: usize) {
    let _dead_on_exit = DeadOnExit(Arc::clone(&shared));
    let mut input = vec![0.0; input_len].into_boxed_slice();
    let mut output = vec![0.0; output_len].into_boxed_slice();
    let mut slot = shared.lock();
    loop {
        slot = shared
            .to_worker
            .wait_while(slot, |s| !s.stop && s.done == s.requested)
            .unwrap_or_else(PoisonError::into_inner);
        if slot.stop {
            return;
        }
        let seq = slot.requested;
        std::mem::swap(&mut slot.input, &mut input);
        drop(slot);
        let before = allocations();
        let result = inference.run(&input, &mut output);
        let allocs = allocations() - before;
        slot = shared.lock();
        std::mem::swap(&mut slot.output, &mut output);
        let stats = &mut slot.stats;
        stats.runs += 1;
        stats.failed += u64::from(result.is_err());
        stats.allocations += allocs;
        stats.allocations_max = stats.allocations_max.max(allocs);
        stats.allocations_last = allocs;
        slot.result = result;
        slot.done = seq;
        shared.to_caller.notify_all();
    }
}
