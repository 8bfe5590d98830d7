//! Training the SANG / Do et al. navigation policy with A2C in candle (thesis section 6.3, Table 6.1).
//! The network and its onboard twin are documented in `sang_planner::policy`.
//!
//! # A2C as implemented
//!
//! - `E` environments ([`PolicyTrainOptions::envs`], default 16) of the simulator's [`VecEnv`] step
//!   together. Every update collects `t_update` = 20 steps of each (Table 6.1), then takes one
//!   gradient step on the loss `-mean(log pi(a|s) A) + 0.5 mean((R - V)^2) - 0.01 mean(H(pi))`.
//!   `A` is GAE-lambda ([`gae`], gamma 0.99, lambda [`PolicyTrainOptions::gae_lambda`]; lambda 1 is
//!   the plain n-step `R - V` of A2C) over the rollout, bootstrapped from `V` of the state after it
//!   and cut at episode ends, standardised per rollout ([`PolicyTrainOptions::normalize_advantages`]);
//!   `R = A + V` (before standardising) is the value target. Both are constants in the loss.
//!   Timeouts are treated as terminal, like episode ends in the thesis's setup.
//!
//! # Why it did not learn before, and what changed (not in the thesis, which leaves them open)
//!
//! With raw n-step advantages a success (arrival 100, x 0.1 = 10) is three orders of magnitude
//! above the per-step terms, so the value loss dominates the shared trunk's gradient and the
//! global clip, and the policy term is noise; on sparse crowds (2-4 people, PS, tiny network,
//! 2000 updates) success ended at 18 % against 6 % for random actions. Standardised advantages
//! gave 41 %, GAE (lambda 0.95) on top 82 %. The goal, five of the first FC layer's inputs among
//! hundreds of ray features, was then found only after ~1000 updates; multiplying the scalar
//! inputs by [`PolicyTrainOptions::scalar_gain`] = 10 (stored in the weights, applied by the
//! onboard network too) brings that to ~150 updates.
//! - Truncated BPTT: the update recomputes the whole network over the 20-step rollout, starting
//!   from the LSTM state each environment had when the rollout began (detached) and zeroing it
//!   after every step that ended an episode; gradients flow through the 20 steps only.
//! - Rollouts act with the onboard network (`sang_planner::policy::PolicyNet`, rebuilt from the
//!   candle weights after each update) and sample from its softmax; the update's candle forward pass
//!   equals it to 1e-5 (tests/policy_parity.rs), so the data are on-policy.
//! - Optimiser: Adam (candle's AdamW with weight decay 0), lr 0.001 (Table 6.1's alpha), betas 0.9 /
//!   0.999. The original A2C used RMSProp; the thesis does not name its optimiser. The gradient is
//!   clipped to a global L2 norm of 0.5 (computed over the `GradStore` here; candle has no
//!   built-in clipping). Rewards enter the loss multiplied by
//!   [`PolicyTrainOptions::reward_scale`] (0.1): with SANG's arrival reward of 100 the value
//!   errors would otherwise dominate the clipped gradient (not in the thesis).
//! - Initialisation (ChaCha8, seeded): He uniform (+-sqrt(6 / fan_in)) for the conv and FC weights,
//!   +-sqrt(3 / fc) for the LSTM's input weights, PyTorch's defaults (+-1/sqrt(fan_in); the LSTM's
//!   +-1/sqrt(32)) for the biases, the recurrent weights and the heads; the policy head's weights
//!   are scaled by 0.01 so the first policy is close to uniform.
//! - Rewards: `sang_planner::reward` (`sang`: Eq. 6.2 and arrival 100; `do2019`: circle, arrival 10;
//!   `continuous`), computed from the simulator's step info, people and grouping. `do2019` trains the
//!   Do et al. robot (its action table and limits, 3 ray channels); `sang` and `continuous` train
//!   the SANG robot (4 channels).
//! - Everything is seeded: the initialisation, the action sampling and every episode
//!   (`VecEnv::episode_seed`).
//!
//! # Checkpoints and resume
//!
//! Every [`PolicyTrainOptions::checkpoint_every`] updates the current weights are written to the
//! checkpoint file (a normal policy file whose metadata also carries `updates` and `env_steps`)
//! and the learning curve so far to `<checkpoint>.csv`. Resuming loads both and continues from
//! there; Adam's moments are not saved and restart from zero, and the environments and the
//! action sampler are re-seeded from `(seed, updates done)`, so a resumed run is deterministic
//! for a given checkpoint but not bit-identical to an uninterrupted one.
//!
//! # Learning curve
//!
//! After every update: the success rate and the mean return over the last
//! [`PolicyTrainOptions::window`] finished episodes (all environments). Written as CSV and as a
//! PNG of the success rate with `plot.rs`.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{ensure, Context};
use candle_core::{DType, Device, Tensor, Var, D};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sang_drivers::sim::{CrowdRecording, CrowdSource, Env, EnvConfig, StepOutcome, VecEnv, WorldConfig};
use sang_drivers::synthetic::CrowdConfig;
use sang_planner::observation::OBS_LEN;
use sang_planner::observation::{N_RAYS, N_SCALARS, OBS_SCALARS};
use sang_planner::policy::{ConvSpec, LstmState, PolicyArch, PolicyNet, LSTM_HIDDEN, SCALAR_GAIN_KEY};
use sang_planner::reward::{reward, RewardInput, RewardParams};
use sang_planner::robot::{PolicyKind, N_ACTIONS};

use crate::governed::Governed;
use sang_planner::policy::{init_weights, seed_mix as mix};
use sang_planner::shield::ClearanceShield;
use sang_stack::robot::actions_of;

/// Which reward (and so which robot) is trained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum RewardChoice {
    Sang,
    Do2019,
    Continuous,
}

impl RewardChoice {
    pub fn name(self) -> &'static str {
        match self {
            RewardChoice::Sang => "sang",
            RewardChoice::Do2019 => "do2019",
            RewardChoice::Continuous => "continuous",
        }
    }

    pub fn params(self) -> RewardParams {
        match self {
            RewardChoice::Sang => RewardParams::sang(),
            RewardChoice::Do2019 => RewardParams::do2019(),
            RewardChoice::Continuous => RewardParams::continuous(),
        }
    }

    /// The robot this reward trains.
    pub fn policy(self) -> PolicyKind {
        match self {
            RewardChoice::Do2019 => PolicyKind::Do2019,
            _ => PolicyKind::Sang,
        }
    }
}

/// The thesis's two settings: the simulator's world configurations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Setting {
    Ps,
    Cpp,
}

impl Setting {
    pub fn name(self) -> &'static str {
        match self {
            Setting::Ps => "ps",
            Setting::Cpp => "cpp",
        }
    }

    pub fn world(self) -> WorldConfig {
        match self {
            Setting::Ps => WorldConfig::ps(),
            Setting::Cpp => WorldConfig::cpp(),
        }
    }
}

/// Network sizes by name (`--arch`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum ArchChoice {
    Thesis,
    Small,
    Tiny,
}

impl ArchChoice {
    pub fn arch(self, channels: usize) -> PolicyArch {
        match self {
            ArchChoice::Thesis => PolicyArch::thesis(channels),
            ArchChoice::Small => PolicyArch::small(channels),
            ArchChoice::Tiny => PolicyArch::tiny(channels),
        }
    }
}

/// Ray channels a policy reads.
pub fn channels_of(kind: PolicyKind) -> usize {
    if kind.sees_group_labels() {
        4
    } else {
        3
    }
}

/// Everything `train_policy` can vary.
#[derive(Debug, Clone)]
pub struct PolicyTrainOptions {
    pub reward: RewardChoice,
    /// Values of Eq. 6.1's terms replacing the reward's Table 6.1 values (clearance shaping).
    pub reward_overrides: RewardOverrides,
    pub setting: Setting,
    /// `None`: synthetic crowds ([`PolicyTrainOptions::synthetic`]); else this recording.
    pub crowd: Option<CrowdRecording>,
    /// Name of the crowd for the metadata (`synthetic` by default).
    pub crowd_name: String,
    pub synthetic: CrowdConfig,
    /// Episode limit (Table 6.1 `t_max` = 500).
    pub t_max_steps: u32,
    /// Gradient updates to train for (each `envs x t_update` environment steps).
    pub updates: u64,
    pub seed: u64,
    pub envs: usize,
    /// Rollout length (Table 6.1 `t_update` = 20).
    pub t_update: usize,
    pub gamma: f64,
    /// GAE-lambda (1.0 = the plain n-step advantage of A2C; see the module documentation).
    pub gae_lambda: f64,
    /// Normalise the advantages of each rollout to zero mean, unit variance.
    pub normalize_advantages: bool,
    pub lr: f64,
    pub entropy_coef: f64,
    pub value_coef: f64,
    /// Global gradient-norm clip; `None` disables it.
    pub max_grad_norm: Option<f64>,
    /// Rewards are multiplied by this inside the loss (returns and values are in scaled units; the
    /// reported returns are not scaled). With SANG's arrival reward of 100 unscaled value errors
    /// dominate the clipped gradient.
    pub reward_scale: f64,
    /// Network sizes; `channels` is set from the reward's robot.
    pub arch: PolicyArch,
    /// Gain on the five scalar inputs (goal, position), stored in the weights' metadata.
    pub scalar_gain: f32,
    pub checkpoint: Option<PathBuf>,
    /// Updates between checkpoints.
    pub checkpoint_every: usize,
    /// Start from the checkpoint when it exists.
    pub resume: bool,
    /// Learning-curve PNG (success rate per update).
    pub curve_png: Option<PathBuf>,
    /// Episodes the curve's statistics run over.
    pub window: usize,
    /// The command that started the run, for the metadata (empty when called as a library).
    pub command_line: String,
    /// Every environment's robot drives through the onboard safety governor ([`Governed`]).
    pub governed: bool,
    /// Every environment's actions are masked by the clearance shield (sampling and the loss's
    /// distribution alike); the file's metadata then names it, and evaluation and `sang run`
    /// apply it.
    pub shield: Option<ClearanceShield>,
    /// Train on a recorded crowd's mirror images too ([`CrowdRecording::mirrored`]): four
    /// arrangements of its groups where a single recording's half gives the policy one, which it
    /// otherwise learns by heart (routes that work on the first half of SALSA-CPP and time out
    /// on the second).
    pub mirror_crowd: bool,
    /// Train half the environments in each of the two settings (CPP and PS halls around the same
    /// crowds) instead of only in `setting`, which the held-out evaluation after training keeps.
    pub both_settings: bool,
}

impl Default for PolicyTrainOptions {
    fn default() -> Self {
        Self {
            reward: RewardChoice::Sang,
            reward_overrides: RewardOverrides::default(),
            setting: Setting::Cpp,
            crowd: None,
            crowd_name: "synthetic".into(),
            synthetic: CrowdConfig::default(),
            t_max_steps: 500,
            updates: 2_000,
            seed: 0,
            envs: 16,
            t_update: 20,
            gamma: 0.99,
            gae_lambda: 1.0,
            normalize_advantages: false,
            lr: 1e-3,
            entropy_coef: 0.01,
            value_coef: 0.5,
            max_grad_norm: Some(0.5),
            reward_scale: 0.1,
            arch: PolicyArch::small(4),
            scalar_gain: 10.0,
            checkpoint: None,
            checkpoint_every: 50,
            resume: false,
            curve_png: None,
            window: 100,
            command_line: String::new(),
            governed: false,
            shield: None,
            mirror_crowd: false,
            both_settings: false,
        }
    }
}

/// Eq. 6.1 terms set to other values than Table 6.1's (`None`: the reward's own).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardOverrides {
    pub collision_human: Option<f32>,
    pub personal_space: Option<f32>,
    pub personal_space_m: Option<f32>,
    /// Eq. 6.1's `r_s` per step in a group's o-space (Table 6.1: -0.2).
    pub social: Option<f32>,
}

impl RewardOverrides {
    pub fn apply(&self, mut p: RewardParams) -> RewardParams {
        if let Some(v) = self.collision_human {
            p.collision_human = v;
        }
        if let Some(v) = self.personal_space {
            p.personal_space = v;
        }
        if let Some(v) = self.personal_space_m {
            p.personal_space_m = v;
        }
        if let Some(v) = self.social {
            p.social = v;
        }
        p
    }

    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

impl PolicyTrainOptions {
    /// The training reward: the choice's parameters with the overrides applied.
    pub fn reward_params(&self) -> RewardParams {
        self.reward_overrides.apply(self.reward.params())
    }

    /// The simulator configuration trained (and evaluated) on.
    pub fn env_config(&self) -> EnvConfig {
        self.env_config_in(self.setting)
    }

    fn env_config_in(&self, setting: Setting) -> EnvConfig {
        let mut c = EnvConfig::new(self.reward.policy(), setting.world());
        c.t_max_steps = self.t_max_steps;
        // Governed, the policy learns to follow the route the stack steers it along.
        c.route = self.governed.then(|| sang_stack::robot::governed_route(self.reward.policy()));
        c
    }

    /// Every kind of environment trained on, environment `i` on kind `i % len`: each setting
    /// trained (see [`PolicyTrainOptions::both_settings`]) with each crowd source.
    pub fn environments(&self) -> anyhow::Result<Vec<(EnvConfig, CrowdSource)>> {
        let settings: &[Setting] =
            if self.both_settings { &[Setting::Cpp, Setting::Ps] } else { &[self.setting] };
        let sources = self.crowd_sources()?;
        let mut kinds = Vec::with_capacity(settings.len() * sources.len());
        for &setting in settings {
            let config = self.env_config_in(setting);
            kinds.extend(sources.iter().map(|s| (config, s.clone())));
        }
        Ok(kinds)
    }

    /// The crowds the environments run on: the recording (and, with `mirror_crowd`, its three
    /// mirror images, a quarter of the environments each), else synthetic crowds.
    pub fn crowd_sources(&self) -> anyhow::Result<Vec<CrowdSource>> {
        let images: &[(bool, bool)] = if self.mirror_crowd {
            &[(false, false), (true, false), (false, true), (true, true)]
        } else {
            &[(false, false)]
        };
        match &self.crowd {
            Some(rec) => images
                .iter()
                .map(|&(fx, fy)| {
                    CrowdSource::recording(&rec.mirrored(fx, fy)).context("preparing the crowd recording")
                })
                .collect(),
            None => {
                anyhow::ensure!(
                    !self.mirror_crowd,
                    "mirroring applies to a recorded crowd, not to synthetic crowds"
                );
                Ok(vec![CrowdSource::Synthetic { config: self.synthetic.clone(), generator_seed: self.seed }])
            }
        }
    }

    fn arch(&self) -> PolicyArch {
        PolicyArch { channels: channels_of(self.reward.policy()), ..self.arch }
    }
}

/// One point of the learning curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    pub update: u64,
    pub env_steps: u64,
    /// Episodes finished so far.
    pub episodes: u64,
    /// Over the last `window` finished episodes (NaN before the first).
    pub success_rate: f64,
    pub mean_return: f64,
}

/// What `train_policy` returns.
#[derive(Debug, Clone)]
pub struct TrainedPolicy {
    /// The onboard network with the training metadata.
    pub net: PolicyNet,
    pub curve: Vec<CurvePoint>,
    pub env_steps: u64,
    pub updates: u64,
    /// Wall time of this run (not counting a resumed checkpoint's).
    pub seconds: f64,
    /// Environment steps per second of this run (rollouts and updates).
    pub steps_per_s: f64,
    /// Seconds spent in gradient updates (the rest is rollouts: simulation and onboard inference).
    pub update_seconds: f64,
    pub final_success_rate: f64,
}

impl TrainedPolicy {
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        self.net.write(path).with_context(|| format!("writing {}", path.display()))
    }
}

/// Weights as candle variables.
pub fn vars_of(arch: &PolicyArch, weights: &[Vec<f32>], dev: &Device) -> candle_core::Result<Vec<Var>> {
    arch.tensor_shapes()
        .iter()
        .zip(weights)
        .map(|((_, shape), w)| Var::from_tensor(&Tensor::from_vec(w.clone(), shape.as_slice(), dev)?))
        .collect()
}

/// Variables back to flat weights.
pub fn weights_of(vars: &[Var]) -> candle_core::Result<Vec<Vec<f32>>> {
    vars.iter().map(|v| v.as_tensor().flatten_all()?.to_vec1::<f32>()).collect()
}

fn linear(x: &Tensor, w: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    x.matmul(&w.t()?)?.broadcast_add(b)
}

/// Valid 1-D convolution with ReLU in length-major layout, as im2col + matmul (candle's own
/// `conv1d` backward is several times slower on a CPU): `x [B, L, Cin]`, `w [F, Cin, K]` ->
/// `[B, Lout, F]`.
fn conv_relu(x: &Tensor, w: &Tensor, b: &Tensor, spec: ConvSpec) -> candle_core::Result<Tensor> {
    let (bsz, len, cin) = x.dims3()?;
    let lout = spec.out_len(len);
    let idx: Vec<u32> =
        (0..lout).flat_map(|l| (0..spec.kernel).map(move |k| (l * spec.stride + k) as u32)).collect();
    let idx = Tensor::from_vec(idx, lout * spec.kernel, x.device())?;
    let patches = x.index_select(&idx, 1)?.reshape((bsz * lout, spec.kernel * cin))?;
    let wk = w.permute((0, 2, 1))?.contiguous()?.reshape((spec.filters, spec.kernel * cin))?;
    linear(&patches, &wk, b)?.relu()?.reshape((bsz, lout, spec.filters))
}

/// Conv and first FC layer over observations `[B, OBS_LEN]` -> `[B, fc]`, the scalars multiplied
/// by `scalar_gain` (`sang_planner::policy::SCALAR_GAIN_KEY`).
pub fn features(
    w: &[Tensor],
    arch: &PolicyArch,
    scalar_gain: f32,
    obs: &Tensor,
) -> candle_core::Result<Tensor> {
    let b = obs.dim(0)?;
    let rays = obs
        .narrow(1, 0, arch.channels * N_RAYS)?
        .contiguous()?
        .reshape((b, arch.channels, N_RAYS))?
        .transpose(1, 2)?
        .contiguous()?;
    let y1 = conv_relu(&rays, &w[0], &w[1], arch.conv1)?;
    let y2 = conv_relu(&y1, &w[2], &w[3], arch.conv2)?;
    // Channel-major flatten (f * L2 + l), as the onboard pass and PyTorch's flatten.
    let flat = y2.transpose(1, 2)?.contiguous()?.flatten_from(1)?;
    let scalars = (obs.narrow(1, OBS_SCALARS, N_SCALARS)? * f64::from(scalar_gain))?;
    let x1 = Tensor::cat(&[&flat, &scalars], 1)?;
    linear(&x1, &w[4], &w[5])?.relu()
}

/// One LSTM step: `x [B, fc]`, `h`, `c` `[B, 32]` -> new `(h, c)`.
pub fn lstm_step(w: &[Tensor], x: &Tensor, h: &Tensor, c: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
    let gates = (linear(x, &w[6], &w[8])? + linear(h, &w[7], &w[9])?)?;
    let hh = LSTM_HIDDEN;
    let i = candle_nn::ops::sigmoid(&gates.narrow(1, 0, hh)?)?;
    let f = candle_nn::ops::sigmoid(&gates.narrow(1, hh, hh)?)?;
    let g = gates.narrow(1, 2 * hh, hh)?.tanh()?;
    let o = candle_nn::ops::sigmoid(&gates.narrow(1, 3 * hh, hh)?)?;
    let c = ((f * c)? + (i * g)?)?;
    let h = (o * c.tanh()?)?;
    Ok((h, c))
}

/// Heads over LSTM outputs `[B, 32]` -> logits `[B, 14]`, values `[B]`.
pub fn heads(w: &[Tensor], h: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
    let h2 = linear(h, &w[10], &w[11])?.relu()?;
    let logits = linear(&h2, &w[12], &w[13])?;
    let value = linear(&h2, &w[14], &w[15])?.squeeze(1)?;
    Ok((logits, value))
}

/// The candle forward pass over a sequence: `obs [T * N, OBS_LEN]` (time-major), starting states
/// `h0`, `c0` `[N, 32]`, optional `masks [T, N]` (state multiplied by `masks[t]` after step `t`).
/// Returns logits `[T * N, 14]`, values `[T * N]` and the final `(h, c)`.
#[allow(clippy::too_many_arguments)]
pub fn forward_sequence(
    w: &[Tensor],
    arch: &PolicyArch,
    scalar_gain: f32,
    obs: &Tensor,
    steps: usize,
    h0: &Tensor,
    c0: &Tensor,
    masks: Option<&Tensor>,
) -> candle_core::Result<(Tensor, Tensor, Tensor, Tensor)> {
    let n = h0.dim(0)?;
    let feats = features(w, arch, scalar_gain, obs)?.reshape((steps, n, arch.fc))?;
    let (mut h, mut c) = (h0.clone(), c0.clone());
    let mut hs = Vec::with_capacity(steps);
    for t in 0..steps {
        let (h1, c1) = lstm_step(w, &feats.get(t)?, &h, &c)?;
        hs.push(h1.clone());
        match masks {
            Some(m) => {
                let mt = m.get(t)?.unsqueeze(1)?;
                h = h1.broadcast_mul(&mt)?;
                c = c1.broadcast_mul(&mt)?;
            }
            None => {
                h = h1;
                c = c1;
            }
        }
    }
    let hs = Tensor::cat(&hs, 0)?;
    let (logits, values) = heads(w, &hs)?;
    Ok((logits, values, h, c))
}

/// The A2C loss over one rollout: `obs [T * N, OBS_LEN]` time-major, starting LSTM state, `masks
/// [T, N]`, taken `actions [T * N]` (u32), and `targets` = (value targets `R [T * N]`, advantages
/// `A [T * N]`, both constants); `coefs` = (value, entropy):
/// `-mean(log pi(a) A) + c_v mean((R - V)^2) - c_e mean(H(pi))`. `action_bias [T * N, 14]`, when
/// given, is added to the logits before the softmax: 0 for an allowed action, [`MASKED_LOGIT`] for
/// one the shield masked, so `pi` is the distribution the rollout sampled from.
#[allow(clippy::too_many_arguments)]
pub fn a2c_loss(
    w: &[Tensor],
    arch: &PolicyArch,
    scalar_gain: f32,
    obs: &Tensor,
    steps: usize,
    state: (&Tensor, &Tensor),
    masks: &Tensor,
    actions: &Tensor,
    action_bias: Option<&Tensor>,
    targets: (&Tensor, &Tensor),
    coefs: (f64, f64),
) -> candle_core::Result<Tensor> {
    let (returns, adv) = targets;
    let (logits, values, _, _) =
        forward_sequence(w, arch, scalar_gain, obs, steps, state.0, state.1, Some(masks))?;
    let logits = match action_bias {
        Some(b) => (logits + b)?,
        None => logits,
    };
    let logp = candle_nn::ops::log_softmax(&logits, D::Minus1)?;
    let logp_a = logp.gather(&actions.unsqueeze(1)?, 1)?.squeeze(1)?;
    let policy_loss = (logp_a * adv)?.mean_all()?.neg()?;
    let value_loss = (returns - &values)?.sqr()?.mean_all()?;
    let entropy = (logp.exp()? * &logp)?.sum(1)?.mean_all()?.neg()?;
    (policy_loss + (value_loss * coefs.0)?)? - (entropy * coefs.1)?
}

/// The logit offset of a masked action in the loss: far below any logit, finite so that
/// `p log p` stays 0 rather than NaN.
pub const MASKED_LOGIT: f32 = -1e9;

/// Value targets and advantages of a time-major rollout (`[T * N]` rewards, values `V(s_t)` and
/// masks, 0 after a step that ended an episode; `next_v` = `V` of the state after the rollout):
/// GAE, `delta_t = r_t + gamma m_t V(s_t+1) - V(s_t)`, `A_t = delta_t + gamma lambda m_t A_t+1`,
/// `R_t = A_t + V(s_t)`. With `lambda = 1` this is the n-step return of A2C, `A = R - V`.
/// `normalize` standardises the advantages (not the value targets).
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    masks: &[f32],
    next_v: &[f32],
    gamma: f32,
    lambda: f32,
    normalize: bool,
) -> (Vec<f32>, Vec<f32>) {
    let n = next_v.len();
    let t_len = rewards.len() / n.max(1);
    let mut adv = vec![0.0f32; t_len * n];
    let mut ret = vec![0.0f32; t_len * n];
    let mut last = vec![0.0f32; n];
    let mut v_next = next_v.to_vec();
    for t in (0..t_len).rev() {
        for e in 0..n {
            let k = t * n + e;
            let m = masks[k];
            let delta = rewards[k] + gamma * m * v_next[e] - values[k];
            last[e] = delta + gamma * lambda * m * last[e];
            adv[k] = last[e];
            ret[k] = last[e] + values[k];
            v_next[e] = values[k];
        }
    }
    if normalize && adv.len() > 1 {
        let k = adv.len() as f32;
        let mean = adv.iter().sum::<f32>() / k;
        let sd = (adv.iter().map(|a| (a - mean) * (a - mean)).sum::<f32>() / k).sqrt();
        for a in adv.iter_mut() {
            *a = (*a - mean) / (sd + 1e-6);
        }
    }
    (ret, adv)
}

/// Outcome statistics of a set of episodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalSummary {
    pub episodes: usize,
    pub success_rate: f64,
    pub collision_rate: f64,
    pub timeout_rate: f64,
    pub mean_return: f64,
}

/// Runs `episodes` episodes (reset seeds `VecEnv::episode_seed(seed, 0, k)`) with the greedy
/// network (behind its clearance shield, [`ClearanceShield::for_policy`]), or with uniformly random
/// actions when `net` is `None`, and scores them with `params`.
pub fn evaluate(
    net: Option<&mut PolicyNet>,
    config: &EnvConfig,
    source: CrowdSource,
    params: &RewardParams,
    episodes: usize,
    seed: u64,
) -> anyhow::Result<EvalSummary> {
    let mut env = Env::new(*config, source)?;
    let mut obs = vec![0.0f32; OBS_LEN];
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed ^ 0xE7A1));
    let mut net = net;
    let shield = net.as_deref().map(|n| ClearanceShield::for_policy(n.metadata()));
    let table = actions_of(config.policy);
    let (mut succ, mut coll, mut tout, mut ret) = (0usize, 0usize, 0usize, 0.0f64);
    for k in 0..episodes {
        env.reset(VecEnv::episode_seed(seed, 0, k as u64), &mut obs)?;
        let mut state = LstmState::default();
        loop {
            let a = match net.as_deref_mut() {
                Some(n) => {
                    let out = n.act(&obs, &mut state)?;
                    match shield {
                        Some(sh) => sh.choose(&obs, &out.logits, &table, out.action),
                        None => out.action,
                    }
                }
                None => rng.random_range(0..N_ACTIONS),
            };
            let out = env.step(a, &mut obs)?;
            ret += f64::from(step_reward(params, &env, &out));
            if let Some(d) = out.done {
                match d {
                    sang_drivers::sim::DoneReason::Goal => succ += 1,
                    sang_drivers::sim::DoneReason::Timeout => tout += 1,
                    _ => coll += 1,
                }
                break;
            }
        }
    }
    let n = episodes.max(1) as f64;
    Ok(EvalSummary {
        episodes,
        success_rate: succ as f64 / n,
        collision_rate: coll as f64 / n,
        timeout_rate: tout as f64 / n,
        mean_return: ret / n,
    })
}

fn step_reward(params: &RewardParams, env: &Env, out: &StepOutcome) -> f32 {
    let i = &out.info;
    let input = RewardInput {
        robot: [i.robot.x, i.robot.y],
        people: env.people().people(),
        grouping: env.grouping(),
        goal_distance: i.goal_distance,
        prev_goal_distance: i.prev_goal_distance,
        collided_obstacle: i.collided_wall,
        collided_human: i.collided_human,
        reached_goal: i.reached_goal,
    };
    reward(params, &input).total()
}

fn curve_csv(curve: &[CurvePoint]) -> String {
    let mut s = String::from("update,env_steps,episodes,success_rate,mean_return\n");
    for p in curve {
        s.push_str(&format!(
            "{},{},{},{},{}\n",
            p.update, p.env_steps, p.episodes, p.success_rate, p.mean_return
        ));
    }
    s
}

fn parse_curve_csv(text: &str) -> Vec<CurvePoint> {
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            if f.len() != 5 {
                return None;
            }
            Some(CurvePoint {
                update: f[0].parse().ok()?,
                env_steps: f[1].parse().ok()?,
                episodes: f[2].parse().ok()?,
                success_rate: f[3].parse().ok()?,
                mean_return: f[4].parse().ok()?,
            })
        })
        .collect()
}

fn csv_path(p: &Path) -> PathBuf {
    let mut s = p.as_os_str().to_owned();
    s.push(".csv");
    PathBuf::from(s)
}

fn metadata(
    o: &PolicyTrainOptions,
    commit: &str,
    updates: u64,
    env_steps: u64,
    success: f64,
) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(k.to_owned(), v);
    };
    put("policy", o.reward.policy().name().to_owned());
    put("reward", o.reward.name().to_owned());
    if !o.reward_overrides.is_empty() {
        let p = o.reward_params();
        put(
            "reward_overrides",
            format!(
                "collision_human {}, personal_space {} within {} m, social {} (Table 6.1: -10, -0.2 within \
                 0.9 m, -0.2)",
                p.collision_human, p.personal_space, p.personal_space_m, p.social
            ),
        );
    }
    put(
        "setting",
        if o.both_settings {
            format!("cpp and ps, half the environments each (evaluated on {})", o.setting.name())
        } else {
            o.setting.name().to_owned()
        },
    );
    if o.governed {
        put(
            "governed",
            "the onboard safety governor (sang_tools::governed) between policy and robot, the goal \
             bearing along its route (sang_stack::robot::governed_route)"
                .to_owned(),
        );
    }
    if let Some(sh) = o.shield {
        for (k, v) in sh.metadata() {
            put(&k, v);
        }
    }
    put("crowd", o.crowd_name.clone());
    if let Some(l) = super::growl::licence_note(&o.crowd_name) {
        put("licence", l.to_owned());
    }
    if o.mirror_crowd {
        put(
            "crowd_augmentation",
            "the recording and its mirror images in x, in y and in both, a quarter of the environments each"
                .to_owned(),
        );
    }
    put("seed", o.seed.to_string());
    put("env_steps", env_steps.to_string());
    put("updates", updates.to_string());
    put("t_max_steps", o.t_max_steps.to_string());
    put("final_success_rate", format!("{success:.4}"));
    put(
        "training",
        format!(
            "A2C (candle 0.11 CPU): envs {}, t_update {}, gamma {}, GAE lambda {}, advantages {}, Adam lr {} \
             betas 0.9/0.999, entropy {}, value {}, grad clip {:?}, reward scale {}; success rate over the \
             last {} episodes",
            o.envs,
            o.t_update,
            o.gamma,
            o.gae_lambda,
            if o.normalize_advantages { "standardised per rollout" } else { "raw" },
            o.lr,
            o.entropy_coef,
            o.value_coef,
            o.max_grad_norm,
            o.reward_scale,
            o.window
        ),
    );
    put(
        "feature_scaling",
        format!(
            "as the observation builder writes it (sang_planner::observation), the five scalars then multiplied by {} \
             (scalar_gain)",
            o.scalar_gain
        ),
    );
    put(SCALAR_GAIN_KEY, o.scalar_gain.to_string());
    put("git_commit", commit.to_owned());
    if !o.command_line.is_empty() {
        put("command_line", o.command_line.clone());
    }
    m
}

/// Trains a policy (see the module documentation).
pub fn train_policy(opts: &PolicyTrainOptions, progress: bool) -> anyhow::Result<TrainedPolicy> {
    ensure!(opts.envs >= 1 && opts.t_update >= 1, "need at least one environment and one step per update");
    ensure!(opts.window >= 1, "the statistics window needs at least one episode");
    let arch = opts.arch();
    arch.validate()?;
    // Read once at the start: HEAD may move while a long run trains.
    let commit = super::growl::git_commit();
    let dev = Device::Cpu;
    let config = opts.env_config();
    let params = opts.reward_params();
    let (n, t_len) = (opts.envs, opts.t_update);

    // Start or resume.
    let mut weights = init_weights(&arch, opts.seed);
    let (mut updates, mut env_steps, mut curve) = (0u64, 0u64, Vec::new());
    if let (true, Some(ck)) = (opts.resume, &opts.checkpoint) {
        if ck.exists() {
            let net =
                PolicyNet::from_file(ck).with_context(|| format!("reading checkpoint {}", ck.display()))?;
            ensure!(*net.arch() == arch, "checkpoint architecture {:?} differs from {:?}", net.arch(), arch);
            ensure!(
                net.scalar_gain() == opts.scalar_gain,
                "checkpoint scalar gain {} differs from {}",
                net.scalar_gain(),
                opts.scalar_gain
            );
            let num = |k: &str| net.metadata().get(k).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
            updates = num("updates");
            env_steps = num("env_steps");
            weights = net.weights().to_vec();
            if let Ok(text) = std::fs::read_to_string(csv_path(ck)) {
                curve = parse_curve_csv(&text);
                curve.retain(|p| p.update <= updates);
            }
        }
    }
    let vars = vars_of(&arch, &weights, &dev)?;
    let mut opt = AdamW::new(
        vars.clone(),
        ParamsAdamW { lr: opts.lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0 },
    )?;
    let gain_meta = || BTreeMap::from([(SCALAR_GAIN_KEY.to_owned(), opts.scalar_gain.to_string())]);
    let mut net = PolicyNet::new(arch, weights, gain_meta())?;

    let run_seed = mix(opts.seed ^ mix(updates));
    let mut venv = VecEnv::mixed(&opts.environments()?, n, run_seed)?;
    let mut rng = ChaCha8Rng::seed_from_u64(mix(run_seed ^ 0xAC7));
    let mut obs = vec![0.0f32; n * OBS_LEN];
    venv.reset_all(&mut obs)?;
    let mut states = vec![LstmState::default(); n];
    let mut governors = if opts.governed {
        (0..n).map(|_| Governed::new(config.policy)).collect::<anyhow::Result<Vec<_>>>()?
    } else {
        Vec::new()
    };
    let mut outcomes =
        vec![StepOutcome { done: None, info: *venv.env(0).context("no environment")?.info() }; n];
    let mut actions = vec![0usize; n];
    let mut ep_return = vec![0.0f64; n];
    let mut recent: VecDeque<(bool, f64)> = VecDeque::with_capacity(opts.window);
    let mut episodes = curve.last().map_or(0, |p: &CurvePoint| p.episodes);

    let bar = if progress {
        let b = indicatif::ProgressBar::new(opts.updates);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} updates ({per_sec}) {msg}",
            )?
            .progress_chars("=> "),
        );
        b.set_position(updates.min(opts.updates));
        Some(b)
    } else {
        None
    };

    let started = Instant::now();
    let steps_at_start = env_steps;
    let mut update_seconds = 0.0f64;
    let mut roll_obs = vec![0.0f32; t_len * n * OBS_LEN];
    let mut roll_act = vec![0u32; t_len * n];
    let mut roll_rew = vec![0.0f32; t_len * n];
    let mut roll_mask = vec![0.0f32; t_len * n];
    let mut roll_val = vec![0.0f32; t_len * n];
    // Governed, the shield keeps no more than the governor's field, as the stack runs it
    // (`PolicyStage::with_shield`, `sang eval nav`): a wider one masks forward actions where the
    // governor would let the robot drive, so the policy would learn a robot that is not the one
    // it drives.
    let shield = match governors.first() {
        Some(g) => opts.shield.map(|s| s.within_field(g.field_radius())),
        None => opts.shield,
    };
    let masked = shield.is_some() || opts.governed;
    let mut roll_bias = vec![0.0f32; if masked { t_len * n * N_ACTIONS } else { 0 }];
    let action_table = actions_of(config.policy);
    let mut probs = [0.0f32; N_ACTIONS];
    let stat = |recent: &VecDeque<(bool, f64)>| -> (f64, f64) {
        if recent.is_empty() {
            return (f64::NAN, f64::NAN);
        }
        let k = recent.len() as f64;
        (recent.iter().filter(|r| r.0).count() as f64 / k, recent.iter().map(|r| r.1).sum::<f64>() / k)
    };

    while updates < opts.updates {
        let mut h0 = Vec::with_capacity(n * LSTM_HIDDEN);
        let mut c0 = Vec::with_capacity(n * LSTM_HIDDEN);
        for s in &states {
            h0.extend_from_slice(&s.h);
            c0.extend_from_slice(&s.c);
        }
        for t in 0..t_len {
            roll_obs[t * n * OBS_LEN..(t + 1) * n * OBS_LEN].copy_from_slice(&obs);
            for (e, (state, a)) in states.iter_mut().zip(actions.iter_mut()).enumerate() {
                let out = net.act(&obs[e * OBS_LEN..(e + 1) * OBS_LEN], state)?;
                roll_val[t * n + e] = out.value;
                let obs_e = &obs[e * OBS_LEN..(e + 1) * OBS_LEN];
                let mut allowed = match shield {
                    Some(sh) => sh.allowed(obs_e, &action_table),
                    None => [true; N_ACTIONS],
                };
                // Governed, also the governor's shield: sample only actions its protective field
                // leaves some forward speed, as the stack picks them (unless that leaves none).
                if let Some(g) = governors.get_mut(e) {
                    let env = venv.env(e).context("environment index")?;
                    let open = g.open_actions(env);
                    if allowed.iter().zip(&open).any(|(&a, &o)| a && o) {
                        for (a, o) in allowed.iter_mut().zip(open) {
                            *a &= o;
                        }
                    }
                }
                if !roll_bias.is_empty() {
                    let bias = &mut roll_bias[(t * n + e) * N_ACTIONS..(t * n + e + 1) * N_ACTIONS];
                    for (b, &ok) in bias.iter_mut().zip(&allowed) {
                        *b = if ok { 0.0 } else { MASKED_LOGIT };
                    }
                }
                let m = out
                    .logits
                    .iter()
                    .zip(&allowed)
                    .filter(|x| *x.1)
                    .fold(f32::NEG_INFINITY, |m, (&l, _)| m.max(l));
                let mut z = 0.0;
                for ((p, &l), &ok) in probs.iter_mut().zip(&out.logits).zip(&allowed) {
                    *p = if ok { (l - m).exp() } else { 0.0 };
                    z += *p;
                }
                let mut u = rng.random::<f32>() * z;
                // The last allowed action when rounding leaves `u` past every bin.
                *a = allowed.iter().rposition(|&ok| ok).unwrap_or(N_ACTIONS - 1);
                for (i, &p) in probs.iter().enumerate() {
                    if p > 0.0 && u < p {
                        *a = i;
                        break;
                    }
                    u -= p;
                }
                roll_act[t * n + e] = *a as u32;
            }
            // Ungoverned, `governors` is empty and the velocity passes unchanged.
            venv.step_with(&actions, &mut obs, &mut outcomes, |e, env, v| {
                governors.get_mut(e).map_or(v, |g| g.command(env, v))
            })?;
            for (e, out) in outcomes.iter().enumerate() {
                let env = venv.env(e).context("environment index")?;
                let r = step_reward(&params, env, out);
                roll_rew[t * n + e] = r * opts.reward_scale as f32;
                ep_return[e] += f64::from(r);
                roll_mask[t * n + e] = if out.done.is_some() { 0.0 } else { 1.0 };
                if let Some(d) = out.done {
                    if recent.len() == opts.window {
                        recent.pop_front();
                    }
                    recent.push_back((d == sang_drivers::sim::DoneReason::Goal, ep_return[e]));
                    episodes += 1;
                    ep_return[e] = 0.0;
                    states[e].reset();
                    if let Some(g) = governors.get_mut(e) {
                        g.reset();
                    }
                }
            }
            venv.reset_done(&mut obs)?;
        }
        env_steps += (t_len * n) as u64;

        // Bootstrap values of the states after the rollout (state copies: not advanced).
        let mut next_v = vec![0.0f32; n];
        for (e, r) in next_v.iter_mut().enumerate() {
            let mut s = states[e];
            *r = net.act(&obs[e * OBS_LEN..(e + 1) * OBS_LEN], &mut s)?.value;
        }
        let (returns, advantages) = gae(
            &roll_rew,
            &roll_val,
            &roll_mask,
            &next_v,
            opts.gamma as f32,
            opts.gae_lambda as f32,
            opts.normalize_advantages,
        );

        // The update.
        let update_started = Instant::now();
        let w: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
        let obs_t = Tensor::from_slice(&roll_obs, (t_len * n, OBS_LEN), &dev)?;
        let h0 = Tensor::from_vec(h0, (n, LSTM_HIDDEN), &dev)?;
        let c0 = Tensor::from_vec(c0, (n, LSTM_HIDDEN), &dev)?;
        let masks = Tensor::from_slice(&roll_mask, (t_len, n), &dev)?;
        let act_t = Tensor::from_slice(&roll_act, t_len * n, &dev)?;
        let ret_t = Tensor::from_slice(&returns, t_len * n, &dev)?;
        let adv_t = Tensor::from_slice(&advantages, t_len * n, &dev)?;
        let bias_t = (!roll_bias.is_empty())
            .then(|| Tensor::from_slice(&roll_bias, (t_len * n, N_ACTIONS), &dev))
            .transpose()?;
        let coefs = (opts.value_coef, opts.entropy_coef);
        let targets = (&ret_t, &adv_t);
        let loss = a2c_loss(
            &w,
            &arch,
            opts.scalar_gain,
            &obs_t,
            t_len,
            (&h0, &c0),
            &masks,
            &act_t,
            bias_t.as_ref(),
            targets,
            coefs,
        )?;
        let mut grads = loss.backward()?;
        if let Some(max) = opts.max_grad_norm {
            let mut sq = 0.0f64;
            for v in &vars {
                if let Some(gr) = grads.get(v.as_tensor()) {
                    sq += f64::from(gr.sqr()?.sum_all()?.to_dtype(DType::F32)?.to_scalar::<f32>()?);
                }
            }
            let norm = sq.sqrt();
            if norm.is_finite() && norm > max {
                let scale = max / norm;
                for v in &vars {
                    if let Some(gr) = grads.remove(v.as_tensor()) {
                        grads.insert(v.as_tensor(), (gr * scale)?);
                    }
                }
            }
        }
        opt.step(&grads)?;
        updates += 1;
        net = PolicyNet::new(arch, weights_of(&vars)?, gain_meta())?;
        update_seconds += update_started.elapsed().as_secs_f64();

        let (sr, mr) = stat(&recent);
        curve.push(CurvePoint { update: updates, env_steps, episodes, success_rate: sr, mean_return: mr });
        if let Some(b) = &bar {
            b.set_position(updates.min(opts.updates));
            b.set_message(format!("update {updates}, episodes {episodes}, success {sr:.2}, return {mr:.1}"));
        }
        if let Some(ck) = &opts.checkpoint {
            if opts.checkpoint_every > 0 && updates % opts.checkpoint_every as u64 == 0 {
                let mut m = metadata(opts, &commit, updates, env_steps, sr);
                m.insert("checkpoint".into(), "true".into());
                let ckn = PolicyNet::new(arch, net.weights().to_vec(), m)?;
                ckn.write(ck).with_context(|| format!("writing checkpoint {}", ck.display()))?;
                std::fs::write(csv_path(ck), curve_csv(&curve))
                    .with_context(|| format!("writing {}", csv_path(ck).display()))?;
            }
        }
    }
    if let Some(b) = &bar {
        b.finish();
    }
    let seconds = started.elapsed().as_secs_f64();
    let (sr, _) = stat(&recent);
    // A resumed run that had nothing left to do reports the checkpoint's last figure.
    let sr = if sr.is_finite() { sr } else { curve.last().map_or(f64::NAN, |p| p.success_rate) };
    let final_success_rate = if sr.is_finite() { sr } else { 0.0 };
    let net = PolicyNet::new(
        arch,
        net.weights().to_vec(),
        metadata(opts, &commit, updates, env_steps, final_success_rate),
    )?;
    if let Some(png) = &opts.curve_png {
        let s: Vec<f64> = curve.iter().map(|p| p.success_rate).collect();
        super::plot::write_loss_png(&[s], png).with_context(|| format!("writing {}", png.display()))?;
        std::fs::write(csv_path(png), curve_csv(&curve))
            .with_context(|| format!("writing {}", csv_path(png).display()))?;
    }
    Ok(TrainedPolicy {
        net,
        curve,
        env_steps,
        updates,
        seconds,
        steps_per_s: (env_steps - steps_at_start) as f64 / seconds.max(1e-9),
        update_seconds,
        final_success_rate,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use sang_perception::{Grouping, Person};

    #[test]
    fn reward_overrides_replace_only_the_terms_they_name() {
        let o = PolicyTrainOptions {
            reward_overrides: RewardOverrides { collision_human: Some(-50.0), ..RewardOverrides::default() },
            ..PolicyTrainOptions::default()
        };
        let p = o.reward_params();
        assert_eq!(p.collision_human, -50.0);
        assert_eq!(
            RewardParams { collision_human: RewardParams::sang().collision_human, ..p },
            RewardParams::sang()
        );
        let people = [Person::new(1, 0.4, 0.0, 0.0)];
        let grouping = Grouping::from_labels(&[0]).unwrap();
        let hit = RewardInput {
            robot: [0.0, 0.0],
            people: &people,
            grouping: &grouping,
            goal_distance: 3.0,
            prev_goal_distance: 3.0,
            collided_obstacle: false,
            collided_human: true,
            reached_goal: false,
        };
        let (ours, table) = (reward(&p, &hit), reward(&RewardParams::sang(), &hit));
        assert_eq!((ours.human, table.human), (-50.0, -10.0));
        assert_eq!((ours.social, ours.goal), (table.social, table.goal));
        let meta = metadata(&o, "abc", 1, 320, 0.5);
        assert!(meta["reward_overrides"].starts_with("collision_human -50"), "{meta:?}");
        assert!(
            !metadata(&PolicyTrainOptions::default(), "abc", 1, 320, 0.5).contains_key("reward_overrides")
        );
    }

    #[test]
    fn both_settings_trains_every_source_in_each_hall_and_says_so() {
        let one = PolicyTrainOptions { setting: Setting::Ps, ..PolicyTrainOptions::default() };
        let kinds = one.environments().unwrap();
        assert_eq!(kinds.len(), 1);
        assert_eq!(kinds[0].0.world, WorldConfig::ps());
        let both = PolicyTrainOptions { both_settings: true, ..one };
        let kinds = both.environments().unwrap();
        let worlds: Vec<WorldConfig> = kinds.iter().map(|k| k.0.world).collect();
        assert_eq!(worlds, [WorldConfig::cpp(), WorldConfig::ps()]);
        assert!(kinds.iter().all(|k| k.0.t_max_steps == both.t_max_steps));
        // The held-out evaluation stays on `setting`.
        assert_eq!(both.env_config().world, WorldConfig::ps());
        let meta = metadata(&both, "abc", 1, 320, 0.5);
        assert_eq!(meta["setting"], "cpp and ps, half the environments each (evaluated on ps)");
    }
}
