//! Navigation policy inference (SANG and the Do et al. baseline): the actor-critic network of thesis
//! Fig. 6.4 as plain loops over buffers sized once at construction, so [`PolicyNet::act`] allocates
//! nothing per cycle. Weights come from safetensors files written by `sang train policy`
//! (`sang-tools`, candle), whose forward pass this one matches to 1e-5 (tested there).
//!
//! # Network
//!
//! ```text
//! rays [C x 240] --Conv1D [f1, k1, s1]--ReLU--Conv1D [f2, k2, s2]--ReLU--flatten--+
//! scalars [5] (robot x, y; goal distance, cos, sin) ------------------------------+--FC fc--ReLU
//!   --LSTM 32--FC fc--ReLU--+--policy logits [14]
//!                           +--value [1]
//! ```
//!
//! `C` = 3 ray channels for Do et al. (obstacles, people, group centres) and 4 for SANG (plus the
//! group label). Fig. 6.4's caption says the Conv1D layers are "characterised by the indicated
//! [filters, kernel size, stride]" but the numbers are only in the figure's image, which the text of
//! the thesis does not carry; this module uses [32, 5, 2] then [32, 3, 2] (Do et al.'s
//! lineage of 1-D ray encoders, e.g. Long et al. 2018, use 32 filters, kernels 5 and 3). The caption's
//! LSTM of 32 and FC layers of 512 are [`PolicyArch::thesis`]; [`PolicyArch::small`] (FC 128) is
//! the default for training on a CPU. Where the LSTM sits is not given either: here one FC layer
//! before it (over the conv features and the scalars) and one after it (before the two heads).
//!
//! Padding is zero ("valid" convolution), so conv lengths are `(240 - k1) / s1 + 1` and
//! `(L1 - k2) / s2 + 1`. The flattened conv features are channel-major (`f * L2 + l`), as candle's
//! and PyTorch's `flatten` give. The LSTM follows PyTorch's gate order `i, f, g, o` with both bias
//! vectors: `c' = sigmoid(f) c + sigmoid(i) tanh(g)`, `h' = sigmoid(o) tanh(c')`.
//!
//! # Observation
//!
//! The 965 floats of [`crate::observation`], which the simulator and the onboard observation stage
//! both build: four 240-ray channels (obstacles, people, group centres, group label), robot x and
//! y, goal distance, cos and sin of its bearing. The network reads the first `C` channels and the
//! five scalars.
//!
//! The five scalars are multiplied by the file's `scalar_gain` (metadata, default 1; the shipped
//! policies use 10) before the first FC layer. They are 5 of that layer's ~470-1860 inputs and
//! carry the goal: at gain 1 A2C took ~1000 updates before success rose above a random policy's,
//! at gain 10 about 150 (sparse synthetic crowds, tiny network), because Adam's per-weight steps
//! move a 10x input 10x as far. It is a fixed feature scaling, part of the network.
//!
//! # State
//!
//! The LSTM's `(h, c)` lives in a [`LstmState`] the caller owns: carried from cycle to cycle, reset
//! ([`LstmState::reset`]) at the start of every episode.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safetensors::{Dtype, SafeTensors};

use crate::observation::{N_RAYS, N_SCALARS, OBS_LEN, OBS_SCALARS};
use crate::robot::N_ACTIONS;

/// LSTM hidden units (Fig. 6.4).
pub const LSTM_HIDDEN: usize = 32;
/// Metadata key of the gain on the five scalar inputs (see the module documentation); absent
/// means 1.
pub const SCALAR_GAIN_KEY: &str = "scalar_gain";
/// `format` metadata value of a policy file.
pub const FORMAT: &str = "sang-policy-v1";

/// Bad weights or input.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("reading {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("not a safetensors file: {0}")]
    Format(String),
    #[error("metadata key {0:?} is missing")]
    MissingMetadata(&'static str),
    #[error("metadata {key} = {value:?}: {reason}")]
    BadMetadata { key: &'static str, value: String, reason: String },
    #[error("tensor {0:?} is missing")]
    MissingTensor(String),
    #[error("tensor {name:?} has dtype {got}, expected F32")]
    WrongDtype { name: String, got: String },
    #[error("tensor {name:?} has shape {got:?}, expected {expected:?}")]
    WrongShape { name: String, got: Vec<usize>, expected: Vec<usize> },
    #[error("tensor {name:?} has a non-finite weight")]
    NonFiniteWeight { name: String },
    #[error("invalid architecture: {0}")]
    Arch(String),
    #[error("observation has {got} floats, expected {expected}")]
    ObservationLength { got: usize, expected: usize },
    #[error("metadata {key} = {value:?} is not a positive finite number")]
    BadGain { key: &'static str, value: String },
    #[error("observation float {index} is not finite")]
    NonFiniteObservation { index: usize },
}

/// One Conv1D layer: `[filters, kernel size, stride]` as in Fig. 6.4.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvSpec {
    pub filters: usize,
    pub kernel: usize,
    pub stride: usize,
}

impl ConvSpec {
    pub const fn new(filters: usize, kernel: usize, stride: usize) -> Self {
        Self { filters, kernel, stride }
    }

    /// Output length over `len` inputs (no padding); 0 when the kernel does not fit.
    pub fn out_len(&self, len: usize) -> usize {
        if self.stride == 0 || self.kernel == 0 || self.kernel > len {
            0
        } else {
            (len - self.kernel) / self.stride + 1
        }
    }
}

/// The network's sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PolicyArch {
    /// Ray channels read: 3 (Do et al.) or 4 (SANG).
    pub channels: usize,
    pub conv1: ConvSpec,
    pub conv2: ConvSpec,
    /// Width of both fully connected layers.
    pub fc: usize,
}

impl PolicyArch {
    /// Fig. 6.4's sizes: conv [32, 5, 2], [32, 3, 2], LSTM 32, FC 512.
    pub const fn thesis(channels: usize) -> Self {
        Self { channels, conv1: ConvSpec::new(32, 5, 2), conv2: ConvSpec::new(32, 3, 2), fc: 512 }
    }

    /// The CPU training default: the thesis's convolutions and LSTM, FC 128.
    pub const fn small(channels: usize) -> Self {
        Self { channels, conv1: ConvSpec::new(32, 5, 2), conv2: ConvSpec::new(32, 3, 2), fc: 128 }
    }

    /// A tiny network for tests: conv [8, 5, 2], [8, 3, 2], FC 32.
    pub const fn tiny(channels: usize) -> Self {
        Self { channels, conv1: ConvSpec::new(8, 5, 2), conv2: ConvSpec::new(8, 3, 2), fc: 32 }
    }

    pub fn conv1_len(&self) -> usize {
        self.conv1.out_len(N_RAYS)
    }

    pub fn conv2_len(&self) -> usize {
        self.conv2.out_len(self.conv1_len())
    }

    /// Inputs of the first FC layer: flattened conv features plus the scalars.
    pub fn fc1_in(&self) -> usize {
        self.conv2.filters * self.conv2_len() + N_SCALARS
    }

    pub fn validate(&self) -> Result<(), PolicyError> {
        let bad = |m: String| Err(PolicyError::Arch(m));
        if !(self.channels == 3 || self.channels == 4) {
            return bad(format!("channels must be 3 or 4, got {}", self.channels));
        }
        for (n, c) in [("conv1", self.conv1), ("conv2", self.conv2)] {
            if c.filters == 0 || c.filters > 4096 || c.kernel == 0 || c.stride == 0 {
                return bad(format!("{n} {c:?} needs filters in 1..=4096, kernel and stride >= 1"));
            }
        }
        if self.conv2_len() == 0 {
            return bad(format!("the convolutions {:?} {:?} do not fit 240 rays", self.conv1, self.conv2));
        }
        if self.fc == 0 || self.fc > 8192 {
            return bad(format!("fc must be in 1..=8192, got {}", self.fc));
        }
        Ok(())
    }

    /// Tensor names and shapes, in file and training order (PyTorch layouts: conv `[out, in, k]`,
    /// linear `[out, in]`, LSTM `weight_ih [4H, in]`, `weight_hh [4H, H]`).
    pub fn tensor_shapes(&self) -> Vec<(&'static str, Vec<usize>)> {
        let (c1, c2, fc, h) = (self.conv1, self.conv2, self.fc, LSTM_HIDDEN);
        vec![
            ("conv1.weight", vec![c1.filters, self.channels, c1.kernel]),
            ("conv1.bias", vec![c1.filters]),
            ("conv2.weight", vec![c2.filters, c1.filters, c2.kernel]),
            ("conv2.bias", vec![c2.filters]),
            ("fc1.weight", vec![fc, self.fc1_in()]),
            ("fc1.bias", vec![fc]),
            ("lstm.weight_ih", vec![4 * h, fc]),
            ("lstm.weight_hh", vec![4 * h, h]),
            ("lstm.bias_ih", vec![4 * h]),
            ("lstm.bias_hh", vec![4 * h]),
            ("fc2.weight", vec![fc, h]),
            ("fc2.bias", vec![fc]),
            ("policy.weight", vec![N_ACTIONS, fc]),
            ("policy.bias", vec![N_ACTIONS]),
            ("value.weight", vec![1, fc]),
            ("value.bias", vec![1]),
        ]
    }

    /// Number of weights.
    pub fn parameter_count(&self) -> usize {
        self.tensor_shapes().iter().map(|(_, s)| s.iter().product::<usize>()).sum()
    }

    /// The architecture metadata keys of a policy file.
    pub fn metadata(&self) -> BTreeMap<String, String> {
        let conv = |c: ConvSpec| format!("{},{},{}", c.filters, c.kernel, c.stride);
        [
            ("format", FORMAT.to_owned()),
            ("architecture", self.describe()),
            ("channels", self.channels.to_string()),
            ("conv1", conv(self.conv1)),
            ("conv2", conv(self.conv2)),
            ("fc", self.fc.to_string()),
            ("lstm_hidden", LSTM_HIDDEN.to_string()),
            ("n_actions", N_ACTIONS.to_string()),
            ("obs_len", OBS_LEN.to_string()),
            (
                "observation_layout",
                "obstacle[240] people[240] group_centre[240] group_label[240] (distances / 10 m; label \
                 (g+1)/64), robot_xy[2] (/ hall size), goal distance / 10 m, cos, sin; network reads the \
                 first `channels` ray channels and the 5 scalars"
                    .to_owned(),
            ),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect()
    }

    /// One-line description.
    pub fn describe(&self) -> String {
        format!(
            "rays[{}x240] conv1d[{},{},{}] relu conv1d[{},{},{}] relu flatten ++ scalars[5] fc{} relu lstm{} \
             fc{} relu -> policy[14], value[1]",
            self.channels,
            self.conv1.filters,
            self.conv1.kernel,
            self.conv1.stride,
            self.conv2.filters,
            self.conv2.kernel,
            self.conv2.stride,
            self.fc,
            LSTM_HIDDEN,
            self.fc
        )
    }

    fn from_metadata(meta: &BTreeMap<String, String>) -> Result<Self, PolicyError> {
        let get = |key: &'static str| meta.get(key).ok_or(PolicyError::MissingMetadata(key));
        let bad = |key: &'static str, value: &str, reason: &str| PolicyError::BadMetadata {
            key,
            value: value.to_owned(),
            reason: reason.to_owned(),
        };
        let format = get("format")?;
        if format != FORMAT {
            return Err(bad("format", format, &format!("expected {FORMAT}")));
        }
        let num = |key: &'static str| -> Result<usize, PolicyError> {
            let v = get(key)?;
            v.trim().parse::<usize>().map_err(|_| bad(key, v, "expected a non-negative integer"))
        };
        for (key, want) in [("lstm_hidden", LSTM_HIDDEN), ("n_actions", N_ACTIONS), ("obs_len", OBS_LEN)] {
            if num(key)? != want {
                return Err(bad(key, get(key)?, &format!("this build's inference is compiled for {want}")));
            }
        }
        let conv = |key: &'static str| -> Result<ConvSpec, PolicyError> {
            let v = get(key)?;
            let parts: Vec<Option<usize>> = v.split(',').map(|p| p.trim().parse().ok()).collect();
            match parts.as_slice() {
                [Some(f), Some(k), Some(s)] => Ok(ConvSpec::new(*f, *k, *s)),
                _ => Err(bad(key, v, "expected filters,kernel,stride")),
            }
        };
        let arch =
            Self { channels: num("channels")?, conv1: conv("conv1")?, conv2: conv("conv2")?, fc: num("fc")? };
        arch.validate()?;
        Ok(arch)
    }
}

/// The LSTM's hidden and cell state; zero at the start of an episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LstmState {
    pub h: [f32; LSTM_HIDDEN],
    pub c: [f32; LSTM_HIDDEN],
}

impl Default for LstmState {
    fn default() -> Self {
        Self { h: [0.0; LSTM_HIDDEN], c: [0.0; LSTM_HIDDEN] }
    }
}

impl LstmState {
    /// Zeroes the state (start of an episode).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

/// What one forward pass gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyOutput {
    /// Greedy action: the index of the largest logit (the first on ties).
    pub action: usize,
    pub logits: [f32; N_ACTIONS],
    pub value: f32,
}

/// The network with its weights and every buffer a forward pass needs, allocated at construction.
#[derive(Debug, Clone)]
pub struct PolicyNet {
    arch: PolicyArch,
    /// Weights in [`PolicyArch::tensor_shapes`] order.
    weights: Vec<Vec<f32>>,
    metadata: BTreeMap<String, String>,
    /// Multiplies the scalars before the first FC layer ([`SCALAR_GAIN_KEY`]).
    scalar_gain: f32,
    rays: Vec<f32>,
    a1: Vec<f32>,
    /// Flattened conv2 output followed by the scalars: the first FC layer's input.
    x1: Vec<f32>,
    h1: Vec<f32>,
    gates: Vec<f32>,
    h2: Vec<f32>,
}

#[inline]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `out = relu?(W x + b)` with `W` row-major `[out.len(), x.len()]`.
fn linear(w: &[f32], b: &[f32], x: &[f32], out: &mut [f32], relu: bool) {
    let n = x.len();
    for (o, (row, bias)) in out.iter_mut().zip(w.chunks_exact(n).zip(b)) {
        let v = dot(row, x) + bias;
        *o = if relu { v.max(0.0) } else { v };
    }
}

/// Valid 1-D convolution with ReLU: `x [cin, len]`, `w [cout, cin, k]`, `out [cout, out_len]`.
fn conv1d_relu(x: &[f32], len: usize, w: &[f32], b: &[f32], spec: ConvSpec, out: &mut [f32]) {
    let cin = x.len() / len;
    let olen = spec.out_len(len);
    let k = spec.kernel;
    for (f, (bias, wf)) in b.iter().zip(w.chunks_exact(cin * k)).enumerate() {
        let orow = &mut out[f * olen..(f + 1) * olen];
        for (l, o) in orow.iter_mut().enumerate() {
            let start = l * spec.stride;
            let mut acc = *bias;
            for c in 0..cin {
                acc += dot(&wf[c * k..(c + 1) * k], &x[c * len + start..c * len + start + k]);
            }
            *o = acc.max(0.0);
        }
    }
}

impl PolicyNet {
    /// A network from its weights, one vector per [`PolicyArch::tensor_shapes`] entry (start-up only:
    /// it allocates).
    pub fn new(
        arch: PolicyArch,
        weights: Vec<Vec<f32>>,
        metadata: BTreeMap<String, String>,
    ) -> Result<Self, PolicyError> {
        arch.validate()?;
        let shapes = arch.tensor_shapes();
        if weights.len() != shapes.len() {
            return Err(PolicyError::Arch(format!(
                "{} weight tensors, expected {}",
                weights.len(),
                shapes.len()
            )));
        }
        for ((name, shape), w) in shapes.iter().zip(&weights) {
            let want: usize = shape.iter().product();
            if w.len() != want {
                return Err(PolicyError::WrongShape {
                    name: (*name).to_owned(),
                    got: vec![w.len()],
                    expected: shape.clone(),
                });
            }
            if w.iter().any(|x| !x.is_finite()) {
                return Err(PolicyError::NonFiniteWeight { name: (*name).to_owned() });
            }
        }
        let scalar_gain = match metadata.get(SCALAR_GAIN_KEY) {
            None => 1.0,
            Some(v) => match v.parse::<f32>() {
                Ok(g) if g.is_finite() && g > 0.0 => g,
                _ => return Err(PolicyError::BadGain { key: SCALAR_GAIN_KEY, value: v.clone() }),
            },
        };
        Ok(Self {
            arch,
            weights,
            metadata,
            scalar_gain,
            rays: vec![0.0; arch.channels * N_RAYS],
            a1: vec![0.0; arch.conv1.filters * arch.conv1_len()],
            x1: vec![0.0; arch.fc1_in()],
            h1: vec![0.0; arch.fc],
            gates: vec![0.0; 4 * LSTM_HIDDEN],
            h2: vec![0.0; arch.fc],
        })
    }

    pub fn arch(&self) -> &PolicyArch {
        &self.arch
    }

    /// Weights in [`PolicyArch::tensor_shapes`] order.
    pub fn weights(&self) -> &[Vec<f32>] {
        &self.weights
    }

    /// The gain on the scalar inputs (1 unless the metadata sets [`SCALAR_GAIN_KEY`]).
    pub fn scalar_gain(&self) -> f32 {
        self.scalar_gain
    }

    /// The file's metadata besides the architecture keys (training provenance).
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// One forward pass: reads `obs` (the simulator's [`OBS_LEN`] floats), advances `state` by one
    /// step and returns the greedy action, the logits and the value. Allocates nothing.
    pub fn act(&mut self, obs: &[f32], state: &mut LstmState) -> Result<PolicyOutput, PolicyError> {
        if obs.len() != OBS_LEN {
            return Err(PolicyError::ObservationLength { got: obs.len(), expected: OBS_LEN });
        }
        if let Some(index) = obs.iter().position(|x| !x.is_finite()) {
            return Err(PolicyError::NonFiniteObservation { index });
        }
        let a = self.arch;
        let w = &self.weights;
        self.rays.copy_from_slice(&obs[..a.channels * N_RAYS]);
        conv1d_relu(&self.rays, N_RAYS, &w[0], &w[1], a.conv1, &mut self.a1);
        let flat = a.conv2.filters * a.conv2_len();
        conv1d_relu(&self.a1, a.conv1_len(), &w[2], &w[3], a.conv2, &mut self.x1[..flat]);
        for (x, o) in self.x1[flat..].iter_mut().zip(&obs[OBS_SCALARS..]) {
            *x = o * self.scalar_gain;
        }
        linear(&w[4], &w[5], &self.x1, &mut self.h1, true);

        // LSTM, PyTorch gate order i, f, g, o.
        let h = LSTM_HIDDEN;
        for (j, g) in self.gates.iter_mut().enumerate() {
            *g = dot(&w[6][j * a.fc..(j + 1) * a.fc], &self.h1)
                + dot(&w[7][j * h..(j + 1) * h], &state.h)
                + w[8][j]
                + w[9][j];
        }
        for j in 0..h {
            let i = sigmoid(self.gates[j]);
            let f = sigmoid(self.gates[h + j]);
            let g = self.gates[2 * h + j].tanh();
            let o = sigmoid(self.gates[3 * h + j]);
            let c = f * state.c[j] + i * g;
            state.c[j] = c;
            state.h[j] = o * c.tanh();
        }

        linear(&w[10], &w[11], &state.h, &mut self.h2, true);
        let mut logits = [0.0f32; N_ACTIONS];
        linear(&w[12], &w[13], &self.h2, &mut logits, false);
        let mut value = [0.0f32; 1];
        linear(&w[14], &w[15], &self.h2, &mut value, false);
        let mut action = 0;
        for (i, &l) in logits.iter().enumerate() {
            if l > logits[action] {
                action = i;
            }
        }
        Ok(PolicyOutput { action, logits, value: value[0] })
    }

    /// Reads a network from the bytes of a safetensors file.
    pub fn from_safetensors_bytes(bytes: &[u8]) -> Result<Self, PolicyError> {
        let (_, header) =
            SafeTensors::read_metadata(bytes).map_err(|e| PolicyError::Format(e.to_string()))?;
        let meta: BTreeMap<String, String> =
            header.metadata().clone().unwrap_or_default().into_iter().collect();
        let tensors = SafeTensors::deserialize(bytes).map_err(|e| PolicyError::Format(e.to_string()))?;
        let arch = PolicyArch::from_metadata(&meta)?;
        let mut weights = Vec::new();
        for (name, shape) in arch.tensor_shapes() {
            let view = tensors.tensor(name).map_err(|_| PolicyError::MissingTensor(name.to_owned()))?;
            if view.dtype() != Dtype::F32 {
                return Err(PolicyError::WrongDtype {
                    name: name.to_owned(),
                    got: format!("{:?}", view.dtype()),
                });
            }
            if view.shape() != shape.as_slice() {
                return Err(PolicyError::WrongShape {
                    name: name.to_owned(),
                    got: view.shape().to_vec(),
                    expected: shape,
                });
            }
            let values: Vec<f32> =
                view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            weights.push(values);
        }
        let arch_keys = arch.metadata();
        let kept = meta.into_iter().filter(|(k, _)| !arch_keys.contains_key(k)).collect();
        Self::new(arch, weights, kept)
    }

    /// Reads a network from a safetensors file (start-up only: it allocates).
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, PolicyError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path)
            .map_err(|source| PolicyError::Io { path: path.display().to_string(), source })?;
        Self::from_safetensors_bytes(&bytes)
    }

    /// The network as safetensors bytes: the architecture keys plus the kept metadata.
    pub fn to_safetensors_bytes(&self) -> Result<Vec<u8>, PolicyError> {
        let data: Vec<(&'static str, Vec<u8>, Vec<usize>)> = self
            .arch
            .tensor_shapes()
            .into_iter()
            .zip(&self.weights)
            .map(|((name, shape), w)| (name, w.iter().flat_map(|x| x.to_le_bytes()).collect(), shape))
            .collect();
        let mut views = Vec::with_capacity(data.len());
        for (name, bytes, shape) in &data {
            let view = safetensors::tensor::TensorView::new(Dtype::F32, shape.clone(), bytes)
                .map_err(|e| PolicyError::Format(e.to_string()))?;
            views.push(((*name).to_owned(), view));
        }
        let mut meta: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        meta.extend(self.arch.metadata());
        safetensors::serialize(views, Some(meta)).map_err(|e| PolicyError::Format(e.to_string()))
    }

    /// Writes the safetensors file.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<(), PolicyError> {
        let path = path.as_ref();
        let bytes = self.to_safetensors_bytes()?;
        std::fs::write(path, bytes)
            .map_err(|source| PolicyError::Io { path: path.display().to_string(), source })
    }
}

/// splitmix64's finaliser: a seed mixed into an independent one (training derives its generators
/// from one seed with it too).
pub fn seed_mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Seeded initial weights in [`PolicyArch::tensor_shapes`] order: what `sang train policy` starts
/// from, and what tests and the fault suite use as a policy that needs no training. He uniform for
/// the ReLU layers, unit gain into the LSTM gates, PyTorch's +-1/sqrt(fan_in) elsewhere, the
/// policy head scaled by 0.01.
pub fn init_weights(arch: &PolicyArch, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed_mix(seed ^ 0x504F_4C49_4359));
    let c1 = arch.conv1;
    let c2 = arch.conv2;
    let fan_in = |name: &str| -> usize {
        match name {
            "conv1.weight" | "conv1.bias" => arch.channels * c1.kernel,
            "conv2.weight" | "conv2.bias" => c1.filters * c2.kernel,
            "fc1.weight" | "fc1.bias" => arch.fc1_in(),
            n if n.starts_with("lstm") => LSTM_HIDDEN,
            "fc2.weight" | "fc2.bias" => LSTM_HIDDEN,
            _ => arch.fc,
        }
    };
    arch.tensor_shapes()
        .iter()
        .map(|(name, shape)| {
            let fan = fan_in(name) as f32;
            let bound = match *name {
                // He uniform for the ReLU layers and unit gain into the LSTM gates: with PyTorch's
                // +-1/sqrt(fan_in) everywhere the state-dependent part of the signal shrinks ~5x per
                // layer, and at initialisation the logits and the value varied across states by ~1e-5.
                "conv1.weight" | "conv2.weight" | "fc1.weight" | "fc2.weight" => (6.0 / fan).sqrt(),
                "lstm.weight_ih" => (3.0 / arch.fc as f32).sqrt(),
                _ => 1.0 / fan.sqrt(),
            };
            let scale = if *name == "policy.weight" { 0.01 } else { 1.0 };
            (0..shape.iter().product::<usize>())
                .map(|_| scale * bound * (2.0 * rng.random::<f32>() - 1.0))
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn net(arch: PolicyArch) -> PolicyNet {
        let mut s = 1u32;
        let weights = arch
            .tensor_shapes()
            .iter()
            .map(|(_, sh)| {
                (0..sh.iter().product::<usize>())
                    .map(|_| {
                        s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                        (s >> 8) as f32 / (1u32 << 24) as f32 * 0.2 - 0.1
                    })
                    .collect()
            })
            .collect();
        PolicyNet::new(arch, weights, BTreeMap::new()).unwrap()
    }

    #[test]
    fn sizes_follow_the_figure() {
        let a = PolicyArch::thesis(4);
        assert_eq!((a.conv1_len(), a.conv2_len(), a.fc1_in()), (118, 58, 32 * 58 + 5));
        assert_eq!(OBS_LEN, 965);
    }

    #[test]
    fn round_trip_and_bad_files() {
        let mut n = net(PolicyArch::tiny(3));
        let bytes = n.to_safetensors_bytes().unwrap();
        let mut m = PolicyNet::from_safetensors_bytes(&bytes).unwrap();
        let obs = [0.5f32; OBS_LEN];
        let (mut s1, mut s2) = (LstmState::default(), LstmState::default());
        assert_eq!(n.act(&obs, &mut s1).unwrap(), m.act(&obs, &mut s2).unwrap());
        assert!(matches!(PolicyNet::from_safetensors_bytes(b"junk"), Err(PolicyError::Format(_))));
        assert!(matches!(n.act(&obs[..10], &mut s1), Err(PolicyError::ObservationLength { .. })));
        let mut bad = obs;
        bad[7] = f32::NAN;
        assert!(matches!(n.act(&bad, &mut s1), Err(PolicyError::NonFiniteObservation { index: 7 })));
    }
}
