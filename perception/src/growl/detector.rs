//! The allocation-free GROWL forward pass and ensemble vote.
//!
//! Weights are re-laid out at construction as `[in][out]` ("transposed") arrays so every layer is a
//! sequence of 20-wide multiply-adds the compiler vectorises; the link predictor's first layer is split
//! into its `h_i`, `h_j` and `e_ij` blocks so the node terms are computed once per node, not per pair.

use super::decode::{average_linkage, connected_components, ClusterScratch};
use super::graph::GraphInputs;
use super::model::{GrowlModel, MemberWeights};
use super::{Aggregator, Decoder, GraphSpec, GrowlError, EDGE_FEATURES, EMBED, HIDDEN, NODE_FEATURES};
use crate::scene::{Frame, Grouping, Person, MAX_PEOPLE};

/// One member in kernel layout.
#[derive(Debug, Clone)]
struct Kernel {
    s1_t: [[f32; EMBED]; 2 * NODE_FEATURES],
    s1_b: [f32; EMBED],
    s2_t: [[f32; EMBED]; 2 * EMBED],
    s2_b: [f32; EMBED],
    pa_t: [[f32; HIDDEN]; EMBED],
    pb_t: [[f32; HIDDEN]; EMBED],
    pe_t: [[f32; HIDDEN]; EDGE_FEATURES],
    p1_b: [f32; HIDDEN],
    p2: [f32; HIDDEN],
    p2_b: f32,
}

impl Kernel {
    fn new(w: &MemberWeights) -> Self {
        let mut k = Kernel {
            s1_t: [[0.0; EMBED]; 2 * NODE_FEATURES],
            s1_b: w.sage1_b,
            s2_t: [[0.0; EMBED]; 2 * EMBED],
            s2_b: w.sage2_b,
            pa_t: [[0.0; HIDDEN]; EMBED],
            pb_t: [[0.0; HIDDEN]; EMBED],
            pe_t: [[0.0; HIDDEN]; EDGE_FEATURES],
            p1_b: w.pred1_b,
            p2: w.pred2_w,
            p2_b: w.pred2_b,
        };
        for o in 0..EMBED {
            for (i, row) in k.s1_t.iter_mut().enumerate() {
                row[o] = w.sage1_w[o][i];
            }
            for (i, row) in k.s2_t.iter_mut().enumerate() {
                row[o] = w.sage2_w[o][i];
            }
        }
        for o in 0..HIDDEN {
            for i in 0..EMBED {
                k.pa_t[i][o] = w.pred1_w[o][i];
                k.pb_t[i][o] = w.pred1_w[o][EMBED + i];
            }
            for e in 0..EDGE_FEATURES {
                k.pe_t[e][o] = w.pred1_w[o][2 * EMBED + e];
            }
        }
        k
    }
}

/// Per-frame working memory, made once.
#[derive(Debug)]
struct Scratch {
    m0: [[f32; NODE_FEATURES]; MAX_PEOPLE],
    h1: [[f32; EMBED]; MAX_PEOPLE],
    m1: [[f32; EMBED]; MAX_PEOPLE],
    h2: [[f32; EMBED]; MAX_PEOPLE],
    /// Predictor's `h_i` block times h, plus its bias.
    a: [[f32; HIDDEN]; MAX_PEOPLE],
    /// Predictor's `h_j` block times h.
    b: [[f32; HIDDEN]; MAX_PEOPLE],
    /// Sum over members of p, upper triangle (i < j).
    prob_sum: [[f32; MAX_PEOPLE]; MAX_PEOPLE],
    /// Members voting "edge" (p >= 0.5), upper triangle.
    votes: [[u8; MAX_PEOPLE]; MAX_PEOPLE],
    cluster: ClusterScratch,
}

/// GROWL (one member) or iGROWL (an ensemble) ready to run: weights and buffers made once.
#[derive(Debug)]
pub struct GrowlDetector {
    kernels: Box<[Kernel]>,
    spec: GraphSpec,
    decoder: Decoder,
    graph: Box<GraphInputs>,
    scratch: Box<Scratch>,
    /// People in the last predicted frame.
    n: usize,
    /// Whether `prob_sum` holds the last frame's probabilities.
    have_probabilities: bool,
}

impl GrowlDetector {
    /// Builds the detector (start-up: this allocates, `detect` does not).
    pub fn new(model: &GrowlModel, decoder: Decoder) -> Self {
        Self {
            kernels: model.members().iter().map(Kernel::new).collect(),
            spec: *model.spec(),
            decoder,
            graph: GraphInputs::new_boxed(),
            scratch: Box::new(Scratch {
                m0: [[0.0; NODE_FEATURES]; MAX_PEOPLE],
                h1: [[0.0; EMBED]; MAX_PEOPLE],
                m1: [[0.0; EMBED]; MAX_PEOPLE],
                h2: [[0.0; EMBED]; MAX_PEOPLE],
                a: [[0.0; HIDDEN]; MAX_PEOPLE],
                b: [[0.0; HIDDEN]; MAX_PEOPLE],
                prob_sum: [[0.0; MAX_PEOPLE]; MAX_PEOPLE],
                votes: [[0; MAX_PEOPLE]; MAX_PEOPLE],
                cluster: ClusterScratch::new(),
            }),
            n: 0,
            have_probabilities: false,
        }
    }

    pub fn decoder(&self) -> Decoder {
        self.decoder
    }

    pub fn set_decoder(&mut self, decoder: Decoder) {
        self.decoder = decoder;
    }

    /// Ensemble size.
    pub fn members(&self) -> usize {
        self.kernels.len()
    }

    pub fn spec(&self) -> &GraphSpec {
        &self.spec
    }

    /// Groups of `frame`'s people into `out`. On error `out` is left unchanged.
    pub fn detect(&mut self, frame: &Frame, out: &mut Grouping) -> Result<(), GrowlError> {
        // The threshold decoder needs only each member's vote, which is the sign of its logit, so it
        // skips the sigmoid (an `exp` per pair and member).
        self.run(frame.people(), self.decoder == Decoder::AverageLinkage, None)?;
        self.decode(out)
    }

    /// [`detect`](Self::detect) with messages passed only between people of the same ground-truth group
    /// (`group_of[i]` is person i's group), the link predictor still scoring every pair: the test graph
    /// of the authors' published script. It leaks ground truth and exists only to reproduce their
    /// numbers (`sang eval groups --protocol thesis-code`); never use it onboard.
    pub fn detect_with_truth_graph(
        &mut self,
        frame: &Frame,
        group_of: &[usize],
        out: &mut Grouping,
    ) -> Result<(), GrowlError> {
        if group_of.len() < frame.people().len() {
            return Err(GrowlError::TruthLength { people: frame.people().len(), got: group_of.len() });
        }
        self.run(frame.people(), self.decoder == Decoder::AverageLinkage, Some(group_of))?;
        self.decode(out)
    }

    fn decode(&mut self, out: &mut Grouping) -> Result<(), GrowlError> {
        let n = self.n;
        let k = self.kernels.len();
        let s = &mut *self.scratch;
        match self.decoder {
            Decoder::Threshold => {
                // Rounded mean of binary labels, ties to "no edge": strictly more than half the members.
                connected_components(n, |i, j| 2 * usize::from(s.votes[i][j]) > k, &mut s.cluster, out)
            }
            Decoder::AverageLinkage => {
                let inv_k = 1.0 / k as f32;
                average_linkage(n, |i, j| 1.0 - s.prob_sum[i][j] * inv_k, &mut s.cluster, out)
            }
        }
    }

    /// Groups `frame`'s people by average-linkage decoding (cut at 0.5, as [`Decoder::AverageLinkage`])
    /// of GROWL's link probability blended with outside pairwise evidence in [0, 1]:
    /// `(1 - weight) p(i, j) + weight evidence(i, j)`, `weight` clamped to [0, 1] (non-finite: 0).
    /// Issue 20 blends in o-space co-membership (`sang eval groups --ospace-blend`): with weight w, a
    /// pair the o-space detector puts together links from p >= (0.5 - w) / (1 - w), any other pair
    /// from p >= 0.5 / (1 - w). Allocation-free; on error `out` is left unchanged.
    pub fn detect_blended(
        &mut self,
        frame: &Frame,
        weight: f32,
        evidence: impl Fn(usize, usize) -> f32,
        out: &mut Grouping,
    ) -> Result<(), GrowlError> {
        self.run(frame.people(), true, None)?;
        let n = self.n;
        let inv_k = 1.0 / self.kernels.len() as f32;
        let w = if weight.is_finite() { weight.clamp(0.0, 1.0) } else { 0.0 };
        let s = &mut *self.scratch;
        average_linkage(
            n,
            |i, j| 1.0 - ((1.0 - w) * s.prob_sum[i][j] * inv_k + w * evidence(i, j).clamp(0.0, 1.0)),
            &mut s.cluster,
            out,
        )
    }

    /// Runs every member on `people`, filling the pairwise probabilities and votes read by
    /// [`probability`](Self::probability) and [`votes`](Self::votes). Allocation-free.
    pub fn predict(&mut self, people: &[Person]) -> Result<(), GrowlError> {
        self.run(people, true, None)
    }

    fn run(
        &mut self,
        people: &[Person],
        probabilities: bool,
        truth: Option<&[usize]>,
    ) -> Result<(), GrowlError> {
        self.n = 0;
        self.have_probabilities = false;
        self.graph.build(people, &self.spec)?;
        if let Some(g) = truth {
            self.graph.restrict_messages(|v, u| g[v] == g[u]);
        }
        let n = self.graph.len();
        let s = &mut *self.scratch;
        for i in 0..n {
            s.prob_sum[i][..n].fill(0.0);
            s.votes[i][..n].fill(0);
        }
        // The O(n) shortcut holds for the plain mean over everyone only.
        let mean = self.spec.aggregator == Aggregator::Mean && truth.is_none();
        for kernel in self.kernels.iter() {
            member_forward(kernel, &self.graph, mean, probabilities, s);
        }
        self.n = n;
        self.have_probabilities = probabilities;
        Ok(())
    }

    /// People in the last predicted frame.
    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Mean over members of the link probability of people i and j of the last frame (1 on the
    /// diagonal). None out of range, and after a `detect` with the threshold decoder, which does not
    /// compute probabilities (use [`predict`](Self::predict)).
    pub fn probability(&self, i: usize, j: usize) -> Option<f32> {
        let (a, b) = (i.min(j), i.max(j));
        if b >= self.n || !self.have_probabilities {
            None
        } else if a == b {
            Some(1.0)
        } else {
            Some(self.scratch.prob_sum[a][b] / self.kernels.len() as f32)
        }
    }

    /// Members whose logit is >= 0 (p >= 0.5) for people i and j (0 out of range or on the diagonal).
    pub fn votes(&self, i: usize, j: usize) -> usize {
        let (a, b) = (i.min(j), i.max(j));
        if b >= self.n || a == b {
            0
        } else {
            usize::from(self.scratch.votes[a][b])
        }
    }

    /// The graph of the last predicted frame.
    pub fn graph(&self) -> &GraphInputs {
        &self.graph
    }
}

#[inline]
fn relu(x: f32) -> f32 {
    if x > 0.0 {
        x
    } else {
        0.0
    }
}

/// `1 / (1 + e^-z)`. e^-z overflows to +inf for very negative z, giving 0, never NaN. (A Cephes-style
/// polynomial `exp` was tried and measured no faster than libm's here.)
#[inline]
fn sigmoid(z: f32) -> f32 {
    1.0 / (1.0 + (-z).exp())
}

/// `out += x * w` over a 20-wide row: the vectorisable kernel of every dense layer here.
#[inline(always)]
fn axpy<const W: usize>(out: &mut [f32; W], x: f32, w: &[f32; W]) {
    for (o, wv) in out.iter_mut().zip(w) {
        *o += x * wv;
    }
}

/// Dot product of `relu(u)` with `w`, summed in four fixed lanes so it vectorises deterministically.
#[inline(always)]
fn relu_dot(u: &[f32; HIDDEN], w: &[f32; HIDDEN]) -> f32 {
    const L: usize = 4;
    let mut lanes = [0.0f32; L];
    let mut k = 0;
    while k + L <= HIDDEN {
        for l in 0..L {
            lanes[l] += relu(u[k + l]) * w[k + l];
        }
        k += L;
    }
    let mut tail = 0.0f32;
    while k < HIDDEN {
        tail += relu(u[k]) * w[k];
        k += 1;
    }
    (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]) + tail
}

/// Every node's neighbour mean of `h` (rows of the aggregation matrix times `h`). For the plain mean
/// the sum of all rows minus the node's own is O(n) instead of O(n²) per feature; the values differ
/// from the matrix product only by float rounding.
fn neighbour_means<const W: usize>(g: &GraphInputs, mean: bool, h: &[[f32; W]], out: &mut [[f32; W]]) {
    let n = h.len();
    if mean {
        let mut total = [0.0f32; W];
        for hu in h {
            axpy(&mut total, 1.0, hu);
        }
        let w = if n > 1 { 1.0 / (n - 1) as f32 } else { 0.0 };
        for (o, hv) in out.iter_mut().zip(h) {
            for ((of, t), x) in o.iter_mut().zip(&total).zip(hv) {
                *of = (t - x) * w;
            }
        }
    } else {
        for (v, o) in out.iter_mut().enumerate() {
            let mut m = [0.0f32; W];
            for (w, hu) in g.agg_row(v).iter().zip(h) {
                axpy(&mut m, *w, hu);
            }
            *o = m;
        }
    }
}

/// One SAGE layer: `out_v = ReLU(b + W_self h_v + W_neigh m_v)` with `w_t` = `[W_self ‖ W_neigh]` transposed.
fn sage_layer<const I: usize>(
    w_t: &[[f32; EMBED]],
    bias: &[f32; EMBED],
    h: &[[f32; I]],
    m: &[[f32; I]],
    out: &mut [[f32; EMBED]],
) {
    let (w_self, w_neigh) = w_t.split_at(I);
    for ((o, hv), mv) in out.iter_mut().zip(h).zip(m) {
        let mut acc = *bias;
        for (xf, w) in hv.iter().zip(w_self) {
            axpy(&mut acc, *xf, w);
        }
        for (xf, w) in mv.iter().zip(w_neigh) {
            axpy(&mut acc, *xf, w);
        }
        *o = acc.map(relu);
    }
}

fn member_forward(kn: &Kernel, g: &GraphInputs, mean: bool, probabilities: bool, s: &mut Scratch) {
    let n = g.len();
    let x = &g.node_array()[..n];

    // Two hops of GraphSAGE.
    neighbour_means(g, mean, x, &mut s.m0[..n]);
    sage_layer(&kn.s1_t, &kn.s1_b, x, &s.m0[..n], &mut s.h1[..n]);
    neighbour_means(g, mean, &s.h1[..n], &mut s.m1[..n]);
    sage_layer(&kn.s2_t, &kn.s2_b, &s.h1[..n], &s.m1[..n], &mut s.h2[..n]);

    // Node terms of the predictor's first layer.
    for ((h, a), b) in s.h2[..n].iter().zip(&mut s.a[..n]).zip(&mut s.b[..n]) {
        *a = kn.p1_b;
        *b = [0.0f32; HIDDEN];
        for ((hf, wa), wb) in h.iter().zip(&kn.pa_t).zip(&kn.pb_t) {
            axpy(a, *hf, wa);
            axpy(b, *hf, wb);
        }
    }
    // Pairs: both directions, logits averaged (the symmetric predictor).
    for i in 0..n {
        let (ai, bi) = (&s.a[i], &s.b[i]);
        for j in (i + 1)..n {
            let mut ce = [0.0f32; HIDDEN];
            for (ef, w) in g.edge(i, j).iter().zip(&kn.pe_t) {
                axpy(&mut ce, *ef, w);
            }
            let (aj, bj) = (&s.a[j], &s.b[j]);
            let mut uij = [0.0f32; HIDDEN];
            let mut uji = [0.0f32; HIDDEN];
            for k in 0..HIDDEN {
                uij[k] = ai[k] + bj[k] + ce[k];
                uji[k] = aj[k] + bi[k] + ce[k];
            }
            let zij = relu_dot(&uij, &kn.p2) + kn.p2_b;
            let zji = relu_dot(&uji, &kn.p2) + kn.p2_b;
            let z = 0.5 * (zij + zji);
            // The vote is p >= 0.5 taken on the logit: sigmoid(z) >= 0.5 exactly when z >= 0 (up to
            // the rounding of sigmoid for |z| < 6e-8, where f32 cannot tell p from 0.5 anyway).
            s.votes[i][j] += u8::from(z >= 0.0);
            if probabilities {
                s.prob_sum[i][j] += sigmoid(z);
            }
        }
    }
}
