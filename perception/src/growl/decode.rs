//! From pairwise links to groups: connected components (the thesis) or average-linkage clustering.
//!
//! The clustering here is deliberately not [`crate::ahc`]: that module clusters feature vectors with
//! Euclidean distances and reproduces scipy's algorithms and tie-breaking on them, while GROWL's input is
//! a precomputed, non-metric dissimilarity (`1 - p`) of at most [`MAX_PEOPLE`] people, for which a
//! direct O(n³) loop over a fixed matrix is simplest and fast enough (tens of microseconds at 64).

use crate::scene::{Grouping, MAX_PEOPLE};

use super::GrowlError;

/// Fixed buffers for both decoders.
#[derive(Debug)]
pub(super) struct ClusterScratch {
    dist: [[f32; MAX_PEOPLE]; MAX_PEOPLE],
    size: [u32; MAX_PEOPLE],
    active: [bool; MAX_PEOPLE],
    labels: [usize; MAX_PEOPLE],
    stack: [u8; MAX_PEOPLE],
}

impl ClusterScratch {
    pub(super) fn new() -> Self {
        Self {
            dist: [[0.0; MAX_PEOPLE]; MAX_PEOPLE],
            size: [0; MAX_PEOPLE],
            active: [false; MAX_PEOPLE],
            labels: [0; MAX_PEOPLE],
            stack: [0; MAX_PEOPLE],
        }
    }
}

/// Groups = connected components of the graph whose edges (i < j) satisfy `edge(i, j)`.
pub(super) fn connected_components(
    n: usize,
    edge: impl Fn(usize, usize) -> bool,
    s: &mut ClusterScratch,
    out: &mut Grouping,
) -> Result<(), GrowlError> {
    let n = n.min(MAX_PEOPLE);
    const UNSEEN: usize = usize::MAX;
    s.labels[..n].fill(UNSEEN);
    for start in 0..n {
        if s.labels[start] != UNSEEN {
            continue;
        }
        // Depth-first search; each node is pushed at most once, so the stack never exceeds n.
        s.labels[start] = start;
        s.stack[0] = start as u8;
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let v = usize::from(s.stack[top]);
            for u in 0..n {
                if s.labels[u] == UNSEEN && u != v && edge(v.min(u), v.max(u)) {
                    s.labels[u] = start;
                    s.stack[top] = u as u8;
                    top += 1;
                }
            }
        }
    }
    out.set_from_labels(&s.labels[..n])?;
    Ok(())
}

/// Average-linkage (UPGMA) clustering on `dist(i, j)` (i < j), merging while the closest pair of
/// clusters is at most 0.5 apart (p averaged over the pairs between them >= 0.5). Ties go to the first
/// pair in row-major order, so the result is deterministic.
pub(super) fn average_linkage(
    n: usize,
    dist: impl Fn(usize, usize) -> f32,
    s: &mut ClusterScratch,
    out: &mut Grouping,
) -> Result<(), GrowlError> {
    const CUT: f32 = 0.5;
    let n = n.min(MAX_PEOPLE);
    for i in 0..n {
        for j in (i + 1)..n {
            let d = dist(i, j);
            s.dist[i][j] = d;
            s.dist[j][i] = d;
        }
        s.size[i] = 1;
        s.active[i] = true;
        s.labels[i] = i;
    }
    loop {
        let mut best = (f32::INFINITY, 0, 0);
        for a in 0..n {
            if !s.active[a] {
                continue;
            }
            for b in (a + 1)..n {
                if s.active[b] && s.dist[a][b] < best.0 {
                    best = (s.dist[a][b], a, b);
                }
            }
        }
        let (d, a, b) = best;
        // Stopping on NaN too: finite weights cannot produce one, but nothing here may loop on it.
        if d.is_nan() || d > CUT {
            break;
        }
        let (sa, sb) = (s.size[a] as f32, s.size[b] as f32);
        for c in 0..n {
            if s.active[c] && c != a && c != b {
                // Lance-Williams update for average linkage.
                let nd = (sa * s.dist[a][c] + sb * s.dist[b][c]) / (sa + sb);
                s.dist[a][c] = nd;
                s.dist[c][a] = nd;
            }
        }
        s.size[a] += s.size[b];
        s.active[b] = false;
        for l in s.labels[..n].iter_mut() {
            if *l == b {
                *l = a;
            }
        }
    }
    out.set_from_labels(&s.labels[..n])?;
    Ok(())
}
