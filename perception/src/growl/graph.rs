//! A frame as GROWL's graph: node features, edge features and aggregation weights, in fixed arrays.
//! Training (`sang-tools`) builds its tensors from this same code, so both sides see identical inputs.

use super::{
    Aggregator, GraphSpec, GrowlError, EDGE_FEATURES, MAX_ABS_COORD_M, NODE_FEATURES, SPACING_FLOOR_M,
};
use crate::features::Orientation;
use crate::scene::{wrap_angle, CapacityExceeded, Person, MAX_PEOPLE};

/// The graph of one frame. Large (about 66 KB): build it once ([`GraphInputs::new_boxed`]) and refill it.
#[derive(Debug, Clone)]
pub struct GraphInputs {
    n: usize,
    scale: f32,
    nodes: [[f32; NODE_FEATURES]; MAX_PEOPLE],
    /// `edges[i][j]`, symmetric; the diagonal is zero and unused.
    edges: [[[f32; EDGE_FEATURES]; MAX_PEOPLE]; MAX_PEOPLE],
    /// `agg[v][u]`: weight of u in v's neighbour mean; rows sum to 1 (or are all 0 for a lone node).
    agg: [[f32; MAX_PEOPLE]; MAX_PEOPLE],
}

impl GraphInputs {
    /// An empty graph on the heap (start-up only).
    pub fn new_boxed() -> Box<Self> {
        Box::new(Self {
            n: 0,
            scale: 1.0,
            nodes: [[0.0; NODE_FEATURES]; MAX_PEOPLE],
            edges: [[[0.0; EDGE_FEATURES]; MAX_PEOPLE]; MAX_PEOPLE],
            agg: [[0.0; MAX_PEOPLE]; MAX_PEOPLE],
        })
    }

    /// Fills the graph from `people` without allocating. Fails on non-finite or absurdly far input
    /// and on more than [`MAX_PEOPLE`] people; the graph is left empty then.
    pub fn build(&mut self, people: &[Person], spec: &GraphSpec) -> Result<(), GrowlError> {
        self.n = 0;
        let n = people.len();
        if n > MAX_PEOPLE {
            return Err(CapacityExceeded { capacity: MAX_PEOPLE }.into());
        }
        let mut theta = [0.0f32; MAX_PEOPLE];
        for (index, p) in people.iter().enumerate() {
            if !p.is_finite() {
                return Err(GrowlError::NonFiniteInput { index });
            }
            if p.x.abs() > MAX_ABS_COORD_M || p.y.abs() > MAX_ABS_COORD_M {
                return Err(GrowlError::OutOfRange { index });
            }
            theta[index] = match spec.orientation {
                Orientation::Head if p.has_head() => p.theta_head,
                _ => p.theta,
            };
        }
        if n == 0 {
            return Ok(());
        }

        let inv_n = 1.0 / n as f32;
        let cx = people.iter().map(|p| p.x).sum::<f32>() * inv_n;
        let cy = people.iter().map(|p| p.y).sum::<f32>() * inv_n;
        let ms =
            people.iter().map(|p| (p.x - cx) * (p.x - cx) + (p.y - cy) * (p.y - cy)).sum::<f32>() * inv_n;
        // `max` also maps a (theoretically impossible) NaN to the floor.
        let scale = ms.sqrt().max(spec.scale_floor_m.max(f32::MIN_POSITIVE));
        self.scale = scale;

        // The first edge feature's divisor: the frame's RMS spread (the thesis's models), or how far
        // apart its people stand, which does not grow with the number of people in the room.
        let spacing = if spec.spacing_normalised { median_nearest_distance(people) } else { scale };
        let o = if spec.use_orientation { 1.0 } else { 0.0 };
        for (i, p) in people.iter().enumerate() {
            self.nodes[i] = [(p.x - cx) / scale, (p.y - cy) / scale, o * theta[i].cos(), o * theta[i].sin()];
            self.edges[i][i] = [0.0; EDGE_FEATURES];
            for j in (i + 1)..n {
                let q = &people[j];
                let (dx, dy) = (q.x - p.x, q.y - p.y);
                let d = (dx * dx + dy * dy).sqrt();
                // Bearings are computed separately rather than as b_ij ± π so each is exact atan2 output.
                let bij = dy.atan2(dx);
                let bji = (-dy).atan2(-dx);
                let effort = wrap_angle(bij - theta[i]).abs() + wrap_angle(bji - theta[j]).abs();
                let e = [d / spacing, d, o * effort];
                self.edges[i][j] = e;
                self.edges[j][i] = e;
            }
        }

        match spec.aggregator {
            Aggregator::Mean => {
                let w = if n > 1 { 1.0 / (n - 1) as f32 } else { 0.0 };
                for v in 0..n {
                    for u in 0..n {
                        self.agg[v][u] = if u == v { 0.0 } else { w };
                    }
                }
            }
            Aggregator::Gaussian { sigma_m } => {
                let k = -0.5 / (sigma_m * sigma_m).max(f32::MIN_POSITIVE);
                for v in 0..n {
                    let mut total = 0.0f32;
                    for u in 0..n {
                        let d = self.edges[v][u][1];
                        let w = if u == v { 0.0 } else { (k * d * d).exp() };
                        self.agg[v][u] = w;
                        total += w;
                    }
                    // Everyone beyond ~13σ underflows: that node hears nobody, like a lone person.
                    let inv = if total > 0.0 { 1.0 / total } else { 0.0 };
                    for u in 0..n {
                        self.agg[v][u] *= inv;
                    }
                }
            }
        }
        self.n = n;
        Ok(())
    }

    /// Replaces the aggregation weights by the mean over the neighbours `linked(v, u)` allows (none:
    /// the zero row of a lone node). Evaluation only: with `linked` = "same ground-truth group" this is
    /// the test graph of the authors' published script, which leaks the answer into the embeddings
    /// (`sang eval groups --protocol thesis-code`). Allocation-free.
    pub fn restrict_messages(&mut self, mut linked: impl FnMut(usize, usize) -> bool) {
        let n = self.n;
        for v in 0..n {
            let mut count = 0usize;
            for u in 0..n {
                let on = u != v && linked(v, u);
                self.agg[v][u] = if on { 1.0 } else { 0.0 };
                count += usize::from(on);
            }
            let w = if count > 0 { 1.0 / count as f32 } else { 0.0 };
            for u in 0..n {
                self.agg[v][u] *= w;
            }
        }
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The position scale this frame was divided by, metres.
    pub fn scale(&self) -> f32 {
        self.scale
    }

    /// Node features of the first `len()` nodes.
    pub fn nodes(&self) -> &[[f32; NODE_FEATURES]] {
        &self.nodes[..self.n]
    }

    /// Edge features of the pair (i, j) (zero for i == j). Indices past `len()` read stale values.
    pub fn edge(&self, i: usize, j: usize) -> &[f32; EDGE_FEATURES] {
        &self.edges[i][j]
    }

    /// Weight of node u in node v's neighbour mean.
    pub fn aggregation(&self, v: usize, u: usize) -> f32 {
        self.agg[v][u]
    }

    pub(super) fn agg_row(&self, v: usize) -> &[f32; MAX_PEOPLE] {
        &self.agg[v]
    }

    pub(super) fn node_array(&self) -> &[[f32; NODE_FEATURES]; MAX_PEOPLE] {
        &self.nodes
    }
}

/// The median over people of the distance to their nearest neighbour, floored at
/// [`SPACING_FLOOR_M`] (and the floor itself for fewer than two people): how far apart the people
/// of a frame stand, robust to a few people alone. Allocation-free: the distances sit in a stack
/// array, sorted in place. Non-finite positions give the floor; more than [`MAX_PEOPLE`] people,
/// the first `MAX_PEOPLE`.
pub fn median_nearest_distance(people: &[Person]) -> f32 {
    let people = &people[..people.len().min(MAX_PEOPLE)];
    let n = people.len();
    if n < 2 || people.iter().any(|p| !p.is_finite()) {
        return SPACING_FLOOR_M;
    }
    let mut nearest = [f32::INFINITY; MAX_PEOPLE];
    for i in 0..n {
        for j in (i + 1)..n {
            let d = (people[j].x - people[i].x).hypot(people[j].y - people[i].y);
            nearest[i] = nearest[i].min(d);
            nearest[j] = nearest[j].min(d);
        }
    }
    let nearest = &mut nearest[..n];
    nearest.sort_unstable_by(f32::total_cmp);
    let median = if n % 2 == 1 { nearest[n / 2] } else { 0.5 * (nearest[n / 2 - 1] + nearest[n / 2]) };
    median.max(SPACING_FLOOR_M)
}
