//! Training GROWL / iGROWL with candle (thesis chapter 5; the model and every inferred choice are
//! documented in `sang_perception::growl`). Graph inputs come from the onboard code
//! ([`GraphInputs::build`]), so the features trained on are bit-identical to those inferred on.
//!
//! **Batching.** Frames are padded to the training set's largest frame and stacked: node features
//! `[B, N, 4]`, the aggregation matrix `[B, N, N]` (row v holds v's neighbour-mean weights, zero for
//! padding, so a neighbour mean is one batched matmul), edge features `[B, N, N, 3]`, labels and a
//! sample mask `[B, N, N]` (upper triangle of real pairs that are training samples). The predictor runs
//! on every ordered pair at once by splitting its first layer into its `h_i`, `h_j` and `e_ij` blocks.
//!
//! **Training choices** (the thesis gives Adam, binary cross-entropy, 100 epochs, embedding 20; the rest
//! is inferred): Adam as candle's AdamW with weight decay 0, lr 1e-3, betas (0.9, 0.999), eps 1e-8;
//! [`GrowlTrainOptions::batch_frames`] frames per step (default 8), frames reshuffled every epoch; the
//! loss is the mean BCE over the batch's samples, one sample per unordered pair; weights initialised as
//! PyTorch's `Linear` does (uniform in ±1/sqrt(fan_in), weights and biases) from a ChaCha8 generator.
//!
//! **Sample balancing.** Downsampling drops random negative pairs (seeded, over the member's whole
//! training set) until ΔNP = S_n - S_p < x. S_n and S_p count *directed* edges, two per pair, because
//! that is how the thesis's counts come out (23.2k-23.85k positives on 60% of SALSA-PS is twice the
//! number of same-group pairs there), so `x` is the thesis's x. Dropped pairs leave the loss only:
//! message passing still runs over the fully connected graph, as at test time. The k-fold ensemble
//! shuffles the training frames (seeded) into k folds; member m trains on all folds but m (k = 1: one
//! member on everything).
//!
//! **Without negative injection** (the thesis's ablation) the samples are the positive pairs only and
//! messages pass along positive edges only (the graph G rather than G'); test graphs stay fully
//! connected, which is why that model links everyone.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{ensure, Context};
use candle_core::{Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sang_perception::growl::{
    Aggregator, GraphInputs, GraphSpec, GrowlModel, MemberWeights, EDGE_FEATURES, EMBED, HIDDEN, MAX_MEMBERS,
    NODE_FEATURES, TENSORS,
};
use sang_perception::Person;

use crate::data::AnnotatedFrame;

/// Where the training frames came from, for the model's metadata.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrainingData {
    /// The dataset as `data::load` named it.
    pub dataset: String,
    /// The training fraction of the seeded split, when the frames are a split.
    pub split_fraction: Option<f64>,
    pub split_seed: Option<u64>,
}

/// Everything `train_growl` can vary.
#[derive(Debug, Clone, PartialEq)]
pub struct GrowlTrainOptions {
    pub epochs: usize,
    pub lr: f64,
    /// Frames per optimiser step.
    pub batch_frames: usize,
    /// Seeds the folds, the initialisation, the downsampling and the batch order.
    pub seed: u64,
    /// Ensemble size k: 1 is GROWL, 5 is iGROWL.
    pub ensemble: usize,
    /// Negative downsampling: drop negatives until S_n - S_p < x (directed edge counts).
    pub downsample: Option<i64>,
    /// The thesis's negative injection; `false` is its ablation.
    pub negative_injection: bool,
    /// Messages pass along ground-truth same-group edges only, while the loss still covers every pair
    /// (with negative injection). Not the thesis text: the training half of its authors' published
    /// script as we infer it (the pattern of DGL's link-prediction tutorial, whose message graph holds
    /// the positive edges only), matching `--protocol thesis-code`'s test graph.
    pub truth_messages: bool,
    /// Not in the thesis: rotate every training frame by a fresh random angle each epoch (positions
    /// and orientations together). Edge features and aggregation weights are rotation-invariant, so
    /// only node features change; the model can then not learn a room's layout by heart.
    pub augment_rotation: bool,
    /// Not in the thesis (issue 20): stretch every training frame by a fresh random factor in
    /// [1/S, S] (log-uniform) about its centroid each epoch; 1 is off. Node features and the scaled
    /// distance are scale-invariant (RMS normalisation), so only the metric distance changes: the
    /// model cannot learn one venue's spacing by heart. Needs the mean aggregator.
    pub augment_scale: f32,
    pub spec: GraphSpec,
    pub data: TrainingData,
}

impl Default for GrowlTrainOptions {
    fn default() -> Self {
        Self {
            epochs: 100,
            lr: 1e-3,
            batch_frames: 8,
            seed: 0,
            ensemble: 1,
            downsample: None,
            negative_injection: true,
            truth_messages: false,
            augment_rotation: false,
            augment_scale: 1.0,
            spec: GraphSpec::default(),
            data: TrainingData::default(),
        }
    }
}

/// Sample counts of one member's training set, in directed edges (two per pair) as the thesis counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SampleCounts {
    pub positive: u64,
    pub negative: u64,
    /// Negatives removed by downsampling.
    pub dropped: u64,
    pub frames: usize,
}

/// A trained model: per-member weights, loss curves and the metadata its file will carry.
#[derive(Debug, Clone)]
pub struct TrainedGrowl {
    pub members: Vec<MemberWeights>,
    /// Per member, the mean training loss of each epoch.
    pub loss_history: Vec<Vec<f64>>,
    pub samples: Vec<SampleCounts>,
    pub spec: GraphSpec,
    pub metadata: BTreeMap<String, String>,
    pub train_seconds: f64,
}

impl TrainedGrowl {
    /// Mean over members of the last epoch's loss.
    pub fn final_loss(&self) -> f64 {
        let last: Vec<f64> = self.loss_history.iter().filter_map(|h| h.last().copied()).collect();
        last.iter().sum::<f64>() / last.len().max(1) as f64
    }

    /// The onboard model (what `GrowlModel::from_file` would read back).
    pub fn model(&self) -> anyhow::Result<GrowlModel> {
        Ok(GrowlModel::new(self.members.clone(), self.spec, self.metadata.clone())?)
    }

    pub fn to_safetensors_bytes(&self) -> anyhow::Result<Vec<u8>> {
        Ok(self.model()?.to_safetensors_bytes()?)
    }

    /// Writes the safetensors file.
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let bytes = self.to_safetensors_bytes()?;
        std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
    }
}

/// Frames as padded, flat arrays (row-major `[T, N, ...]`).
#[derive(Debug, Clone)]
struct Prepared {
    frames: usize,
    n: usize,
    x: Vec<f32>,
    agg: Vec<f32>,
    edges: Vec<f32>,
    labels: Vec<f32>,
    /// 1 for every real pair i < j that is a sample (all pairs with negative injection, else positives).
    samples: Vec<f32>,
}

/// Group index of every person of `frame` (ground truth required).
fn group_of(frame: &AnnotatedFrame) -> anyhow::Result<Vec<usize>> {
    let groups =
        frame.groups.as_ref().with_context(|| format!("frame t={} has no ground-truth groups", frame.t))?;
    frame
        .people
        .iter()
        .map(|p| {
            groups
                .iter()
                .position(|g| g.contains(&p.id))
                .with_context(|| format!("frame t={}: person {} is in no ground-truth group", frame.t, p.id))
        })
        .collect()
}

fn prepare(
    frames: &[&AnnotatedFrame],
    spec: &GraphSpec,
    negative_injection: bool,
    truth_messages: bool,
) -> anyhow::Result<Prepared> {
    let n = frames.iter().map(|f| f.people.len()).max().unwrap_or(0).max(1);
    let t = frames.len();
    let mut p = Prepared {
        frames: t,
        n,
        x: vec![0.0; t * n * NODE_FEATURES],
        agg: vec![0.0; t * n * n],
        edges: vec![0.0; t * n * n * EDGE_FEATURES],
        labels: vec![0.0; t * n * n],
        samples: vec![0.0; t * n * n],
    };
    let mut g = GraphInputs::new_boxed();
    for (k, f) in frames.iter().enumerate() {
        let group = group_of(f)?;
        g.build(&f.people, spec).with_context(|| format!("graph of frame t={}", f.t))?;
        let m = g.len();
        for (i, node) in g.nodes().iter().enumerate() {
            let o = (k * n + i) * NODE_FEATURES;
            p.x[o..o + NODE_FEATURES].copy_from_slice(node);
        }
        for i in 0..m {
            let mut positives = 0usize;
            for j in 0..m {
                let o = (k * n + i) * n + j;
                let same = i != j && group[i] == group[j];
                positives += usize::from(same);
                p.labels[o] = f32::from(u8::from(same));
                let oe = o * EDGE_FEATURES;
                p.edges[oe..oe + EDGE_FEATURES].copy_from_slice(g.edge(i, j));
                if j > i && (negative_injection || same) {
                    p.samples[o] = 1.0;
                }
                p.agg[o] = g.aggregation(i, j);
            }
            if !negative_injection || truth_messages {
                // Messages along positive edges only (mean over same-group neighbours).
                for j in 0..m {
                    let o = (k * n + i) * n + j;
                    p.agg[o] = if positives > 0 { p.labels[o] / positives as f32 } else { 0.0 };
                }
            }
        }
    }
    Ok(p)
}

/// Counts a member's samples and removes negatives (seeded) until S_n - S_p < x, in directed counts.
fn downsample(
    p: &Prepared,
    frames: &[usize],
    x: Option<i64>,
    rng: &mut ChaCha8Rng,
) -> (Vec<f32>, SampleCounts) {
    let nn = p.n * p.n;
    // Only the member's frames hold samples.
    let mut mask = vec![0.0f32; p.samples.len()];
    let mut negatives = Vec::new();
    let mut positive = 0u64;
    for &k in frames {
        let range = k * nn..(k + 1) * nn;
        mask[range.clone()].copy_from_slice(&p.samples[range.clone()]);
        for (o, (&sample, &label)) in p.samples[range.clone()].iter().zip(&p.labels[range]).enumerate() {
            if sample > 0.0 {
                if label > 0.0 {
                    positive += 1;
                } else {
                    negatives.push(k * nn + o);
                }
            }
        }
    }
    let negative = negatives.len() as u64;
    let mut dropped = 0u64;
    if let Some(x) = x {
        // Largest kept pair count N' with 2 N' - 2 P < x.
        let keep_max = ((x + 2 * positive as i64 - 1).div_euclid(2)).max(0) as u64;
        if negative > keep_max {
            negatives.shuffle(rng);
            dropped = negative - keep_max;
            for &o in &negatives[..dropped as usize] {
                mask[o] = 0.0;
            }
        }
    }
    (
        mask,
        SampleCounts {
            positive: 2 * positive,
            negative: 2 * negative,
            dropped: 2 * dropped,
            frames: frames.len(),
        },
    )
}

/// Node features of every frame rotated about the centroid by a random angle per frame.
fn rotated(p: &Prepared, rng: &mut ChaCha8Rng, dev: &Device) -> candle_core::Result<Tensor> {
    let mut x = p.x.clone();
    for frame in x.chunks_exact_mut(p.n * NODE_FEATURES) {
        let (s, c) = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI).sin_cos();
        for node in frame.chunks_exact_mut(NODE_FEATURES) {
            let [px, py, ct, st] = [node[0], node[1], node[2], node[3]];
            node.copy_from_slice(&[c * px - s * py, s * px + c * py, c * ct - s * st, s * ct + c * st]);
        }
    }
    Tensor::from_vec(x, (p.frames, p.n, NODE_FEATURES), dev)
}

/// Edge features of every frame with the metric distance (feature 1) times a random factor per frame,
/// log-uniform in [1/s, s]: the frame stretched about its centroid (the other features do not change,
/// as long as the RMS spread is above its floor).
fn scaled_edges(p: &Prepared, s: f32, rng: &mut ChaCha8Rng, dev: &Device) -> candle_core::Result<Tensor> {
    let mut e = p.edges.clone();
    let ln = s.ln();
    for frame in e.chunks_exact_mut(p.n * p.n * EDGE_FEATURES) {
        let k = rng.random_range(-ln..=ln).exp();
        for edge in frame.chunks_exact_mut(EDGE_FEATURES) {
            edge[1] *= k;
        }
    }
    Tensor::from_vec(e, (p.frames, p.n, p.n, EDGE_FEATURES), dev)
}

/// PyTorch `Linear`-style initialisation: every weight and bias uniform in ±1/sqrt(fan_in).
pub fn init_member(rng: &mut ChaCha8Rng) -> MemberWeights {
    let mut w = MemberWeights::default();
    for (suffix, shape) in TENSORS {
        let fan_in = match suffix {
            "sage1.weight" | "sage1.bias" => 2 * NODE_FEATURES,
            "sage2.weight" | "sage2.bias" => 2 * EMBED,
            "pred1.weight" | "pred1.bias" => 2 * EMBED + EDGE_FEATURES,
            _ => HIDDEN,
        };
        let bound = 1.0 / (fan_in as f32).sqrt();
        let v: Vec<f32> =
            (0..shape.iter().product::<usize>()).map(|_| rng.random_range(-bound..=bound)).collect();
        // Shapes come from TENSORS itself, so this cannot fail.
        let _ = w.set_tensor(suffix, &v);
    }
    w
}

/// A member's weights as candle tensors, in [`TENSORS`] order.
fn tensors_of(w: &MemberWeights, dev: &Device) -> candle_core::Result<Vec<Tensor>> {
    TENSORS.iter().map(|(s, shape)| Tensor::from_vec(w.tensor(s).unwrap_or_default(), *shape, dev)).collect()
}

fn weights_of(t: &[Tensor]) -> anyhow::Result<MemberWeights> {
    let mut w = MemberWeights::default();
    for ((suffix, _), t) in TENSORS.iter().zip(t) {
        w.set_tensor(suffix, &t.flatten_all()?.to_vec1::<f32>()?)?;
    }
    Ok(w)
}

/// Symmetric logits `[B, N, N]` of every ordered pair (the candle twin of the onboard forward pass).
/// `w` holds the member's tensors in [`TENSORS`] order; `x` is `[B, N, 4]`, `agg` `[B, N, N]`, `e`
/// `[B, N, N, 3]`.
pub fn forward_logits(w: &[Tensor], x: &Tensor, agg: &Tensor, e: &Tensor) -> candle_core::Result<Tensor> {
    let (b, n, _) = x.dims3()?;
    let sage = |h: &Tensor, weight: &Tensor, bias: &Tensor| -> candle_core::Result<Tensor> {
        let mean = agg.matmul(h)?;
        Tensor::cat(&[h, &mean], 2)?.broadcast_matmul(&weight.t()?)?.broadcast_add(bias)?.relu()
    };
    let h1 = sage(x, &w[0], &w[1])?;
    let h2 = sage(&h1, &w[2], &w[3])?.contiguous()?;
    let wa = w[4].narrow(1, 0, EMBED)?;
    let wb = w[4].narrow(1, EMBED, EMBED)?;
    let we = w[4].narrow(1, 2 * EMBED, EDGE_FEATURES)?;
    let a = h2.broadcast_matmul(&wa.t()?)?;
    let bj = h2.broadcast_matmul(&wb.t()?)?;
    let ce = e.reshape((b, n * n, EDGE_FEATURES))?.broadcast_matmul(&we.t()?)?.reshape((b, n, n, HIDDEN))?;
    // u[b, i, j] = A h_i + B h_j + C e_ij + bias
    let u =
        a.unsqueeze(2)?.broadcast_add(&bj.unsqueeze(1)?)?.broadcast_add(&ce)?.broadcast_add(&w[5])?.relu()?;
    let z = u
        .reshape((b, n * n, HIDDEN))?
        .broadcast_matmul(&w[6].t()?)?
        .reshape((b, n, n))?
        .broadcast_add(&w[7])?;
    (&z + z.transpose(1, 2)?)? * 0.5
}

/// Mean binary cross-entropy with logits over the masked entries (numerically stable form).
fn masked_bce(z: &Tensor, y: &Tensor, mask: &Tensor, count: f64) -> candle_core::Result<Tensor> {
    let softplus = (z.abs()?.neg()?.exp()? + 1.0)?.log()?;
    let l = ((z.relu()? - (z * y)?)? + softplus)?;
    (l * mask)?.sum_all()? / count
}

/// Stacks graphs (padded to their largest) into the forward pass's inputs on `dev`.
fn stack(graphs: &[&GraphInputs], dev: &Device) -> candle_core::Result<(Tensor, Tensor, Tensor, usize)> {
    let n = graphs.iter().map(|g| g.len()).max().unwrap_or(0).max(1);
    let b = graphs.len();
    let mut x = vec![0.0f32; b * n * NODE_FEATURES];
    let mut agg = vec![0.0f32; b * n * n];
    let mut e = vec![0.0f32; b * n * n * EDGE_FEATURES];
    for (k, g) in graphs.iter().enumerate() {
        for (i, node) in g.nodes().iter().enumerate() {
            let o = (k * n + i) * NODE_FEATURES;
            x[o..o + NODE_FEATURES].copy_from_slice(node);
            for j in 0..g.len() {
                let o = (k * n + i) * n + j;
                agg[o] = g.aggregation(i, j);
                e[o * EDGE_FEATURES..(o + 1) * EDGE_FEATURES].copy_from_slice(g.edge(i, j));
            }
        }
    }
    Ok((
        Tensor::from_vec(x, (b, n, NODE_FEATURES), dev)?,
        Tensor::from_vec(agg, (b, n, n), dev)?,
        Tensor::from_vec(e, (b, n, n, EDGE_FEATURES), dev)?,
        n,
    ))
}

/// The candle forward pass of one member on `graphs`: for each graph, its `len() x len()` matrix of
/// link probabilities, row-major (the diagonal is meaningless). Used to check the onboard inference.
pub fn forward_probabilities(w: &MemberWeights, graphs: &[&GraphInputs]) -> anyhow::Result<Vec<Vec<f32>>> {
    let dev = Device::Cpu;
    let (x, agg, e, _) = stack(graphs, &dev)?;
    let z = forward_logits(&tensors_of(w, &dev)?, &x, &agg, &e)?;
    let p = candle_nn::ops::sigmoid(&z)?.to_vec3::<f32>()?;
    Ok(graphs
        .iter()
        .zip(p)
        .map(|(g, rows)| {
            let m = g.len();
            rows.into_iter().take(m).flat_map(|r| r.into_iter().take(m)).collect::<Vec<f32>>()
        })
        .collect())
}

/// The short git commit of the working tree, or "unknown".
pub fn git_commit() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_owned())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".to_owned())
}

/// The licence note a model trained on `dataset` must carry, if any.
pub fn licence_note(dataset: &str) -> Option<&'static str> {
    let d = dataset.to_ascii_lowercase();
    if d.contains("salsa") {
        Some("derived from SALSA (Alameda-Pineda et al. 2015), CC BY-NC-SA 3.0")
    } else if d.contains("cocktail") {
        Some("derived from CocktailParty (Zen et al. 2010), research use only")
    } else {
        None
    }
}

/// Every licence note a model trained on `datasets` must carry (sets joined by ` + `, as
/// leave-one-venue-out names its training sets), `; `-separated, if any.
pub fn licence_notes(datasets: &str) -> Option<String> {
    let mut notes: Vec<&str> = Vec::new();
    for set in datasets.split(" + ") {
        let name = set.trim().to_ascii_lowercase();
        // `synth` is Cristani et al.'s set; `synthetic:...` is our own generator (no licence).
        let note = if name == "synth" || name.starts_with("synth (") {
            Some("derived from Synth (Cristani et al. 2011), research use, cite the paper")
        } else {
            licence_note(&name)
        };
        if let Some(n) = note.filter(|n| !notes.contains(n)) {
            notes.push(n);
        }
    }
    (!notes.is_empty()).then(|| notes.join("; "))
}

/// Trains GROWL (`ensemble` 1) or a k-fold ensemble (iGROWL: 5) on annotated frames.
pub fn train_growl(
    frames: &[&AnnotatedFrame],
    opts: &GrowlTrainOptions,
    progress: bool,
) -> anyhow::Result<TrainedGrowl> {
    ensure!(!frames.is_empty(), "no training frames");
    ensure!((1..=MAX_MEMBERS).contains(&opts.ensemble), "ensemble size must be 1 to {MAX_MEMBERS}");
    ensure!(opts.ensemble == 1 || frames.len() >= opts.ensemble, "fewer frames than folds");
    ensure!(opts.batch_frames >= 1, "batch_frames must be at least 1");
    ensure!(opts.lr.is_finite() && opts.lr > 0.0, "learning rate must be positive");
    ensure!(opts.augment_scale.is_finite() && opts.augment_scale >= 1.0, "augment_scale must be at least 1");
    ensure!(
        opts.augment_scale == 1.0 || opts.spec.aggregator == Aggregator::Mean,
        "scale augmentation needs the mean aggregator (Gaussian weights depend on metres)"
    );
    if let Some(p) = frames.iter().flat_map(|f| f.people.iter()).find(|p: &&Person| !p.is_finite()) {
        anyhow::bail!("training data has a non-finite person (id {})", p.id);
    }
    let start = Instant::now();
    let dev = Device::Cpu;
    let prep = prepare(frames, &opts.spec, opts.negative_injection, opts.truth_messages)?;
    let n = prep.n;
    let x_all = Tensor::from_slice(&prep.x, (prep.frames, n, NODE_FEATURES), &dev)?;
    let agg_all = Tensor::from_slice(&prep.agg, (prep.frames, n, n), &dev)?;
    let e_all = Tensor::from_slice(&prep.edges, (prep.frames, n, n, EDGE_FEATURES), &dev)?;
    let y_all = Tensor::from_slice(&prep.labels, (prep.frames, n, n), &dev)?;

    // Folds: a seeded shuffle dealt round-robin.
    let mut order: Vec<usize> = (0..prep.frames).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(opts.seed));
    let fold_of: Vec<usize> = {
        let mut f = vec![0; prep.frames];
        for (pos, &k) in order.iter().enumerate() {
            f[k] = pos % opts.ensemble;
        }
        f
    };

    let bar = progress.then(|| {
        let b = indicatif::ProgressBar::new((opts.ensemble * opts.epochs) as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} epochs {elapsed_precise} eta {eta} {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });

    let mut members = Vec::with_capacity(opts.ensemble);
    let mut history = Vec::with_capacity(opts.ensemble);
    let mut samples = Vec::with_capacity(opts.ensemble);
    for m in 0..opts.ensemble {
        let mut rng = ChaCha8Rng::seed_from_u64(
            opts.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(m as u64 + 1),
        );
        let mine: Vec<usize> = (0..prep.frames).filter(|&k| opts.ensemble == 1 || fold_of[k] != m).collect();
        let (mask, counts) = downsample(&prep, &mine, opts.downsample, &mut rng);
        ensure!(
            counts.positive + counts.negative > counts.dropped,
            "member {m} has no training samples (no pairs in its frames)"
        );
        samples.push(counts);
        let mask_all = Tensor::from_slice(&mask, (prep.frames, n, n), &dev)?;
        let per_frame: Vec<f64> = (0..prep.frames)
            .map(|k| mask[k * n * n..(k + 1) * n * n].iter().map(|&v| f64::from(v)).sum())
            .collect();

        let init = init_member(&mut rng);
        let vars: Vec<Var> =
            tensors_of(&init, &dev)?.iter().map(Var::from_tensor).collect::<Result<_, _>>()?;
        let params: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
        let mut opt = AdamW::new(
            vars.clone(),
            ParamsAdamW { lr: opts.lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0 },
        )?;
        let mut curve = Vec::with_capacity(opts.epochs);
        let mut frames_m = mine.clone();
        for epoch in 0..opts.epochs {
            frames_m.shuffle(&mut rng);
            let x_epoch = if opts.augment_rotation { rotated(&prep, &mut rng, &dev)? } else { x_all.clone() };
            let e_epoch = if opts.augment_scale > 1.0 {
                scaled_edges(&prep, opts.augment_scale, &mut rng, &dev)?
            } else {
                e_all.clone()
            };
            let (mut total, mut count) = (0.0f64, 0.0f64);
            for batch in frames_m.chunks(opts.batch_frames) {
                let c: f64 = batch.iter().map(|&k| per_frame[k]).sum();
                if c == 0.0 {
                    continue;
                }
                let idx = Tensor::from_vec(
                    batch.iter().map(|&k| k as u32).collect::<Vec<u32>>(),
                    batch.len(),
                    &dev,
                )?;
                let z = forward_logits(
                    &params,
                    &x_epoch.index_select(&idx, 0)?,
                    &agg_all.index_select(&idx, 0)?,
                    &e_epoch.index_select(&idx, 0)?,
                )?;
                let loss =
                    masked_bce(&z, &y_all.index_select(&idx, 0)?, &mask_all.index_select(&idx, 0)?, c)?;
                opt.backward_step(&loss)?;
                total += f64::from(loss.to_scalar::<f32>()?) * c;
                count += c;
            }
            let epoch_loss = if count > 0.0 { total / count } else { f64::NAN };
            ensure!(epoch_loss.is_finite(), "member {m}: loss became {epoch_loss} in epoch {epoch}");
            curve.push(epoch_loss);
            if let Some(b) = &bar {
                b.inc(1);
                b.set_message(format!("member {}/{} loss {epoch_loss:.4}", m + 1, opts.ensemble));
            }
        }
        members.push(weights_of(&params)?);
        history.push(curve);
    }
    if let Some(b) = &bar {
        b.finish();
    }
    let train_seconds = start.elapsed().as_secs_f64();
    let mut trained = TrainedGrowl {
        members,
        loss_history: history,
        samples,
        spec: opts.spec,
        metadata: BTreeMap::new(),
        train_seconds,
    };
    trained.metadata = metadata(&trained, frames.len(), opts);
    Ok(trained)
}

fn metadata(t: &TrainedGrowl, frames: usize, o: &GrowlTrainOptions) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(k.to_owned(), v);
    };
    put("training_dataset", o.data.dataset.clone());
    put("training_frames", frames.to_string());
    put("training_split_fraction", o.data.split_fraction.map_or("none".into(), |f| f.to_string()));
    put("training_split_seed", o.data.split_seed.map_or("none".into(), |s| s.to_string()));
    if let Some(l) = licence_notes(&o.data.dataset) {
        put("licence", l);
    }
    put("epochs", o.epochs.to_string());
    put("lr", o.lr.to_string());
    put("batch_frames", o.batch_frames.to_string());
    put("seed", o.seed.to_string());
    put("ensemble_k", o.ensemble.to_string());
    put("downsample_x", o.downsample.map_or("none".into(), |x| x.to_string()));
    put("negative_injection", o.negative_injection.to_string());
    put(
        "training_message_graph",
        if o.truth_messages || !o.negative_injection { "ground-truth edges" } else { "fully connected" }
            .to_owned(),
    );
    put("augment_rotation", o.augment_rotation.to_string());
    if o.augment_scale != 1.0 {
        put("augment_scale", o.augment_scale.to_string());
    }
    put(
        "samples_directed",
        t.samples
            .iter()
            .map(|s| format!("{}+/{}-/{} dropped", s.positive, s.negative, s.dropped))
            .collect::<Vec<_>>()
            .join("; "),
    );
    put("final_loss", format!("{:.6}", t.final_loss()));
    put(
        "loss_history",
        serde_json::to_string(
            &t.loss_history
                .iter()
                .map(|h| h.iter().map(|l| (l * 1e6).round() / 1e6).collect::<Vec<f64>>())
                .collect::<Vec<_>>(),
        )
        .unwrap_or_default(),
    );
    put(
        "trainer",
        "candle 0.11 CPU; AdamW weight_decay 0 (= Adam), betas 0.9/0.999, eps 1e-8; mean BCE with logits \
         over unordered pairs; PyTorch Linear init from ChaCha8"
            .to_owned(),
    );
    if let Aggregator::Gaussian { sigma_m } = o.spec.aggregator {
        put(
            "aggregator_note",
            format!("non-thesis variant: neighbour mean weighted by exp(-d^2/2/{sigma_m}^2)"),
        );
    }
    put("train_seconds", format!("{:.1}", t.train_seconds));
    put("git_commit", git_commit());
    put("tool", format!("sang-tools {}", env!("CARGO_PKG_VERSION")));
    m
}
