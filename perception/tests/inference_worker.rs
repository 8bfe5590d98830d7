//! The inference worker: the shipped networks give the same bits on the worker as on the calling
//! thread, the caller allocates nothing, the worker's allocations stay within the documented bound,
//! and a late, failing or dead worker is a typed error, never a hang or a panic.

use std::time::{Duration, Instant};

use sang_perception::people::encode::{DET_CHANNELS, DET_H, DET_W, GRID_CELLS, ORIENT_H, ORIENT_W};
use sang_perception::people::onnx::{
    InThreadNet, OnnxError, OnnxNet, DETECTOR_FORMAT, DETECTOR_RUN_ALLOCATIONS_MAX, ORIENTATION_FORMAT,
    ORIENTATION_RUN_ALLOCATIONS_MAX, ORIENT_BATCH,
};
use sang_perception::people::worker::{Inference, InferenceWorker};
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

const DETECTOR: &[u8] = include_bytes!("../../models/detector-synthetic.onnx");
const ORIENTATION: &[u8] = include_bytes!("../../models/orientation-synthetic.onnx");

const DET_SHAPE: [usize; 4] = [1, 1, DET_H, DET_W];
const DET_OUT: usize = DET_CHANNELS * GRID_CELLS;
const ORIENT_SHAPE: [usize; 4] = [ORIENT_BATCH, 1, ORIENT_H, ORIENT_W];
const ORIENT_OUT: usize = 2 * ORIENT_BATCH;

/// Depth-like inputs in 0..1 with a near blob that moves with `k`, zeros where depth is missing.
fn input(len: usize, width: usize, k: usize) -> Vec<f32> {
    let mut s = (k as u32).wrapping_mul(2_654_435_761).wrapping_add(1);
    (0..len)
        .map(|i| {
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let (x, y) = (i % width, i / width);
            let near = (x + 7 * k) % width < width / 4 && y % 64 > 10;
            let noise = (s >> 9) as f32 / (1u32 << 23) as f32 * 0.02;
            match s >> 28 {
                0 => 0.0,
                _ if near => 0.3 + noise,
                _ => 0.8 + noise,
            }
        })
        .collect()
}

fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

#[test]
fn worker_output_is_bit_identical_to_an_in_thread_run() {
    for (bytes, format, shape, out_len, runs) in [
        (DETECTOR, DETECTOR_FORMAT, DET_SHAPE, DET_OUT, 40),
        (ORIENTATION, ORIENTATION_FORMAT, ORIENT_SHAPE, ORIENT_OUT, 20),
    ] {
        let mut worker = OnnxNet::from_bytes(bytes, format, shape, out_len).unwrap();
        let (mut local, _) = InThreadNet::from_bytes(bytes, format, shape, out_len).unwrap();
        let (mut a, mut b) = (vec![0.0; out_len], vec![f32::NAN; out_len]);
        for k in 0..runs {
            let x = input(local.input_len(), shape[3], k);
            worker.run(&x, &mut a).unwrap();
            local.run(&x, &mut b).unwrap();
            assert!(
                same_bits(&a, &b),
                "{format} run {k}: the worker's output differs from the in-thread run"
            );
            assert!(a.iter().all(|v| v.is_finite()));
        }
    }
}

/// The orientation estimator's plan: one crop at a time over the batch. Each crop's outputs are its
/// own (the same bits whatever the other slots hold, and run after run), and they agree with the
/// plan of the whole batch to float rounding. Not to the bit on every CPU: tract picks its matrix
/// kernels by CPU and shape, and with AVX-512 the batch plan sums in another order (1-7 ulps on an
/// AMD EPYC development VM, where they were equal bits on the machine before). The per-image plan
/// is the onboard one, so onboard results do not depend on how many people are in view.
#[test]
fn per_image_runs_are_each_crops_own_and_agree_with_one_batch_run() {
    const CROP: usize = ORIENT_W * ORIENT_H;
    let mut per_image =
        OnnxNet::per_image(ORIENTATION, ORIENTATION_FORMAT, [1, 1, ORIENT_H, ORIENT_W], 2, ORIENT_BATCH)
            .unwrap();
    let (mut batch, _) =
        InThreadNet::from_bytes(ORIENTATION, ORIENTATION_FORMAT, ORIENT_SHAPE, ORIENT_OUT).unwrap();
    let (mut a, mut b, mut c) =
        (vec![0.0; ORIENT_OUT], vec![f32::NAN; ORIENT_OUT], vec![f32::NAN; ORIENT_OUT]);
    for k in 0..20 {
        let mut x = input(batch.input_len(), ORIENT_W, k);
        // Unused slots are zero, as the estimator leaves them.
        let used = k % ORIENT_BATCH;
        x[used * CROP..].fill(0.0);
        per_image.run(&x, &mut a).unwrap();
        batch.run(&x, &mut b).unwrap();
        for (i, (p, q)) in a.iter().zip(&b).enumerate() {
            assert!((p - q).abs() <= 1e-5 * q.abs().max(1.0), "run {k} output {i}: per image {p}, batch {q}");
        }
        per_image.run(&x, &mut c).unwrap();
        assert!(same_bits(&a, &c), "run {k}: a second per-image run gave other bits");
        for j in 0..used {
            let mut alone = vec![0.0; x.len()];
            alone[j * CROP..(j + 1) * CROP].copy_from_slice(&x[j * CROP..(j + 1) * CROP]);
            per_image.run(&alone, &mut c).unwrap();
            assert!(
                same_bits(&a[2 * j..2 * j + 2], &c[2 * j..2 * j + 2]),
                "run {k}: crop {j} alone gave other bits"
            );
        }
    }
    assert_eq!(
        OnnxNet::per_image(ORIENTATION, ORIENTATION_FORMAT, [2, 1, ORIENT_H, ORIENT_W], 2, 10)
            .err()
            .map(|e| matches!(e, OnnxError::Load(_))),
        Some(true)
    );
}

#[test]
fn the_caller_allocates_nothing_and_the_worker_stays_within_its_bound() {
    for (format, shape, out_len, runs, bound) in [
        (DETECTOR_FORMAT, DET_SHAPE, DET_OUT, 2000, DETECTOR_RUN_ALLOCATIONS_MAX),
        (ORIENTATION_FORMAT, ORIENT_SHAPE, ORIENT_OUT, 300, ORIENTATION_RUN_ALLOCATIONS_MAX),
    ] {
        let mut net = match format {
            DETECTOR_FORMAT => OnnxNet::from_bytes(DETECTOR, format, shape, out_len),
            // As the orientation estimator plans it.
            _ => OnnxNet::per_image(ORIENTATION, format, [1, 1, ORIENT_H, ORIENT_W], 2, ORIENT_BATCH),
        }
        .unwrap();
        let len: usize = shape.iter().product();
        let inputs: Vec<Vec<f32>> = (0..8).map(|k| input(len, shape[3], k)).collect();
        let mut out = vec![0.0; out_len];
        let before = net.stats();
        let (checksum, allocs) = count_allocations(|| {
            let mut checksum = 0.0f64;
            for k in 0..runs {
                net.run(&inputs[k % inputs.len()], &mut out).unwrap();
                checksum += f64::from(out[k % out_len]);
            }
            checksum
        });
        assert!(checksum.is_finite());
        assert_eq!(allocs, 0, "{format}: {allocs} allocations on the calling thread over {runs} runs");
        let after = net.stats();
        eprintln!("{format}: worker {after:?}");
        assert_eq!(after.runs - before.runs, runs as u64);
        assert_eq!(after.failed, 0);
        // Every run allocates on the worker (tract), within the documented bound.
        let per_run = (after.allocations - before.allocations) as f64 / runs as f64;
        assert!(per_run >= 1.0, "{format}: the worker's allocations are not counted ({per_run} per run)");
        assert!(after.allocations_max <= bound, "{format}: {} allocations in one run", after.allocations_max);
    }
}

/// Doubles its input, after sleeping `input[0]` seconds when positive; fails when it is -1 and
/// panics when it is -2.
struct Fake;

impl Inference for Fake {
    fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), OnnxError> {
        if input[0] > 0.0 {
            std::thread::sleep(Duration::from_secs_f32(input[0]));
        } else if input[0] == -1.0 {
            return Err(OnnxError::Run("asked to fail".into()));
        } else if input[0] == -2.0 {
            panic!("asked to panic");
        }
        for (o, i) in output.iter_mut().zip(input) {
            *o = 2.0 * i;
        }
        Ok(())
    }
}

#[test]
fn a_late_worker_times_out_then_is_busy_then_serves_again() {
    let mut w = InferenceWorker::spawn("fake", Fake, 3, 3).unwrap();
    w.set_timeout(Duration::from_millis(50));
    let mut out = [0.0; 3];
    w.run(&[0.0, 1.0, 2.0], &mut out).unwrap();
    assert_eq!(out, [0.0, 2.0, 4.0]);

    let start = Instant::now();
    assert_eq!(w.run(&[0.5, 1.0, 1.0], &mut out), Err(OnnxError::WorkerTimeout { waited_ms: 50 }));
    assert!(start.elapsed() < Duration::from_millis(450), "the call waited for the late run");
    assert_eq!(out, [0.0, 2.0, 4.0], "a timed-out call wrote its output");
    // The late run is still going: calls fail at once instead of queueing behind it.
    assert_eq!(w.run(&[0.0, 5.0, 5.0], &mut out), Err(OnnxError::WorkerBusy));
    let deadline = Instant::now() + Duration::from_secs(10);
    while w.stats().runs < 2 {
        assert!(Instant::now() < deadline, "the late run never ended");
        std::thread::sleep(Duration::from_millis(10));
    }
    // Its result is discarded; the next call gets its own.
    w.run(&[0.0, 3.0, -1.5], &mut out).unwrap();
    assert_eq!(out, [0.0, 6.0, -3.0]);
    assert_eq!(w.stats().runs, 3);
}

#[test]
fn a_failing_run_is_its_error_and_a_dead_worker_says_so() {
    let mut w = InferenceWorker::spawn("fake", Fake, 2, 2).unwrap();
    w.set_timeout(Duration::from_secs(30));
    let mut out = [0.0; 2];
    assert_eq!(w.run(&[-1.0, 1.0], &mut out), Err(OnnxError::Run("asked to fail".into())));
    assert_eq!(w.run(&[0.0, 1.0], &mut out), Ok(()));
    assert_eq!(out, [0.0, 2.0]);
    assert_eq!((w.stats().runs, w.stats().failed), (2, 1));
    assert_eq!(w.run(&[1.0], &mut out), Err(OnnxError::InputSize { got: 1, expected: 2 }));
    assert_eq!(w.run(&[1.0, 1.0], &mut [0.0; 3]), Err(OnnxError::OutputSize { got: 3, expected: 2 }));

    // The worker panics: this call and every later one fail at once, well before the timeout.
    let start = Instant::now();
    assert_eq!(w.run(&[-2.0, 0.0], &mut out), Err(OnnxError::WorkerDied));
    assert_eq!(w.run(&[0.0, 1.0], &mut out), Err(OnnxError::WorkerDied));
    assert!(start.elapsed() < Duration::from_secs(20));
    assert_eq!(out, [0.0, 2.0]);
}
