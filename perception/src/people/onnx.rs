//! The person detector and the orientation network, run with tract at a fixed input size.
//!
//! Both are plain ONNX files (written by `sang train detector|orientation`, readable by onnxruntime)
//! whose metadata says how they were trained. A network is parsed, typed to its fixed input shape,
//! optimised and planned once ([`InThreadNet`]); each run copies the input into a tensor and runs
//! the plan's kept state.
//!
//! Allocation: tract allocates every run, and cannot be made not to. Its operators' `eval` takes
//! and returns fresh `TVec<TValue>`s (there are no caller-owned outputs in tract 0.23's API, nor an
//! arena), so reusing the `SimpleState` and the plan, as this module does, leaves the per-run tensors.
//! Measured with the counting allocator (tract 0.23.10, the shipped networks, release build, from the
//! third run on; the first two allocate up to twice as much; `run_plan_with_eval` with an `eval`
//! that counts per node):
//!
//! | call | detector `[1,1,120,160]` | orientation `[20,1,64,32]` | orientation `[1,1,64,32]` |
//! | --- | --- | --- | --- |
//! | `Tensor::from_shape` (the input) | 1 | 1 | 1 |
//! | `tvec!` of the input | 1 | 1 | 1 |
//! | `SimpleState::run`'s own bookkeeping, reading the output | 0 | 0 | 0 |
//! | the operators' `eval` | 94 | 335 | 39 |
//! | of which `Im2col` / `LazyIm2col` | 18 (6 lazy) | 309 (3, one per image each) | 9 (3 lazy) |
//! | of which `DirectSpatialConv` | 29 | - | - |
//! | of which `OptMatMul`, `Pad`, `OptMaxPool`, `OptMaxByScalar`, `IntoShape` | 47 | 26 | 30 |
//! | a run | 96 | 337 | 41 (820 for the 20 crops) |
//!
//! So [`OnnxNet`] runs its plan on a dedicated worker thread ([`super::worker`]): the cycle thread
//! hands it the input in a buffer allocated once and takes the output from another, and allocates
//! nothing itself. The worker's allocations per call are bounded by the table (at most
//! [`DETECTOR_RUN_ALLOCATIONS_MAX`] and [`ORIENTATION_RUN_ALLOCATIONS_MAX`], asserted by
//! `perception/tests/inference_worker.rs` and `tools/tests/people_alloc.rs`), all of fixed sizes,
//! so they do not make the latency depend on the scene. Its output is bit-identical to an in-thread
//! run of the same plan. The orientation network runs its batch one crop at a time ([`PerImage`]):
//! each crop's outputs its own, equal to the batch plan's to float rounding (to the bit where tract
//! picks the same kernels for both; not with AVX-512), in less time (tract plans a lazy im2col for
//! one image).
//!
//! Fixed latency: the detector runs once per image at a fixed size; the orientation network runs
//! once per image on a fixed batch of [`ORIENT_BATCH`] crops (unused slots zero). People beyond the
//! batch get no estimate (the people stage passes them on facing unknown), so the cost never grows
//! with the people in view.

use std::collections::BTreeMap;
use std::sync::Arc;

use tract_onnx::prelude::*;
use tract_onnx::tract_hir::tract_core::plan::SimpleState;

use super::boxes::{Detections, PixelBox};
use super::encode::{
    decode_detections, detector_input, orientation_from_biternion, orientation_input, DecodeConfig,
    DET_CHANNELS, DET_H, DET_W, GRID_CELLS, ORIENT_H, ORIENT_W,
};
use super::worker::{Inference, InferenceWorker, WorkerStats};

/// Metadata key naming what a network is (`sang-detector-v2`, `sang-orientation-v2`).
pub const FORMAT_KEY: &str = "format";
/// Format of the person detector.
pub const DETECTOR_FORMAT: &str = "sang-detector-v2";
/// Format of the orientation network (v2: crops with their columns fitted to the person,
/// [`super::depth::person_columns`]).
pub const ORIENTATION_FORMAT: &str = "sang-orientation-v2";

/// A network could not be loaded or run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OnnxError {
    #[error("ONNX model: {0}")]
    Load(String),
    #[error("ONNX model is `{found}`, expected `{expected}`")]
    Format { expected: &'static str, found: String },
    #[error("ONNX run failed: {0}")]
    Run(String),
    #[error("ONNX output has {got} values, expected {expected}")]
    OutputSize { got: usize, expected: usize },
    #[error("depth image shorter than {width}x{height}")]
    ImageSize { width: usize, height: usize },
    #[error("ONNX input has {got} values, expected {expected}")]
    InputSize { got: usize, expected: usize },
    #[error("inference worker could not start: {0}")]
    WorkerStart(String),
    #[error("inference worker gave no answer within {waited_ms} ms")]
    WorkerTimeout { waited_ms: u64 },
    #[error("inference worker still runs a request an earlier call gave up on")]
    WorkerBusy,
    #[error("inference worker died")]
    WorkerDied,
}

/// The most heap allocations one detector run makes on the worker thread (the table in the module
/// note: 96, up to 200 in tract's first run, which the load's warm-up takes).
pub const DETECTOR_RUN_ALLOCATIONS_MAX: u64 = 300;
/// The most heap allocations one orientation call (its 20 per-image runs) makes on the worker
/// thread (41 a crop, 820 in all; up to 56 a crop in tract's first runs; see the module note).
pub const ORIENTATION_RUN_ALLOCATIONS_MAX: u64 = 1200;

type Plan = Arc<TypedRunnableModel>;

/// One network planned for a fixed input shape `[n, 1, h, w]` and a fixed output length, run on the
/// calling thread (allocating, see the module note).
#[derive(Debug)]
pub struct InThreadNet {
    state: SimpleState<TypedFact, Box<dyn TypedOp>>,
    shape: [usize; 4],
    output_len: usize,
}

impl InThreadNet {
    /// Parses `bytes`, checks its `format` metadata, and plans it for input `shape`; returns the net
    /// and the model's metadata.
    pub fn from_bytes(
        bytes: &[u8],
        format: &'static str,
        shape: [usize; 4],
        output_len: usize,
    ) -> Result<(Self, BTreeMap<String, String>), OnnxError> {
        let load = |e: TractError| OnnxError::Load(format!("{e:#}"));
        let onnx = tract_onnx::onnx();
        let proto = onnx.proto_model_for_read(&mut &bytes[..]).map_err(load)?;
        let metadata: BTreeMap<String, String> =
            proto.metadata_props.iter().map(|p| (p.key.clone(), p.value.clone())).collect();
        let found = metadata.get(FORMAT_KEY).cloned().unwrap_or_default();
        if found != format {
            return Err(OnnxError::Format { expected: format, found });
        }
        let plan: Plan = onnx
            .model_for_proto_model(&proto)
            .and_then(|m| m.with_input_fact(0, f32::fact(shape).into()))
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(load)?;
        let state = plan.spawn().map_err(load)?;
        let mut net = Self { state, shape, output_len };
        // One run at load checks the output size, so a mismatched model fails here, not in the loop.
        let zeros = vec![0.0; net.input_len()];
        let mut out = vec![0.0; output_len];
        net.run(&zeros, &mut out)?;
        Ok((net, metadata))
    }

    /// Values in one input.
    pub fn input_len(&self) -> usize {
        self.shape.iter().product()
    }

    /// Values in one output.
    pub fn output_len(&self) -> usize {
        self.output_len
    }

    /// Runs on `input` (length of the input shape) into `output` (the fixed output length).
    pub fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), OnnxError> {
        let tensor = Tensor::from_shape(&self.shape, input).map_err(|e| OnnxError::Run(format!("{e:#}")))?;
        let result = self.state.run(tvec!(tensor.into())).map_err(|e| OnnxError::Run(format!("{e:#}")))?;
        let run_err = |e: TractError| OnnxError::Run(format!("{e:#}"));
        let plain = result[0].try_as_plain_ram().map_err(run_err)?;
        let view = plain.as_slice::<f32>().map_err(run_err)?;
        if view.len() != self.output_len || output.len() != self.output_len {
            return Err(OnnxError::OutputSize { got: view.len(), expected: self.output_len });
        }
        output.copy_from_slice(view);
        Ok(())
    }
}

impl Inference for InThreadNet {
    fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), OnnxError> {
        InThreadNet::run(self, input, output)
    }
}

/// Warm-up runs on the worker at load: tract's first runs allocate more than later ones (200, 102,
/// then 96 for the detector), so the loop starts in the steady state.
const WARM_UP_RUNS: usize = 2;

/// One network with a fixed input shape and output length, run on its own worker thread: the
/// caller allocates nothing (see the module note).
#[derive(Debug)]
pub struct OnnxNet {
    worker: InferenceWorker,
    metadata: BTreeMap<String, String>,
}

impl OnnxNet {
    /// Parses `bytes`, checks its `format` metadata, plans it for input `shape` and starts its
    /// worker.
    pub fn from_bytes(
        bytes: &[u8],
        format: &'static str,
        shape: [usize; 4],
        output_len: usize,
    ) -> Result<Self, OnnxError> {
        let (net, metadata) = InThreadNet::from_bytes(bytes, format, shape, output_len)?;
        let input_len = net.input_len();
        Self::start(format, net, input_len, output_len, metadata)
    }

    /// Like [`OnnxNet::from_bytes`] for a batch of `images` images of `image_shape` (`[1, c, h, w]`,
    /// `image_output_len` outputs each), planned for one image and run on the batch one image at a
    /// time (see [`PerImage`]).
    pub fn per_image(
        bytes: &[u8],
        format: &'static str,
        image_shape: [usize; 4],
        image_output_len: usize,
        images: usize,
    ) -> Result<Self, OnnxError> {
        if image_shape[0] != 1 || images == 0 {
            return Err(OnnxError::Load(format!(
                "per-image plan of shape {image_shape:?} over {images} images"
            )));
        }
        let (net, metadata) = InThreadNet::from_bytes(bytes, format, image_shape, image_output_len)?;
        let input_len = images * net.input_len();
        Self::start(format, PerImage { net }, input_len, images * image_output_len, metadata)
    }

    fn start(
        format: &'static str,
        inference: impl Inference,
        input_len: usize,
        output_len: usize,
        metadata: BTreeMap<String, String>,
    ) -> Result<Self, OnnxError> {
        let name = match format {
            DETECTOR_FORMAT => "sang-detector",
            ORIENTATION_FORMAT => "sang-orientation",
            _ => "sang-onnx",
        };
        let worker = InferenceWorker::spawn(name, inference, input_len, output_len)?;
        let mut net = Self { worker, metadata };
        let zeros = vec![0.0; input_len];
        let mut out = vec![0.0; output_len];
        for _ in 0..WARM_UP_RUNS {
            net.run(&zeros, &mut out)?;
        }
        Ok(net)
    }

    /// The model's metadata (how it was trained).
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// Runs on `input` (length of the input shape) into `output` (the fixed output length), on the
    /// worker; allocates nothing on the calling thread.
    pub fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), OnnxError> {
        self.worker.run(input, output)
    }

    /// The worker (its statistics, timeout and thread).
    pub fn worker(&self) -> &InferenceWorker {
        &self.worker
    }

    /// The worker, to set its timeout.
    pub fn worker_mut(&mut self) -> &mut InferenceWorker {
        &mut self.worker
    }

    /// The worker's statistics.
    pub fn stats(&self) -> WorkerStats {
        self.worker.stats()
    }
}

/// A network planned for one image, run over a batch one image at a time: each image's outputs
/// depend on that image alone, and equal one run on the whole batch to float rounding (tested
/// against the batch plan; bit for bit only where tract picks the same matrix kernels for both
/// shapes, which it does not with AVX-512), in less time. Measured on the orientation network's 20 crops (release build, CPU time): p50
/// 7.0 ms against 8.2-8.5 ms for the batch of 20 (and 7.9 ms for 4 runs of 5), with a tighter p99,
/// since one image's activations stay in the core's cache; it allocates more per call (see the
/// module note).
#[derive(Debug)]
pub struct PerImage {
    net: InThreadNet,
}

impl Inference for PerImage {
    fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), OnnxError> {
        let (i, o) = (self.net.input_len(), self.net.output_len());
        if !input.len().is_multiple_of(i) || output.len() != input.len() / i * o {
            return Err(OnnxError::InputSize { got: input.len(), expected: output.len() / o * i });
        }
        for (x, y) in input.chunks_exact(i).zip(output.chunks_exact_mut(o)) {
            self.net.run(x, y)?;
        }
        Ok(())
    }
}

/// The person detector: depth image in, at most 64 boxes out.
#[derive(Debug)]
pub struct PersonDetector {
    net: OnnxNet,
    input: Box<[f32; DET_W * DET_H]>,
    raw: Box<[f32; DET_CHANNELS * GRID_CELLS]>,
    /// Decoding thresholds.
    pub decode: DecodeConfig,
    /// Cells with non-finite outputs so far.
    pub bad_cells: u64,
}

impl PersonDetector {
    /// Loads a detector written by `sang train detector`.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, OnnxError> {
        let net =
            OnnxNet::from_bytes(bytes, DETECTOR_FORMAT, [1, 1, DET_H, DET_W], DET_CHANNELS * GRID_CELLS)?;
        Ok(Self {
            net,
            input: Box::new([0.0; DET_W * DET_H]),
            raw: Box::new([0.0; DET_CHANNELS * GRID_CELLS]),
            decode: DecodeConfig::default(),
            bad_cells: 0,
        })
    }

    pub fn metadata(&self) -> &BTreeMap<String, String> {
        self.net.metadata()
    }

    /// The network (its worker).
    pub fn net(&self) -> &OnnxNet {
        &self.net
    }

    /// The network, to set its worker's timeout.
    pub fn net_mut(&mut self) -> &mut OnnxNet {
        &mut self.net
    }

    /// Detects people in a `width x height` depth image (mm).
    pub fn detect(
        &mut self,
        depth_mm: &[u16],
        width: usize,
        height: usize,
        out: &mut Detections,
    ) -> Result<(), OnnxError> {
        out.clear();
        if !detector_input(depth_mm, width, height, &mut self.input) {
            return Err(OnnxError::ImageSize { width, height });
        }
        self.net.run(&self.input[..], &mut self.raw[..])?;
        self.bad_cells += decode_detections(&self.raw, width, height, &self.decode, out) as u64;
        Ok(())
    }

    /// The raw output grid of the last call (for parity tests).
    pub fn raw_output(&self) -> &[f32] {
        &self.raw[..]
    }
}

/// Crops the orientation network takes in its one run per image: 20, above the 18 people the
/// latency target names and the most placed in one frame of `sang eval perception --frames 200`.
pub const ORIENT_BATCH: usize = 20;

const CROP: usize = ORIENT_W * ORIENT_H;

/// The Deep-orientation-style biternion network on depth crops, run on [`ORIENT_BATCH`] at a time.
#[derive(Debug)]
pub struct OrientationEstimator {
    net: OnnxNet,
    input: Box<[[f32; CROP]]>,
    raw: [f32; 2 * ORIENT_BATCH],
}

/// What the orientation network says about one box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientationEstimate {
    /// World body orientation, rad.
    pub theta: f32,
    /// The box depth the crop was taken relative to, m.
    pub box_depth_m: f32,
}

impl OrientationEstimator {
    /// Loads a network written by `sang train orientation`.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, OnnxError> {
        let net = OnnxNet::per_image(bytes, ORIENTATION_FORMAT, [1, 1, ORIENT_H, ORIENT_W], 2, ORIENT_BATCH)?;
        Ok(Self {
            net,
            input: vec![[0.0; CROP]; ORIENT_BATCH].into_boxed_slice(),
            raw: [0.0; 2 * ORIENT_BATCH],
        })
    }

    pub fn metadata(&self) -> &BTreeMap<String, String> {
        self.net.metadata()
    }

    /// The network (its worker).
    pub fn net(&self) -> &OnnxNet {
        &self.net
    }

    /// The network, to set its worker's timeout.
    pub fn net_mut(&mut self) -> &mut OnnxNet {
        &mut self.net
    }

    /// Orientation of the person in box `b`, seen along world `bearing`; `None` when the box holds
    /// no valid depth or the network's output is degenerate.
    pub fn estimate(
        &mut self,
        depth_mm: &[u16],
        width: usize,
        height: usize,
        b: &PixelBox,
        bearing: f32,
    ) -> Result<Option<OrientationEstimate>, OnnxError> {
        let mut out = [None];
        self.estimate_batch(depth_mm, width, height, &[(*b, bearing)], &mut out)?;
        Ok(out[0])
    }

    /// [`OrientationEstimator::estimate`] for the first [`ORIENT_BATCH`] `(box, bearing)` of `items`
    /// (best first) into the same index of `out` (at least as long), in one network run; the rest
    /// get `None`. Returns how many were estimated: `min(items.len(), ORIENT_BATCH)`.
    pub fn estimate_batch(
        &mut self,
        depth_mm: &[u16],
        width: usize,
        height: usize,
        items: &[(PixelBox, f32)],
        out: &mut [Option<OrientationEstimate>],
    ) -> Result<usize, OnnxError> {
        if out.len() < items.len() {
            return Err(OnnxError::OutputSize { got: out.len(), expected: items.len() });
        }
        let estimated = items.len().min(ORIENT_BATCH);
        out[estimated..items.len()].fill(None);
        if estimated == 0 {
            return Ok(0);
        }
        let (batch, outs) = (&items[..estimated], &mut out[..estimated]);
        let mut depths = [None; ORIENT_BATCH];
        for (slot, ((b, _), d)) in self.input.iter_mut().zip(batch.iter().zip(depths.iter_mut())) {
            *d = orientation_input(depth_mm, width, height, b, slot);
            if d.is_none() {
                slot.fill(0.0);
            }
        }
        // Unused slots: zeros, so every run does the same work on the same kind of input.
        for slot in &mut self.input[estimated..] {
            slot.fill(0.0);
        }
        self.net.run(self.input.as_flattened(), &mut self.raw)?;
        for (k, ((_, bearing), o)) in batch.iter().zip(outs.iter_mut()).enumerate() {
            *o = depths[k].and_then(|box_depth_m| {
                orientation_from_biternion(self.raw[2 * k], self.raw[2 * k + 1], *bearing)
                    .map(|theta| OrientationEstimate { theta, box_depth_m })
            });
        }
        Ok(estimated)
    }

    /// Raw biternion for a prepared crop (for parity tests), run in slot 0 of a zero batch.
    pub fn run_raw(&mut self, input: &[f32]) -> Result<[f32; 2], OnnxError> {
        if input.len() != CROP {
            return Err(OnnxError::OutputSize { got: input.len(), expected: CROP });
        }
        self.input[0].copy_from_slice(input);
        for slot in &mut self.input[1..] {
            slot.fill(0.0);
        }
        self.net.run(self.input.as_flattened(), &mut self.raw)?;
        Ok([self.raw[0], self.raw[1]])
    }
}
