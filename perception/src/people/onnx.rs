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
//! Measured with the counting allocator (tract 0.23.10, the shipped networks, after the first runs;
//! `run_plan_with_eval` with an `eval` that counts per node):
//!
//! | call | detector `[1,1,120,160]` | orientation `[20,1,64,32]` |
//! | --- | --- | --- |
//! | `Tensor::from_shape` (the input) | 1 | 1 |
//! | `tvec!` of the input | 1 | 1 |
//! | `SimpleState::run`: the plan's own bookkeeping (inputs of each node, outputs) | 48 | 25 |
//! | `SimpleState::run`: the operators' `eval` | 94-100 | 335-347 |
//! | of which `Im2col` / `LazyIm2col` | 18 | 309 (103 per node: one per image) |
//! | of which `DirectSpatialConv`, `OptMatMul`, `Pad`, `OptMaxPool`, `OptMaxByScalar`, `IntoShape` | 76-82 | 26-38 |
//! | reading the output (`try_as_plain_ram`, `as_slice`) | 0 | 0 |
//!
//! So [`OnnxNet`] runs its [`InThreadNet`] on a dedicated worker thread ([`super::worker`]): the
//! cycle thread hands it the input in a buffer allocated once and takes the output from another,
//! and allocates nothing itself. The worker's allocations are bounded by the table (at most
//! [`DETECTOR_RUN_ALLOCATIONS_MAX`] and [`ORIENTATION_RUN_ALLOCATIONS_MAX`] per run, asserted by
//! `perception/tests/people_alloc.rs`), all of fixed sizes, so they do not make the latency depend
//! on the scene. Its output is bit-identical to an in-thread run of the same plan.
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
/// note: 144-150 measured, with margin for tract's first runs).
pub const DETECTOR_RUN_ALLOCATIONS_MAX: u64 = 300;
/// The most heap allocations one orientation run makes on the worker thread (362-374 measured).
pub const ORIENTATION_RUN_ALLOCATIONS_MAX: u64 = 500;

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

/// Warm-up runs on the worker at load: tract's first runs allocate more than later ones (246, 148,
/// then 142-150 for the detector), so the loop starts in the steady state.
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
        let name = match format {
            DETECTOR_FORMAT => "sang-detector",
            ORIENTATION_FORMAT => "sang-orientation",
            _ => "sang-onnx",
        };
        let mut net = Self { worker: InferenceWorker::spawn(name, net, input_len, output_len)?, metadata };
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
        let net = OnnxNet::from_bytes(
            bytes,
            ORIENTATION_FORMAT,
            [ORIENT_BATCH, 1, ORIENT_H, ORIENT_W],
            2 * ORIENT_BATCH,
        )?;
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
