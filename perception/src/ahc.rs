//! Agglomerative hierarchical clustering (AHC) group detection, after Japar et al. and V. Schmuck's
//! thesis (section 4.1-4.2): build a dendrogram of the people's feature vectors with one of seven
//! linkages, then choose the number of groups K by the Calinski-Harabasz score (highest; the thesis's
//! choice), the Davies-Bouldin criterion (lowest; Japar et al.) or a fixed distance cut.
//!
//! The dendrogram is scipy's: `scipy.cluster.hierarchy.linkage(X, method)` on Euclidean distances, with
//! the same algorithms so that ties break the same way (nearest-neighbour chain for average, complete,
//! weighted and ward; minimum spanning tree for single; Müllner's generic algorithm with a per-row
//! nearest-neighbour cache and a heap for centroid and median), the same Lance-Williams formulas (ward,
//! centroid and median on Euclidean, not squared, distances, as scipy writes them), the same stable sort
//! by height and relabelling for the monotone linkages. All of it runs in O(N^2) time on buffers made
//! once in the constructors: nothing allocates per call.
//!
//! **Choosing K.** CH and DB are undefined at K = 1 and K = N, so every K in 2..=N-1 is scored and the
//! best wins, ties going to the smaller K. Consequently a scored selection never answers "everyone in one
//! group" or "everyone alone" when N >= 3 (as in the thesis). For N <= 2 no K is admissible; the detector
//! then cuts the dendrogram at [`AhcConfig::fallback_cut`] instead (see [`DEFAULT_FALLBACK_CUT_M`]).

use core::fmt;
use core::str::FromStr;

use crate::features::{FeatureError, FeatureMatrix, Orientation, ParseChoiceError, TopDownFeatures};
use crate::scene::{CapacityExceeded, Frame, Grouping, MAX_PEOPLE};

/// Fallback distance cut for frames of two people under a scored selection: two people are one group
/// when their feature distance is at most 1.5 m. Why 1.5: conversational pairs stand within Hall's
/// personal distance (at most 1.2 m) and SALSA / Cocktail Party pairs are mostly 0.8-1.3 m apart; 0.3 m
/// of slack absorbs tracking noise while staying below the 2 m or so at which people merely share a room.
/// With o-space features a face-to-face pair is much closer than 1.5 m and a back-to-back pair much
/// farther, so the same figure works for all three top-down feature sets.
pub const DEFAULT_FALLBACK_CUT_M: f64 = 1.5;

/// Absolute tolerance under which scikit-learn's `davies_bouldin_score` treats spreads and centroid
/// distances as zero (`np.allclose(.., 0)` with its default `atol`).
const DB_ZERO_TOL: f64 = 1e-8;

/// How the distance between two clusters is defined (scipy's method names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Linkage {
    /// Mean distance between members (UPGMA).
    #[default]
    Average,
    /// Distance between centroids.
    Centroid,
    /// Largest distance between members.
    Complete,
    /// Distance between the midpoints of the merged clusters (WPGMC).
    Median,
    /// Smallest distance between members.
    Single,
    /// Increase of the within-cluster sum of squares (as scipy scales it).
    Ward,
    /// Mean of the two merged clusters' distances (WPGMA).
    Weighted,
}

impl Linkage {
    pub const ALL: [Linkage; 7] = [
        Self::Average,
        Self::Centroid,
        Self::Complete,
        Self::Median,
        Self::Single,
        Self::Ward,
        Self::Weighted,
    ];

    /// scipy's name for the method.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Average => "average",
            Self::Centroid => "centroid",
            Self::Complete => "complete",
            Self::Median => "median",
            Self::Single => "single",
            Self::Ward => "ward",
            Self::Weighted => "weighted",
        }
    }

    /// Merge heights never decrease (true for all but centroid and median), so the merge list is
    /// sorted by height and a distance cut is a prefix of it.
    pub const fn is_monotone(self) -> bool {
        !matches!(self, Self::Centroid | Self::Median)
    }

    /// Lance-Williams update: distance from cluster i to the merge of x and y, written exactly as
    /// scipy's `_hierarchy_distance_update.pxi` so results agree to the last bit where scipy's are exact.
    /// The square roots are of values that are non-negative in exact arithmetic; rounding can push one a
    /// hair below zero (coincident clusters), where scipy would give NaN, so it is clamped at zero.
    fn update(self, d_xi: f64, d_yi: f64, d_xy: f64, size_x: usize, size_y: usize, size_i: usize) -> f64 {
        let (sx, sy, si) = (size_x as f64, size_y as f64, size_i as f64);
        match self {
            Self::Single => {
                if d_yi < d_xi {
                    d_yi
                } else {
                    d_xi
                }
            }
            Self::Complete => {
                if d_yi > d_xi {
                    d_yi
                } else {
                    d_xi
                }
            }
            Self::Average => (sx * d_xi + sy * d_yi) / ((size_x + size_y) as f64),
            Self::Weighted => 0.5 * (d_xi + d_yi),
            Self::Centroid => {
                let sxy = (size_x + size_y) as f64;
                let v = ((sx * d_xi * d_xi) + (sy * d_yi * d_yi))
                    - ((size_x * size_y) as f64 * d_xy * d_xy) / sxy;
                (v / sxy).max(0.0).sqrt()
            }
            Self::Median => (0.5 * (d_xi * d_xi + d_yi * d_yi) - 0.25 * d_xy * d_xy).max(0.0).sqrt(),
            Self::Ward => {
                let t = 1.0 / ((size_x + size_y + size_i) as f64);
                let v = ((size_i + size_x) as f64 * t * d_xi * d_xi)
                    + ((size_i + size_y) as f64 * t * d_yi * d_yi)
                    - (si * t * d_xy * d_xy);
                v.max(0.0).sqrt()
            }
        }
    }
}

impl fmt::Display for Linkage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Linkage {
    type Err = ParseChoiceError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|l| l.name() == s).ok_or_else(|| ParseChoiceError {
            what: "linkage",
            got: s.to_owned(),
            expected: "average, centroid, complete, median, single, ward, weighted",
        })
    }
}

/// How the number of groups is chosen from the dendrogram.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Selection {
    /// Highest Calinski-Harabasz score over K in 2..=N-1 (`ch`).
    #[default]
    CalinskiHarabasz,
    /// Lowest Davies-Bouldin criterion over K in 2..=N-1 (`db`).
    DaviesBouldin,
    /// scipy `fcluster(Z, D, criterion='distance')` (`cut=D`), D in feature units (metres top-down).
    Cut(f64),
}

impl Selection {
    /// Chooses K by a score (and so needs the fallback for N <= 2).
    pub const fn is_scored(self) -> bool {
        !matches!(self, Self::Cut(_))
    }
}

impl fmt::Display for Selection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::CalinskiHarabasz => f.write_str("ch"),
            Self::DaviesBouldin => f.write_str("db"),
            Self::Cut(d) => write!(f, "cut={d}"),
        }
    }
}

impl FromStr for Selection {
    type Err = ParseChoiceError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let parsed = match s {
            "ch" => Some(Self::CalinskiHarabasz),
            "db" => Some(Self::DaviesBouldin),
            _ => s
                .strip_prefix("cut=")
                .and_then(|d| d.trim().parse::<f64>().ok())
                .filter(|d| *d >= 0.0) // rejects NaN too
                .map(Self::Cut),
        };
        parsed.ok_or_else(|| ParseChoiceError {
            what: "selection",
            got: s.to_owned(),
            expected: "ch, db, cut=D (D >= 0)",
        })
    }
}

/// Everything an [`AhcDetector`] needs to know, fixed at construction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AhcConfig {
    pub linkage: Linkage,
    pub selection: Selection,
    pub features: TopDownFeatures,
    /// Which orientation places the o-space centre (OSpace and Both only).
    pub orientation: Orientation,
    /// Distance from a person to their o-space centre, metres (OSpace and Both only).
    pub stride: f64,
    /// Min-max normalise each feature column over the frame's people.
    pub normalise: bool,
    /// Distance cut used by a scored selection when N <= 2 (no admissible K), in un-normalised feature
    /// units: metres top-down. Normalisation is skipped for such frames, because min-max scaling of two
    /// points sends every column to {0, 1} and so erases the distance the cut should look at.
    pub fallback_cut: f64,
}

impl AhcConfig {
    /// The thesis's configuration: average linkage, K by the highest Calinski-Harabasz score, positions
    /// only, not normalised. The stride (0.6 m) only matters for o-space features.
    pub const fn thesis() -> Self {
        Self {
            linkage: Linkage::Average,
            selection: Selection::CalinskiHarabasz,
            features: TopDownFeatures::Position,
            orientation: Orientation::Body,
            stride: 0.6,
            normalise: false,
            fallback_cut: DEFAULT_FALLBACK_CUT_M,
        }
    }

    /// The shipped default: the configuration that `sang eval groups --tune-on
    /// salsa-ps,salsa-cpp,cocktail-party,synth` chose on the four training splits (seed 0, 60 %), each
    /// set weighted equally: o-space centres 0.6 m ahead of each body, centroid linkage, cut at 1.0 m.
    /// No test frame was looked at; docs/groups.md, "Group detection: AHC", has the scores and the command.
    pub const fn tuned() -> Self {
        Self {
            linkage: Linkage::Centroid,
            selection: Selection::Cut(1.0),
            features: TopDownFeatures::OSpace,
            orientation: Orientation::Body,
            stride: 0.6,
            normalise: false,
            fallback_cut: DEFAULT_FALLBACK_CUT_M,
        }
    }

    fn validate(&self) -> Result<(), AhcError> {
        if !self.stride.is_finite() || self.stride < 0.0 {
            return Err(AhcError::InvalidConfig("stride must be finite and >= 0"));
        }
        if self.fallback_cut.is_nan() || self.fallback_cut < 0.0 {
            return Err(AhcError::InvalidConfig("fallback_cut must be >= 0 (and not NaN)"));
        }
        if let Selection::Cut(d) = self.selection {
            if d.is_nan() || d < 0.0 {
                return Err(AhcError::InvalidConfig("cut distance must be >= 0 (and not NaN)"));
            }
        }
        Ok(())
    }
}

impl Default for AhcConfig {
    /// [`AhcConfig::tuned`]; the thesis's own rule is [`AhcConfig::thesis`] (`--thesis`).
    fn default() -> Self {
        Self::tuned()
    }
}

/// Why AHC could not group a frame.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum AhcError {
    #[error("bad features: {0}")]
    Features(#[from] FeatureError),
    #[error("invalid AHC configuration: {0}")]
    InvalidConfig(&'static str),
    #[error("cannot cut {n} points into {k} clusters")]
    InvalidClusterCount { k: usize, n: usize },
    #[error(transparent)]
    Capacity(#[from] CapacityExceeded),
}

/// Why a clustering score is undefined for the given labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ScoreError {
    #[error("{labels} labels for {rows} feature rows")]
    LengthMismatch { labels: usize, rows: usize },
    #[error("number of labels is {labels}; valid values are 2 to n_samples - 1 = {} (inclusive)", .samples.saturating_sub(1))]
    InvalidLabelCount { labels: usize, samples: usize },
}

/// One step of the dendrogram, in scipy's linkage-matrix convention: ids below N are points, id N + i is
/// the cluster made by merge i; `left < right`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Merge {
    pub left: usize,
    pub right: usize,
    pub height: f64,
    /// Points in the merged cluster.
    pub size: usize,
}

/// The N - 1 merges of up to [`MAX_PEOPLE`] points, and the distance matrix the algorithms work on.
pub struct Dendrogram {
    n: usize,
    linkage: Linkage,
    merges: [Merge; MAX_PEOPLE - 1],
    /// Symmetric cluster distance matrix, overwritten by the Lance-Williams updates (32 KiB, boxed once).
    d: Box<[[f64; MAX_PEOPLE]; MAX_PEOPLE]>,
}

impl fmt::Debug for Dendrogram {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Dendrogram")
            .field("n", &self.n)
            .field("linkage", &self.linkage)
            .field("merges", &self.merges())
            .finish()
    }
}

impl Default for Dendrogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Dendrogram {
    /// Allocates the distance matrix; every later call works in place.
    pub fn new() -> Self {
        Self {
            n: 0,
            linkage: Linkage::Average,
            merges: [Merge::default(); MAX_PEOPLE - 1],
            d: Box::new([[0.0; MAX_PEOPLE]; MAX_PEOPLE]),
        }
    }

    /// Number of points clustered by the last [`build`](Self::build).
    pub fn points(&self) -> usize {
        self.n
    }

    pub fn linkage(&self) -> Linkage {
        self.linkage
    }

    /// The merges, `points() - 1` of them (none for 0 or 1 point), in scipy's row order.
    pub fn merges(&self) -> &[Merge] {
        &self.merges[..self.n.saturating_sub(1)]
    }

    /// Clusters the rows of `features` (a [`FeatureMatrix`] holds at most [`MAX_PEOPLE`] finite,
    /// bounded rows, so this cannot fail).
    pub fn build(&mut self, features: &FeatureMatrix, linkage: Linkage) {
        let n = features.rows();
        self.n = n;
        self.linkage = linkage;
        if n < 2 {
            return;
        }
        // scipy's pdist: the squared differences summed in column order, then the root.
        for i in 0..n {
            let ri = features.row(i);
            self.d[i][i] = 0.0;
            for j in i + 1..n {
                let mut s = 0.0;
                for (a, b) in ri.iter().zip(features.row(j)) {
                    let t = a - b;
                    s += t * t;
                }
                let v = s.sqrt();
                self.d[i][j] = v;
                self.d[j][i] = v;
            }
        }
        match linkage {
            Linkage::Single => {
                self.mst_single();
                self.sort_and_relabel();
            }
            Linkage::Centroid | Linkage::Median => self.generic(),
            Linkage::Average | Linkage::Complete | Linkage::Weighted | Linkage::Ward => {
                self.nn_chain();
                self.sort_and_relabel();
            }
        }
    }

    /// scipy's `nn_chain`: follow nearest neighbours until two clusters are each other's nearest, merge
    /// them, keep the rest of the chain. Valid for reducible linkages; merges come out unsorted, with
    /// each cluster named by its slot (the larger slot index of a merge keeps the new cluster).
    fn nn_chain(&mut self) {
        let n = self.n;
        let linkage = self.linkage;
        let d = &mut *self.d;
        let mut size = [0usize; MAX_PEOPLE];
        size[..n].fill(1);
        let mut chain = [0usize; MAX_PEOPLE];
        let mut len = 0usize;
        for (i, row) in d.iter_mut().enumerate().take(n) {
            row[i] = f64::INFINITY;
        }
        for k in 0..n - 1 {
            if len == 0 {
                len = 1;
                chain[0] = size[..n].iter().position(|&s| s > 0).unwrap_or(0);
            }
            let (mut x, mut y, mut current);
            let mut restart = false;
            loop {
                x = chain[len - 1];
                if len > 1 {
                    y = chain[len - 2];
                    current = d[x][y];
                } else {
                    // Some other cluster is alive (k < n - 1), so `y` is set below.
                    y = x;
                    current = f64::INFINITY;
                }
                // Dead slots and the diagonal hold +inf, so this is a plain first-minimum scan (the
                // strict `<` keeps scipy's tie rule: the chain's previous element, then the lowest index).
                for (i, &v) in d[x][..n].iter().enumerate() {
                    if v < current {
                        current = v;
                        y = i;
                    }
                }
                if len > 1 && y == chain[len - 2] {
                    break;
                }
                if len >= n {
                    // Only reachable if rounding broke reducibility and the chain cycles (scipy would
                    // overrun its buffer): merge x with its nearest neighbour and start a new chain.
                    restart = true;
                    break;
                }
                chain[len] = y;
                len += 1;
            }
            len = if restart { 0 } else { len - 2 };
            if x > y {
                core::mem::swap(&mut x, &mut y);
            }
            let (nx, ny) = (size[x], size[y]);
            self.merges[k] = Merge { left: x, right: y, height: current, size: nx + ny };
            merge_rows(d, &mut size, n, x, y, current, linkage);
            for row in d.iter_mut().take(n) {
                row[x] = f64::INFINITY;
            }
            d[x][..n].fill(f64::INFINITY);
        }
    }

    /// scipy's `mst_single_linkage` (Prim's algorithm); merges come out unsorted, named by points.
    fn mst_single(&mut self) {
        let n = self.n;
        let d = &*self.d;
        let mut merged = [false; MAX_PEOPLE];
        let mut dist_to_tree = [f64::INFINITY; MAX_PEOPLE];
        let (mut x, mut y) = (0usize, 0usize);
        for k in 0..n - 1 {
            let mut current = f64::INFINITY;
            merged[x] = true;
            for i in 0..n {
                if merged[i] {
                    continue;
                }
                if dist_to_tree[i] > d[x][i] {
                    dist_to_tree[i] = d[x][i];
                }
                if dist_to_tree[i] < current {
                    y = i;
                    current = dist_to_tree[i];
                }
            }
            self.merges[k] = Merge { left: x, right: y, height: current, size: 0 };
            x = y;
        }
    }

    /// Stable sort by height (numpy's mergesort) and scipy's `label`: rename each merge's members to the
    /// ids of the clusters they belong to at that point and fill in the sizes.
    fn sort_and_relabel(&mut self) {
        let n = self.n;
        let m = &mut self.merges[..n - 1];
        for i in 1..m.len() {
            let cur = m[i];
            let mut j = i;
            while j > 0 && m[j - 1].height > cur.height {
                m[j] = m[j - 1];
                j -= 1;
            }
            m[j] = cur;
        }
        let mut parent = [0usize; 2 * MAX_PEOPLE];
        let mut size = [1usize; 2 * MAX_PEOPLE];
        for (i, p) in parent.iter_mut().enumerate().take(2 * n - 1) {
            *p = i;
        }
        let root = |parent: &[usize; 2 * MAX_PEOPLE], mut x: usize| {
            while parent[x] != x {
                x = parent[x];
            }
            x
        };
        for (i, merge) in m.iter_mut().enumerate() {
            let (a, b) = (root(&parent, merge.left), root(&parent, merge.right));
            let next = n + i;
            parent[a] = next;
            parent[b] = next;
            size[next] = size[a] + size[b];
            *merge = Merge { left: a.min(b), right: a.max(b), height: merge.height, size: size[next] };
        }
    }

    /// scipy's `fast_linkage`, Müllner's generic algorithm: each cluster caches a candidate nearest
    /// neighbour among higher-index clusters and a lower bound of its distance, kept in a binary heap;
    /// only stale candidates are rescanned. Merges come out in merge order, already named by cluster ids.
    fn generic(&mut self) {
        let n = self.n;
        let linkage = self.linkage;
        let d = &mut *self.d;
        let mut size = [0usize; MAX_PEOPLE];
        size[..n].fill(1);
        let mut cluster_id = [0usize; MAX_PEOPLE];
        for (i, c) in cluster_id.iter_mut().enumerate() {
            *c = i;
        }
        let mut neighbor = [0usize; MAX_PEOPLE];
        let mut min_dist = [0f64; MAX_PEOPLE];
        let nearest_above = |d: &[[f64; MAX_PEOPLE]; MAX_PEOPLE], size: &[usize; MAX_PEOPLE], x: usize| {
            let mut best: Option<(usize, f64)> = None;
            let mut current = f64::INFINITY;
            for i in x + 1..n {
                if size[i] > 0 && d[x][i] < current {
                    current = d[x][i];
                    best = Some((i, current));
                }
            }
            best
        };
        for x in 0..n - 1 {
            // Every point below n - 1 has a point above it.
            let (y, dist) = nearest_above(d, &size, x).unwrap_or((n - 1, f64::INFINITY));
            neighbor[x] = y;
            min_dist[x] = dist;
        }
        let mut heap = Heap::new(&min_dist[..n - 1]);
        for k in 0..n - 1 {
            let (mut x, mut y, mut dist) = (0usize, 0usize, 0f64);
            // A fixed bound, as in scipy: n - k rescans always suffice.
            for _ in 0..n - k {
                (x, dist) = heap.min();
                y = neighbor[x];
                if dist == d[x][y] {
                    break;
                }
                match nearest_above(d, &size, x) {
                    Some((ny, nd)) => {
                        (y, dist) = (ny, nd);
                        neighbor[x] = y;
                        min_dist[x] = dist;
                        heap.change_value(x, dist);
                    }
                    None => break, // unreachable: a live cluster in the heap has a live one above it
                }
            }
            heap.remove_min();
            let (mut id_x, mut id_y) = (cluster_id[x], cluster_id[y]);
            let (nx, ny) = (size[x], size[y]);
            if id_x > id_y {
                core::mem::swap(&mut id_x, &mut id_y);
            }
            self.merges[k] = Merge { left: id_x, right: id_y, height: dist, size: nx + ny };
            merge_rows(d, &mut size, n, x, y, dist, linkage);
            cluster_id[y] = n + k;
            // Candidates that pointed at the dropped cluster now point at the merged one (a guess that
            // the heap check above corrects when it is wrong).
            for z in 0..x {
                if size[z] > 0 && neighbor[z] == x {
                    neighbor[z] = y;
                }
            }
            for z in 0..y {
                if size[z] == 0 {
                    continue;
                }
                let dz = d[z][y];
                if dz < min_dist[z] {
                    neighbor[z] = y;
                    min_dist[z] = dz;
                    heap.change_value(z, dz);
                }
            }
            if y < n - 1 {
                if let Some((z, dz)) = nearest_above(d, &size, y) {
                    neighbor[y] = z;
                    min_dist[y] = dz;
                    heap.change_value(y, dz);
                }
            }
        }
    }

    /// Flat clustering into `k` clusters: the first N - k merges. `k` must be in 1..=N (0 when N = 0).
    pub fn cut_k(&self, k: usize, out: &mut Grouping) -> Result<(), AhcError> {
        let n = self.n;
        let valid = if n == 0 { k == 0 } else { (1..=n).contains(&k) };
        if !valid {
            return Err(AhcError::InvalidClusterCount { k, n });
        }
        self.flat(|i| i < n - k, out)
    }

    /// Flat clustering by distance, as scipy's `fcluster(Z, distance, criterion='distance')`: a merge is
    /// applied when the largest height in its subtree is at most `distance` (for monotone linkages that
    /// is its own height). A NaN distance applies no merge.
    pub fn cut_distance(&self, distance: f64, out: &mut Grouping) -> Result<(), AhcError> {
        let mut subtree_max = [0f64; MAX_PEOPLE];
        let n = self.n;
        for (i, m) in self.merges().iter().enumerate() {
            let mut h = m.height;
            for c in [m.left, m.right] {
                if c >= n && subtree_max[c - n] > h {
                    h = subtree_max[c - n];
                }
            }
            subtree_max[i] = h;
        }
        self.flat(|i| subtree_max[i] <= distance, out)
    }

    /// Applies the merges `take` selects (a set closed under "children first", which both cuts are).
    fn flat(&self, take: impl Fn(usize) -> bool, out: &mut Grouping) -> Result<(), AhcError> {
        let n = self.n;
        let mut parent = [0usize; 2 * MAX_PEOPLE];
        for (i, p) in parent.iter_mut().enumerate() {
            *p = i;
        }
        for (i, m) in self.merges().iter().enumerate() {
            if take(i) {
                parent[m.left] = n + i;
                parent[m.right] = n + i;
            }
        }
        let mut labels = [0usize; MAX_PEOPLE];
        for (p, l) in labels.iter_mut().enumerate().take(n) {
            // Parents always have larger ids, so this walk ends.
            let mut x = p;
            while parent[x] != x {
                x = parent[x];
            }
            *l = x;
        }
        out.set_from_labels(&labels[..n])?;
        Ok(())
    }
}

/// scipy's binary heap of `fast_linkage` (`_structures.pxi`), replicated so ties pop in the same order.
/// Keys are 0..len, values their current lower bounds.
struct Heap {
    index_by_key: [usize; MAX_PEOPLE],
    key_by_index: [usize; MAX_PEOPLE],
    values: [f64; MAX_PEOPLE],
    size: usize,
}

impl Heap {
    fn new(values: &[f64]) -> Self {
        let size = values.len().min(MAX_PEOPLE);
        let mut h = Self {
            index_by_key: [0; MAX_PEOPLE],
            key_by_index: [0; MAX_PEOPLE],
            values: [0.0; MAX_PEOPLE],
            size,
        };
        for (i, &v) in values.iter().enumerate().take(size) {
            h.index_by_key[i] = i;
            h.key_by_index[i] = i;
            h.values[i] = v;
        }
        for i in (0..size / 2).rev() {
            h.sift_down(i);
        }
        h
    }

    fn min(&self) -> (usize, f64) {
        (self.key_by_index[0], self.values[0])
    }

    fn remove_min(&mut self) {
        if self.size == 0 {
            return;
        }
        self.swap(0, self.size - 1);
        self.size -= 1;
        self.sift_down(0);
    }

    fn change_value(&mut self, key: usize, value: f64) {
        let index = self.index_by_key[key];
        let old = self.values[index];
        self.values[index] = value;
        if value < old {
            self.sift_up(index);
        } else {
            self.sift_down(index);
        }
    }

    fn sift_up(&mut self, mut index: usize) {
        while index > 0 {
            let parent = (index - 1) >> 1;
            if self.values[parent] > self.values[index] {
                self.swap(index, parent);
                index = parent;
            } else {
                break;
            }
        }
    }

    fn sift_down(&mut self, mut index: usize) {
        let mut child = 2 * index + 1;
        while child < self.size {
            if child + 1 < self.size && self.values[child + 1] < self.values[child] {
                child += 1;
            }
            if self.values[index] > self.values[child] {
                self.swap(index, child);
                index = child;
                child = 2 * index + 1;
            } else {
                break;
            }
        }
    }

    fn swap(&mut self, i: usize, j: usize) {
        self.values.swap(i, j);
        let (ki, kj) = (self.key_by_index[i], self.key_by_index[j]);
        self.key_by_index[i] = kj;
        self.key_by_index[j] = ki;
        self.index_by_key[ki] = j;
        self.index_by_key[kj] = i;
    }
}

/// Canonical labels 0..K of `labels` (any integers) and K, or why the score is undefined.
fn canonical_labels<L: Copy + Into<usize>>(
    features: &FeatureMatrix,
    labels: &[L],
    out: &mut [u8; MAX_PEOPLE],
) -> Result<usize, ScoreError> {
    let n = features.rows();
    if labels.len() != n {
        return Err(ScoreError::LengthMismatch { labels: labels.len(), rows: n });
    }
    let mut raw = [0usize; MAX_PEOPLE];
    for (r, &l) in raw.iter_mut().zip(labels) {
        *r = l.into();
    }
    let mut g = Grouping::default();
    // n <= MAX_PEOPLE because a feature matrix holds no more.
    if g.set_from_labels(&raw[..n]).is_err() {
        return Err(ScoreError::LengthMismatch { labels: labels.len(), rows: n });
    }
    let k = g.group_count();
    if k < 2 || k >= n {
        return Err(ScoreError::InvalidLabelCount { labels: k, samples: n });
    }
    out[..n].copy_from_slice(g.labels());
    Ok(k)
}

/// Per-cluster centroids (member rows summed in row order, then divided, as numpy's mean does).
fn centroids(
    features: &FeatureMatrix,
    labels: &[u8],
    k: usize,
    count: &mut [usize; MAX_PEOPLE],
    cent: &mut [[f64; crate::features::MAX_FEATURES]; MAX_PEOPLE],
) {
    let cols = features.cols();
    for c in 0..k {
        count[c] = 0;
        cent[c] = [0.0; crate::features::MAX_FEATURES];
    }
    for (i, &l) in labels.iter().enumerate() {
        let l = usize::from(l);
        count[l] += 1;
        for (s, v) in cent[l][..cols].iter_mut().zip(features.row(i)) {
            *s += v;
        }
    }
    for c in 0..k {
        let m = count[c] as f64;
        for s in &mut cent[c][..cols] {
            *s /= m;
        }
    }
}

fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        let t = x - y;
        s += t * t;
    }
    s
}

/// scikit-learn's `calinski_harabasz_score(features, labels)`: between- over within-cluster dispersion,
/// scaled by (N - K) / (K - 1); 1.0 when every cluster is a single repeated point (zero within-cluster
/// dispersion). Undefined (an error) unless 2 <= K <= N - 1.
pub fn calinski_harabasz<L: Copy + Into<usize>>(
    features: &FeatureMatrix,
    labels: &[L],
) -> Result<f64, ScoreError> {
    let mut lab = [0u8; MAX_PEOPLE];
    let k = canonical_labels(features, labels, &mut lab)?;
    let n = features.rows();
    let lab = &lab[..n];
    let mut count = [0usize; MAX_PEOPLE];
    let mut cent = [[0.0; crate::features::MAX_FEATURES]; MAX_PEOPLE];
    centroids(features, lab, k, &mut count, &mut cent);
    let mean = global_mean(features);
    let cols = features.cols();
    let (mut extra, mut intra) = (0.0, 0.0);
    for c in 0..k {
        extra += count[c] as f64 * sq_dist(&cent[c][..cols], &mean[..cols]);
        for (i, _) in lab.iter().enumerate().filter(|(_, &l)| usize::from(l) == c) {
            intra += sq_dist(features.row(i), &cent[c][..cols]);
        }
    }
    Ok(ch_value(extra, intra, n, k))
}

fn global_mean(features: &FeatureMatrix) -> [f64; crate::features::MAX_FEATURES] {
    let mut mean = [0.0; crate::features::MAX_FEATURES];
    let cols = features.cols();
    for i in 0..features.rows() {
        for (s, v) in mean[..cols].iter_mut().zip(features.row(i)) {
            *s += v;
        }
    }
    let n = features.rows().max(1) as f64;
    for s in &mut mean[..cols] {
        *s /= n;
    }
    mean
}

fn ch_value(extra: f64, intra: f64, n: usize, k: usize) -> f64 {
    if intra == 0.0 {
        1.0
    } else {
        extra * ((n - k) as f64) / (intra * (k as f64 - 1.0))
    }
}

/// scikit-learn's `davies_bouldin_score(features, labels)`: the mean over clusters of the worst
/// (spread_i + spread_j) / centroid distance, spread being the mean distance of members to their
/// centroid; 0.0 when all spreads or all centroid distances are within 1e-8 of zero, and a pair of
/// coincident centroids counts as ratio 0. Undefined (an error) unless 2 <= K <= N - 1.
///
/// Distances are computed directly; scikit-learn expands them as |x|^2 - 2 x.y + |y|^2, whose rounding
/// can differ from these by up to ~1e-6 where a distance is near zero (see tools/python/ahc_reference.py).
pub fn davies_bouldin<L: Copy + Into<usize>>(
    features: &FeatureMatrix,
    labels: &[L],
) -> Result<f64, ScoreError> {
    let mut lab = [0u8; MAX_PEOPLE];
    let k = canonical_labels(features, labels, &mut lab)?;
    let n = features.rows();
    let lab = &lab[..n];
    let cols = features.cols();
    let mut count = [0usize; MAX_PEOPLE];
    let mut cent = [[0.0; crate::features::MAX_FEATURES]; MAX_PEOPLE];
    centroids(features, lab, k, &mut count, &mut cent);
    let mut spread = [0.0; MAX_PEOPLE];
    for (i, &l) in lab.iter().enumerate() {
        let l = usize::from(l);
        spread[l] += sq_dist(features.row(i), &cent[l][..cols]).sqrt();
    }
    for c in 0..k {
        spread[c] /= count[c] as f64;
    }
    if spread[..k].iter().all(|s| s.abs() <= DB_ZERO_TOL) {
        return Ok(0.0);
    }
    let mut any_apart = false;
    let mut total = 0.0;
    for i in 0..k {
        let mut worst = 0.0f64;
        for j in 0..k {
            if i == j {
                continue;
            }
            let cd = sq_dist(&cent[i][..cols], &cent[j][..cols]).sqrt();
            any_apart |= cd > DB_ZERO_TOL;
            let r = if cd == 0.0 { 0.0 } else { (spread[i] + spread[j]) / cd };
            worst = worst.max(r);
        }
        total += worst;
    }
    Ok(if any_apart { total / k as f64 } else { 0.0 })
}

/// What the detector decided on its last call.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Decision {
    /// Nothing was decided yet, or the last call failed.
    #[default]
    Undecided,
    /// 0 or 1 person: everyone alone, nothing to choose.
    Trivial,
    /// K chosen by the configured score, with its value.
    Scored { k: usize, score: f64 },
    /// Configured distance cut.
    Cut { distance: f64 },
    /// Scored selection with N <= 2: the fallback distance cut.
    Fallback { distance: f64 },
}

/// Incremental CH / DB scores of every K along one dendrogram, O(N^2) per dendrogram.
///
/// Walking the merges from K = N down, each merge replaces two clusters by one; only the new cluster's
/// centroid, dispersions and distances to the others are computed (its members summed in row order, as
/// numpy does, so the degenerate cases see the same bits: a cluster of identical points has zero spread
/// exactly when scikit-learn's has). The per-K sums are re-added over the live clusters rather than
/// updated by subtraction, so no rounding drift accumulates.
struct Scorer {
    slot_of_cluster: [u8; 2 * MAX_PEOPLE],
    /// Members of each slot as a linked list in row order (`head`, `next`; `NONE` ends a list).
    head: [u8; MAX_PEOPLE],
    next: [u8; MAX_PEOPLE],
    /// Live slots, unordered, with each slot's position in the list for O(1) removal.
    live: [u8; MAX_PEOPLE],
    live_len: usize,
    live_pos: [u8; MAX_PEOPLE],
    count: [usize; MAX_PEOPLE],
    centroid: [[f64; crate::features::MAX_FEATURES]; MAX_PEOPLE],
    mean: [f64; crate::features::MAX_FEATURES],
    /// CH: count * |centroid - mean|^2 and the within-cluster sum of squares.
    extra: [f64; MAX_PEOPLE],
    intra: [f64; MAX_PEOPLE],
    /// DB: mean member distance to the centroid; worst ratio per row and where it was found.
    spread: [f64; MAX_PEOPLE],
    row_max: [f64; MAX_PEOPLE],
    row_arg: [u8; MAX_PEOPLE],
    /// DB: live clusters with spread > 1e-8 and live pairs with centroid distance > 1e-8.
    spread_apart: usize,
    pairs_apart: usize,
    /// DB: centroid distances between live slots (32 KiB, boxed once).
    cd: Box<[[f64; MAX_PEOPLE]; MAX_PEOPLE]>,
    /// Score of each K of the last run (NaN where not evaluated).
    scores: [f64; MAX_PEOPLE + 1],
}

const NONE: u8 = u8::MAX;

impl Scorer {
    fn new() -> Self {
        Self {
            slot_of_cluster: [0; 2 * MAX_PEOPLE],
            head: [NONE; MAX_PEOPLE],
            next: [NONE; MAX_PEOPLE],
            live: [0; MAX_PEOPLE],
            live_len: 0,
            live_pos: [0; MAX_PEOPLE],
            count: [0; MAX_PEOPLE],
            centroid: [[0.0; crate::features::MAX_FEATURES]; MAX_PEOPLE],
            mean: [0.0; crate::features::MAX_FEATURES],
            extra: [0.0; MAX_PEOPLE],
            intra: [0.0; MAX_PEOPLE],
            spread: [0.0; MAX_PEOPLE],
            row_max: [0.0; MAX_PEOPLE],
            row_arg: [NONE; MAX_PEOPLE],
            spread_apart: 0,
            pairs_apart: 0,
            cd: Box::new([[0.0; MAX_PEOPLE]; MAX_PEOPLE]),
            scores: [f64::NAN; MAX_PEOPLE + 1],
        }
    }

    fn live(&self) -> impl Iterator<Item = usize> + '_ {
        self.live[..self.live_len].iter().map(|&s| usize::from(s))
    }

    fn remove_live(&mut self, slot: usize) {
        let pos = usize::from(self.live_pos[slot]);
        self.live_len -= 1;
        let last = self.live[self.live_len];
        self.live[pos] = last;
        self.live_pos[usize::from(last)] = pos as u8;
    }

    /// Joins the member lists of slots `a` and `b` into slot `into`, keeping row order.
    fn merge_members(&mut self, a: usize, b: usize, into: usize) {
        let (mut pa, mut pb) = (self.head[a], self.head[b]);
        let (mut first, mut tail) = (NONE, NONE);
        while pa != NONE || pb != NONE {
            let p = if pb == NONE || (pa != NONE && pa < pb) {
                let p = pa;
                pa = self.next[usize::from(p)];
                p
            } else {
                let p = pb;
                pb = self.next[usize::from(p)];
                p
            };
            if tail == NONE {
                first = p;
            } else {
                self.next[usize::from(tail)] = p;
            }
            tail = p;
        }
        if tail != NONE {
            self.next[usize::from(tail)] = NONE;
        }
        self.head[into] = first;
    }

    fn ratio(&self, i: usize, j: usize) -> f64 {
        let cd = self.cd[i][j];
        if cd == 0.0 {
            0.0
        } else {
            (self.spread[i] + self.spread[j]) / cd
        }
    }

    fn recompute_row(&mut self, i: usize) {
        let (mut best, mut arg) = (0.0f64, NONE);
        for j in self.live() {
            if j != i {
                let r = self.ratio(i, j);
                if r > best {
                    best = r;
                    arg = j as u8;
                }
            }
        }
        self.row_max[i] = best;
        self.row_arg[i] = arg;
    }

    /// Scores every K in 2..=N-1 of `tree` and returns the best (K, score), ties to the smaller K.
    /// Requires N >= 3.
    fn select(&mut self, features: &FeatureMatrix, tree: &Dendrogram, db: bool) -> (usize, f64) {
        let n = features.rows();
        let cols = features.cols();
        self.scores = [f64::NAN; MAX_PEOPLE + 1];
        self.mean = global_mean(features);
        self.live_len = n;
        for i in 0..n {
            self.slot_of_cluster[i] = i as u8;
            self.head[i] = i as u8;
            self.next[i] = NONE;
            self.live[i] = i as u8;
            self.live_pos[i] = i as u8;
            self.count[i] = 1;
            self.centroid[i][..cols].copy_from_slice(features.row(i));
            self.extra[i] = sq_dist(features.row(i), &self.mean[..cols]);
            self.intra[i] = 0.0;
            self.spread[i] = 0.0;
            self.row_max[i] = 0.0;
            self.row_arg[i] = NONE;
        }
        if db {
            self.spread_apart = 0;
            self.pairs_apart = 0;
            for i in 0..n {
                self.cd[i][i] = 0.0;
                for j in i + 1..n {
                    let v = sq_dist(features.row(i), features.row(j)).sqrt();
                    self.cd[i][j] = v;
                    self.cd[j][i] = v;
                    self.pairs_apart += usize::from(v > DB_ZERO_TOL);
                }
            }
        }
        for (m, merge) in tree.merges().iter().enumerate().take(n.saturating_sub(2)) {
            let (sa, sb) = (
                usize::from(self.slot_of_cluster[merge.left]),
                usize::from(self.slot_of_cluster[merge.right]),
            );
            let (sc, so) = (sa.min(sb), sa.max(sb));
            self.slot_of_cluster[n + m] = sc as u8;
            if db {
                // Retire the two clusters' pairs and spreads before the slot is reused.
                let mut gone = usize::from(self.cd[sa][sb] > DB_ZERO_TOL);
                for j in self.live() {
                    if j != sa && j != sb {
                        gone += usize::from(self.cd[sa][j] > DB_ZERO_TOL);
                        gone += usize::from(self.cd[sb][j] > DB_ZERO_TOL);
                    }
                }
                self.pairs_apart -= gone;
                self.spread_apart -= usize::from(self.spread[sa] > DB_ZERO_TOL);
                self.spread_apart -= usize::from(self.spread[sb] > DB_ZERO_TOL);
            }
            self.remove_live(so);
            self.merge_members(sa, sb, sc);
            self.count[sc] = self.count[sa] + self.count[sb];
            let mut sum = [0.0; crate::features::MAX_FEATURES];
            let mut p = self.head[sc];
            while p != NONE {
                for (s, v) in sum[..cols].iter_mut().zip(features.row(usize::from(p))) {
                    *s += v;
                }
                p = self.next[usize::from(p)];
            }
            let cnt = self.count[sc] as f64;
            for s in &mut sum[..cols] {
                *s /= cnt;
            }
            self.centroid[sc] = sum;
            let c = &sum[..cols];
            let (mut intra, mut spread) = (0.0, 0.0);
            let mut p = self.head[sc];
            while p != NONE {
                let s2 = sq_dist(features.row(usize::from(p)), c);
                intra += s2;
                if db {
                    spread += s2.sqrt();
                }
                p = self.next[usize::from(p)];
            }
            self.intra[sc] = intra;
            self.extra[sc] = cnt * sq_dist(c, &self.mean[..cols]);
            if db {
                self.spread[sc] = spread / cnt;
                self.spread_apart += usize::from(self.spread[sc] > DB_ZERO_TOL);
                for idx in 0..self.live_len {
                    let j = usize::from(self.live[idx]);
                    if j != sc {
                        let v = sq_dist(c, &self.centroid[j][..cols]).sqrt();
                        self.cd[sc][j] = v;
                        self.cd[j][sc] = v;
                        self.pairs_apart += usize::from(v > DB_ZERO_TOL);
                    }
                }
                for idx in 0..self.live_len {
                    let i = usize::from(self.live[idx]);
                    if i == sc {
                        continue;
                    }
                    let arg = usize::from(self.row_arg[i]);
                    if arg == sa || arg == sb {
                        self.recompute_row(i);
                    } else {
                        let r = self.ratio(i, sc);
                        if r > self.row_max[i] {
                            self.row_max[i] = r;
                            self.row_arg[i] = sc as u8;
                        }
                    }
                }
                self.recompute_row(sc);
            }
            let k = n - 1 - m;
            self.scores[k] = if db {
                if self.spread_apart == 0 || self.pairs_apart == 0 {
                    0.0
                } else {
                    self.live().map(|i| self.row_max[i]).sum::<f64>() / k as f64
                }
            } else {
                let (mut extra, mut intra) = (0.0, 0.0);
                for i in self.live() {
                    extra += self.extra[i];
                    intra += self.intra[i];
                }
                ch_value(extra, intra, n, k)
            };
        }
        // Ascending K with a strict comparison: ties go to the smaller K.
        let mut best = (2, self.scores[2]);
        for k in 3..n {
            let s = self.scores[k];
            let better = if db { s < best.1 } else { s > best.1 };
            if better {
                best = (k, s);
            }
        }
        best
    }
}

/// AHC group detection as a stage: built once with its configuration and buffers (two 32 KiB matrices),
/// then called every cycle without allocating.
pub struct AhcDetector {
    config: AhcConfig,
    features: FeatureMatrix,
    dendrogram: Dendrogram,
    scorer: Scorer,
    decision: Decision,
}

impl fmt::Debug for AhcDetector {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("AhcDetector")
            .field("config", &self.config)
            .field("decision", &self.decision)
            .field("dendrogram", &self.dendrogram)
            .finish_non_exhaustive()
    }
}

impl AhcDetector {
    /// Checks the configuration (finite stride, non-negative cut distances) and allocates all buffers.
    pub fn new(config: AhcConfig) -> Result<Self, AhcError> {
        config.validate()?;
        Ok(Self {
            config,
            features: FeatureMatrix::new(),
            dendrogram: Dendrogram::new(),
            scorer: Scorer::new(),
            decision: Decision::Undecided,
        })
    }

    pub fn config(&self) -> &AhcConfig {
        &self.config
    }

    /// Groups the people of `frame` into `out` (`out.labels()[i]` is the group of `frame.people()[i]`).
    /// On error `out` is emptied, so a stale grouping cannot pass for this frame's.
    pub fn detect(&mut self, frame: &Frame, out: &mut Grouping) -> Result<(), AhcError> {
        let c = self.config;
        // The fallback cut is in metres, so frames that take it are not normalised (see AhcConfig).
        let normalise = c.normalise && !(c.selection.is_scored() && frame.len() <= 2);
        let built = self.features.set_top_down(frame, c.features, c.orientation, c.stride, normalise);
        if let Err(e) = built {
            self.decision = Decision::Undecided;
            let _ = out.set_singletons(0);
            return Err(e.into());
        }
        let r = run(&c, &self.features, &mut self.dendrogram, &mut self.scorer, out);
        self.finish(r, out)
    }

    /// Groups the rows of an already built feature matrix (e.g. the thesis's image-space features from
    /// [`FeatureMatrix::set_image`]) with this detector's linkage, selection and fallback cut; the
    /// top-down settings (features, orientation, stride, normalise) do not apply. The fallback cut is in
    /// the units of `features`.
    pub fn cluster_features(&mut self, features: &FeatureMatrix, out: &mut Grouping) -> Result<(), AhcError> {
        let c = self.config;
        let r = run(&c, features, &mut self.dendrogram, &mut self.scorer, out);
        self.finish(r, out)
    }

    fn finish(&mut self, r: Result<Decision, AhcError>, out: &mut Grouping) -> Result<(), AhcError> {
        match r {
            Ok(d) => {
                self.decision = d;
                Ok(())
            }
            Err(e) => {
                self.decision = Decision::Undecided;
                let _ = out.set_singletons(0);
                Err(e)
            }
        }
    }

    /// The features of the last [`detect`](Self::detect).
    pub fn features(&self) -> &FeatureMatrix {
        &self.features
    }

    /// The dendrogram of the last call.
    pub fn dendrogram(&self) -> &Dendrogram {
        &self.dendrogram
    }

    pub fn decision(&self) -> Decision {
        self.decision
    }

    /// The score the last call gave K clusters (CH or DB as configured), when it scored K.
    pub fn score(&self, k: usize) -> Option<f64> {
        match self.decision {
            Decision::Scored { .. } => self.scorer.scores.get(k).copied().filter(|s| !s.is_nan()),
            _ => None,
        }
    }
}

/// Merges cluster slot `x` into slot `y` at `height`: `y` takes the joint size, `x` is retired, and
/// `y`'s distances to every live cluster follow the linkage's Lance-Williams update (shared by the
/// NN-chain and generic algorithms, so both use exactly scipy's formulas).
fn merge_rows(
    d: &mut [[f64; MAX_PEOPLE]; MAX_PEOPLE],
    size: &mut [usize; MAX_PEOPLE],
    n: usize,
    x: usize,
    y: usize,
    height: f64,
    linkage: Linkage,
) {
    let (nx, ny) = (size[x], size[y]);
    size[x] = 0;
    size[y] = nx + ny;
    for z in 0..n {
        let nz = size[z];
        if nz == 0 || z == y {
            continue;
        }
        let v = linkage.update(d[z][x], d[z][y], height, nx, ny, nz);
        d[z][y] = v;
        d[y][z] = v;
    }
}

fn run(
    c: &AhcConfig,
    features: &FeatureMatrix,
    tree: &mut Dendrogram,
    scorer: &mut Scorer,
    out: &mut Grouping,
) -> Result<Decision, AhcError> {
    let n = features.rows();
    tree.build(features, c.linkage);
    if n <= 1 {
        out.set_singletons(n)?;
        return Ok(Decision::Trivial);
    }
    match c.selection {
        Selection::Cut(distance) => {
            tree.cut_distance(distance, out)?;
            Ok(Decision::Cut { distance })
        }
        Selection::CalinskiHarabasz | Selection::DaviesBouldin if n <= 2 => {
            tree.cut_distance(c.fallback_cut, out)?;
            Ok(Decision::Fallback { distance: c.fallback_cut })
        }
        Selection::CalinskiHarabasz | Selection::DaviesBouldin => {
            let db = matches!(c.selection, Selection::DaviesBouldin);
            let (k, score) = scorer.select(features, tree, db);
            tree.cut_k(k, out)?;
            Ok(Decision::Scored { k, score })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Person;

    fn line(xs: &[f64]) -> FeatureMatrix {
        let rows: Vec<[f64; 1]> = xs.iter().map(|&x| [x]).collect();
        FeatureMatrix::from_rows(&rows).unwrap()
    }

    #[test]
    fn names_round_trip() {
        for l in Linkage::ALL {
            assert_eq!(l.to_string().parse::<Linkage>().unwrap(), l);
        }
        assert!("centroids".parse::<Linkage>().is_err());
        for s in [Selection::CalinskiHarabasz, Selection::DaviesBouldin, Selection::Cut(1.25)] {
            assert_eq!(s.to_string().parse::<Selection>().unwrap(), s);
        }
        assert_eq!("cut=2".parse::<Selection>().unwrap(), Selection::Cut(2.0));
        for bad in ["cut=", "cut=-1", "cut=NaN", "CH", "cut 1"] {
            assert!(bad.parse::<Selection>().is_err(), "{bad}");
        }
    }

    #[test]
    fn average_linkage_on_a_line_matches_scipy() {
        // scipy: linkage([[0], [1], [3], [7]], 'average')
        //   [[0, 1, 1, 2], [2, 4, 2.5, 3], [3, 5, 5.666.., 4]]
        let mut t = Dendrogram::new();
        t.build(&line(&[0.0, 1.0, 3.0, 7.0]), Linkage::Average);
        let m = t.merges();
        assert_eq!((m[0].left, m[0].right, m[0].height, m[0].size), (0, 1, 1.0, 2));
        assert_eq!((m[1].left, m[1].right, m[1].height, m[1].size), (2, 4, 2.5, 3));
        assert_eq!((m[2].left, m[2].right, m[2].size), (3, 5, 4));
        assert!((m[2].height - 17.0 / 3.0).abs() < 1e-12);
        let mut g = Grouping::default();
        t.cut_k(2, &mut g).unwrap();
        assert_eq!(g.labels(), &[0, 0, 0, 1]);
        t.cut_distance(1.0, &mut g).unwrap();
        assert_eq!(g.labels(), &[0, 0, 1, 2]);
        assert!(t.cut_k(0, &mut g).is_err() && t.cut_k(5, &mut g).is_err());
    }

    #[test]
    fn scores_reject_undefined_label_counts() {
        let f = line(&[0.0, 1.0, 5.0]);
        assert_eq!(
            calinski_harabasz(&f, &[0usize, 0, 0]),
            Err(ScoreError::InvalidLabelCount { labels: 1, samples: 3 })
        );
        assert!(davies_bouldin(&f, &[0usize, 1, 2]).is_err());
        assert!(matches!(davies_bouldin(&f, &[0usize, 1]), Err(ScoreError::LengthMismatch { .. })));
        // Two identical points and one apart: zero within-cluster dispersion.
        let d = line(&[2.0, 2.0, 9.0]);
        assert_eq!(calinski_harabasz(&d, &[4u8, 4, 1]).unwrap(), 1.0);
        assert_eq!(davies_bouldin(&d, &[4u8, 4, 1]).unwrap(), 0.0);
    }

    #[test]
    fn detector_handles_tiny_frames_and_uses_the_fallback_cut() {
        let mut det = AhcDetector::new(AhcConfig { normalise: true, ..AhcConfig::thesis() }).unwrap();
        let mut g = Grouping::default();
        det.detect(&Frame::new(0.0), &mut g).unwrap();
        assert_eq!((g.len(), det.decision()), (0, Decision::Trivial));
        let one = Frame::from_people(0.0, &[Person::new(1, 0.0, 0.0, 0.0)]).unwrap();
        det.detect(&one, &mut g).unwrap();
        assert_eq!(g.labels(), &[0]);
        let near =
            Frame::from_people(0.0, &[Person::new(1, 0.0, 0.0, 0.0), Person::new(2, 1.0, 0.5, 3.0)]).unwrap();
        det.detect(&near, &mut g).unwrap();
        assert_eq!(g.labels(), &[0, 0]);
        assert_eq!(det.decision(), Decision::Fallback { distance: DEFAULT_FALLBACK_CUT_M });
        let far =
            Frame::from_people(0.0, &[Person::new(1, 0.0, 0.0, 0.0), Person::new(2, 3.0, 0.0, 3.0)]).unwrap();
        det.detect(&far, &mut g).unwrap();
        assert_eq!(g.labels(), &[0, 1]);
    }

    #[test]
    fn detector_finds_obvious_groups_and_reports_bad_input() {
        let people = [
            Person::new(1, 0.0, 0.0, 0.0),
            Person::new(2, 0.8, 0.1, 3.1),
            Person::new(3, 5.0, 5.0, 0.0),
            Person::new(4, 5.7, 5.2, 3.0),
            Person::new(5, 5.3, 5.8, -1.6),
        ];
        let frame = Frame::from_people(0.0, &people).unwrap();
        let mut g = Grouping::default();
        // DB prefers splitting the loose pair (sklearn agrees: 0.062 at K = 3 against 0.117 at K = 2).
        for (selection, want) in [
            (Selection::CalinskiHarabasz, [0, 0, 1, 1, 1]),
            (Selection::Cut(1.5), [0, 0, 1, 1, 1]),
            (Selection::DaviesBouldin, [0, 1, 2, 2, 2]),
        ] {
            let linkages: &[Linkage] =
                if selection == Selection::DaviesBouldin { &[Linkage::Average] } else { &Linkage::ALL };
            for &linkage in linkages {
                let mut det =
                    AhcDetector::new(AhcConfig { linkage, selection, ..AhcConfig::thesis() }).unwrap();
                det.detect(&frame, &mut g).unwrap();
                assert_eq!(g.labels(), &want, "{linkage} {selection}");
            }
        }
        let mut det = AhcDetector::new(AhcConfig::thesis()).unwrap();
        det.detect(&frame, &mut g).unwrap();
        assert!(matches!(det.decision(), Decision::Scored { k: 2, .. }));
        assert!(det.score(2).is_some() && det.score(1).is_none() && det.score(5).is_none());
        let mut bad = frame;
        bad.clear();
        bad.push(Person::new(1, 0.0, f32::INFINITY, 0.0)).unwrap();
        assert!(matches!(
            det.detect(&bad, &mut g),
            Err(AhcError::Features(FeatureError::NonFinitePerson { .. }))
        ));
        assert!(g.is_empty());
        assert!(AhcDetector::new(AhcConfig { stride: f64::NAN, ..AhcConfig::thesis() }).is_err());
        assert!(
            AhcDetector::new(AhcConfig { selection: Selection::Cut(-1.0), ..AhcConfig::thesis() }).is_err()
        );
        assert!(AhcDetector::new(AhcConfig { fallback_cut: f64::NAN, ..AhcConfig::thesis() }).is_err());
    }
}
