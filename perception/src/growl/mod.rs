//! GROWL and iGROWL group detection (V. Schmuck's thesis, chapter 5): GraphSAGE node embeddings on a
//! fully connected graph of the frame's people, a pairwise link predictor, and groups decoded from the
//! predicted links. This module is the onboard inference side; training lives in `sang-tools`
//! (`train::growl`) and writes the safetensors files [`GrowlModel`] reads.
//!
//! # The method, and every choice the thesis leaves open
//!
//! **Graph** ([`GraphInputs::build`]). One node per person with features `[x', y', cos θ, sin θ]`.
//! Positions are made translation-invariant by subtracting the frame's centroid and scale-invariant by
//! dividing by the frame's RMS distance to that centroid, floored at [`GraphSpec::scale_floor_m`]
//! (default [`DEFAULT_SCALE_FLOOR_M`]). *Inferred:* the thesis says the top-down coordinates are
//! "normalised" without saying how; centroid/RMS keeps features O(1) whatever the room, and the floor
//! keeps a lone pair (or a single person, RMS 0) from being blown up to unit distance. θ is the body
//! orientation by default; [`Orientation::Head`] uses the head where measured (the authors' script used
//! SALSA's head orientation). Orientation enters as (cos, sin) so the wrap at ±π is no discontinuity.
//!
//! **Edge features** (after REFORM, Hedayati et al.; the thesis's section 5.3.1): for each pair, the
//! distance scaled like the positions, the metric distance in metres (*inferred*: scaling alone would
//! make a lone pair 1 m apart look like a pair 5 m apart; keeping metres lets the predictor learn
//! conversational distances), and the effort angle `|wrap(bearing(i->j) - θi)| + |wrap(bearing(j->i) -
//! θj)|` in [0, 2π]: how far both must turn to face each other. Every edge feature is symmetric. The
//! edge features feed the link predictor only, not message passing (the thesis gives GraphSAGE node
//! features only).
//!
//! **Negative injection and message passing.** Training graphs carry every same-group pair as a
//! positive and every other pair as a negative sample, and messages pass over the full, fully connected
//! graph (the thesis traverses "both positive and negative edges"); at test time the graph is fully
//! connected too. *A subtlety the thesis does not address:* its Eq. 5.2 averages over `{v} ∪ N(v)`, and
//! on a fully connected graph that set is the whole graph for every `v`, so every node would get the
//! same embedding and the predictor could not tell pairs apart. We therefore use GraphSAGE's own mean
//! aggregator (Hamilton et al. 2017, Algorithm 1; also DGL's and PyG's `SAGEConv`): `h_v^k = ReLU(W_k ·
//! [h_v^{k-1} ‖ mean_{u ∈ N(v), u ≠ v} h_u^{k-1}] + b_k)`, two hops, embedding size [`EMBED`] = 20
//! (the thesis's tuned size). The empty mean (a frame of one person) is the zero vector. Hamilton's
//! optional L2 normalisation of each layer's output is not applied (the thesis does not mention it, and
//! DGL's and PyG's layers default to none); ReLU follows both layers as in Eq. 5.2. [`Aggregator::Gaussian`]
//! is an optional, non-thesis variant: the mean weighted by `exp(-d²/2σ²)` of the metric distance, so a
//! node hears its physical neighbourhood more than the far side of the room.
//!
//! **Link predictor.** `[h_i ‖ h_j ‖ e_ij]` -> Linear(2·EMBED + 3, [`HIDDEN`]) -> ReLU -> Linear(HIDDEN, 1)
//! (the thesis's "two fully connected layers with a ReLU in-between"; the hidden width equal to the
//! embedding size, as in DGL's link-prediction example, is *inferred*). *Symmetrised:* the logit of a
//! pair is the mean of the logits of (i, j) and (j, i), so the undirected graph gets one answer per pair
//! regardless of node order; p = sigmoid(logit).
//!
//! **Ensembles** (iGROWL is the 5-fold one; up to [`MAX_MEMBERS`]). Each member labels an edge 1 when its
//! p >= 0.5; the ensemble keeps the edge when the mean of those labels, rounded, is 1, with an exact tie
//! (even member counts) rounding to "no edge" (*inferred*: the thesis says "rounding" only).
//!
//! **Decoding** ([`Decoder`]). `Threshold` is the thesis's graph pruning: keep the voted edges, groups
//! are the connected components. `AverageLinkage` (not in the thesis) addresses the failure it reports,
//! two groups joined through one wrongly linked person: average-linkage agglomerative clustering on the
//! dissimilarity `1 - p` (p averaged over members), merging while the average dissimilarity is at most
//! 0.5, so one strong link cannot outvote the weak links between the rest of two groups.
//!
//! # Onboard contract
//! [`GrowlDetector::detect`] allocates nothing: the model's weights and all buffers are made in
//! [`GrowlDetector::new`]. Bad model files and bad input are typed [`GrowlError`]s, never panics.

mod decode;
mod detector;
mod graph;
mod model;

pub use detector::GrowlDetector;
pub use graph::{median_nearest_distance, GraphInputs};
pub use model::{tensor_names, tensor_shape, GrowlModel, MemberWeights, TENSORS};

pub use crate::features::Orientation;
use crate::scene::CapacityExceeded;

/// Node feature count: `[x', y', cos θ, sin θ]`.
pub const NODE_FEATURES: usize = 4;
/// Edge feature count: scaled distance, metric distance, effort angle.
pub const EDGE_FEATURES: usize = 3;
/// GraphSAGE embedding size (the thesis's tuned value). Compile-time so weights are fixed arrays.
pub const EMBED: usize = 20;
/// Hidden width of the link predictor.
pub const HIDDEN: usize = 20;
/// The most ensemble members a model may hold (the thesis tried up to 10 folds).
pub const MAX_MEMBERS: usize = 10;
/// Default floor of the per-frame position scale, metres. Why 0.5: half a conversational distance, so
/// a frame of two people 1 m apart (RMS 0.5 m) is scaled as is, while one person or a pair standing
/// closer keeps metric-sized coordinates instead of being stretched to unit spread.
pub const DEFAULT_SCALE_FLOOR_M: f32 = 0.5;
/// Coordinates beyond this many metres from the origin are refused: nothing onboard sees that far,
/// and squares of much larger values would overflow f32 into infinities.
pub const MAX_ABS_COORD_M: f32 = 1.0e4;
/// The `format` metadata value of a GROWL weights file.
pub const FORMAT: &str = "sang-growl-v1";
/// The scale rule's name in the metadata (positions and the first edge feature over the frame's RMS
/// spread; the second edge feature in metres).
pub const SCALE_RULE: &str = "centroid-rms-floor";
/// The scale rule of [`GraphSpec::spacing_normalised`]: as [`SCALE_RULE`], but the first edge
/// feature is the distance over the frame's median nearest-neighbour distance.
pub const SCALE_RULE_SPACING: &str = "centroid-rms-floor+nn-median-distance";
/// Floor of the median nearest-neighbour distance, metres: below shoulder to shoulder nobody stands,
/// so a smaller median is noise (two people reported at one place) and must not blow distances up.
pub const SPACING_FLOOR_M: f32 = 0.3;

/// How a node averages its neighbours' embeddings.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Aggregator {
    /// GraphSAGE's mean over all other nodes (the faithful default).
    #[default]
    Mean,
    /// Mean weighted by `exp(-d² / (2 σ²))` of the metric distance (an option, not the thesis's).
    Gaussian { sigma_m: f32 },
}

impl Aggregator {
    pub const fn name(self) -> &'static str {
        match self {
            Self::Mean => "mean",
            Self::Gaussian { .. } => "gaussian",
        }
    }
}

/// How a frame becomes a graph. Stored in the model's metadata so training and inference agree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraphSpec {
    pub orientation: Orientation,
    pub aggregator: Aggregator,
    /// Lower bound of the per-frame position scale, metres.
    pub scale_floor_m: f32,
    /// `false` is the thesis's GROWL-O ablation (Table 5.2): position only. The node features' cos/sin
    /// slots and the effort angle are zero. *Inferred:* the thesis drops orientation from "the node
    /// embeddings"; the effort angle is orientation too, so leaving it in would not be position only.
    pub use_orientation: bool,
    /// Not in the thesis (issue 20): the first edge feature is the pair's distance over the frame's
    /// median distance from a person to their nearest neighbour (floored at [`SPACING_FLOOR_M`])
    /// instead of over its RMS spread. The RMS spread grows with the room and the number of people
    /// in it (about 3 m for SALSA's 18, 1.2 m for CocktailParty's 6), so the same pair read as close
    /// in one venue and far in the next; how far apart people stand does not depend on how many
    /// there are. `false` is the thesis's models' rule.
    pub spacing_normalised: bool,
}

impl Default for GraphSpec {
    fn default() -> Self {
        Self {
            orientation: Orientation::Body,
            aggregator: Aggregator::Mean,
            scale_floor_m: DEFAULT_SCALE_FLOOR_M,
            use_orientation: true,
            spacing_normalised: false,
        }
    }
}

impl GraphSpec {
    /// The scale rule's metadata name.
    pub const fn scale_rule(&self) -> &'static str {
        if self.spacing_normalised {
            SCALE_RULE_SPACING
        } else {
            SCALE_RULE
        }
    }
}

/// How groups are read off the predicted links.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Decoder {
    /// The thesis: keep the (voted) edges with p >= 0.5, groups = connected components.
    #[default]
    Threshold,
    /// Average-linkage clustering on `1 - p`, cut at 0.5 (cannot chain two groups through one link).
    AverageLinkage,
}

impl Decoder {
    pub const fn name(self) -> &'static str {
        match self {
            Self::Threshold => "threshold",
            Self::AverageLinkage => "average-linkage",
        }
    }
}

impl core::str::FromStr for Decoder {
    type Err = crate::features::ParseChoiceError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Self::Threshold, Self::AverageLinkage].into_iter().find(|d| d.name() == s).ok_or_else(|| {
            crate::features::ParseChoiceError {
                what: "decoder",
                got: s.to_owned(),
                expected: "threshold, average-linkage",
            }
        })
    }
}

/// Everything that can go wrong loading a GROWL model or running it on a frame.
#[derive(Debug, thiserror::Error)]
pub enum GrowlError {
    #[error("cannot read GROWL model {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("not a safetensors file: {0}")]
    Format(String),
    #[error("GROWL model metadata has no `{0}`")]
    MissingMetadata(&'static str),
    #[error("GROWL model metadata `{key}` = {value:?}: {reason}")]
    BadMetadata { key: &'static str, value: String, reason: String },
    #[error("GROWL model has no tensor `{0}`")]
    MissingTensor(String),
    #[error("GROWL tensor `{name}` has shape {got:?}, expected {expected:?}")]
    WrongShape { name: String, got: Vec<usize>, expected: Vec<usize> },
    #[error("GROWL tensor `{name}` has dtype {got}, expected F32")]
    WrongDtype { name: String, got: String },
    #[error("GROWL tensor `{name}` holds a non-finite value")]
    NonFiniteWeight { name: String },
    #[error("person {index} of the frame has a non-finite coordinate or orientation")]
    NonFiniteInput { index: usize },
    #[error("person {index} of the frame is beyond {MAX_ABS_COORD_M} m from the origin")]
    OutOfRange { index: usize },
    #[error("the ground-truth group list has {got} entries for a frame of {people} people")]
    TruthLength { people: usize, got: usize },
    #[error(transparent)]
    Capacity(#[from] CapacityExceeded),
}

#[cfg(test)]
mod tests;
