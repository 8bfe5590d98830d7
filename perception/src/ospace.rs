//! O-space detector: conversational groups (F-formations) as the people whose votes for a shared
//! o-space centre one point explains, found by minimising a cost, in the spirit of graph-cut
//! F-formation detection (Setti et al. 2015), written here from the idea.
//!
//! Every person votes for an o-space centre a stride `d` in front of them, along the orientation the
//! data measures (head where measured and asked for, body otherwise; radians counter-clockwise from
//! +x, as [`crate::features`] reads it for AHC's o-space features and GROWL's graph). A labelling
//! assigns each person to one candidate centre and costs
//!
//! ```text
//! E = sum_i |vote_i - centre(label_i)|^2  +  label_cost * (number of labels in use)
//! ```
//!
//! where a person alone is a label of their own (its centre is their own vote, so it costs only
//! `label_cost`): joining a group pays off when the group's centre explains the vote to within
//! `sqrt(label_cost)`. **Visibility:** a person may not belong to a centre when somebody else stands
//! between them and it (within `visibility` of the segment from the person to the centre); a
//! conversation is not held through another person's back.
//!
//! The minimiser is a deterministic descent: start with everyone alone at their own vote; then, until
//! nothing changes (at most [`MAX_ITERATIONS`] rounds), (1) merge labels, best first, while a merge
//! lowers `E` (two votes too far apart for either person to move alone can still share a centre
//! halfway), (2) move each person, in index order, to the label that lowers `E` most (an existing
//! group, or a fresh one at their own vote), (3) drop any label whose members are all better
//! explained elsewhere once its `label_cost` is saved, and (4) move every centre to the mean of its
//! members' votes.
//!
//! **Scale:** with [`StrideScale::Spacing`] the stride, the visibility radius and the square root of
//! the label cost are multiples of the frame's own median nearest-neighbour distance (clamped to
//! [`SPACING_RANGE_M`]), so a venue whose people stand farther apart gets a proportionally longer
//! stride; with [`StrideScale::Metric`] they are metres.
//!
//! Onboard contract: fixed capacity ([`MAX_PEOPLE`]), no allocation, no panic on input, the same
//! bits for the same frame. A person with a non-finite position or orientation cannot vote: they are
//! reported ([`OspaceReport::non_finite`]) and stand alone, and they block nobody's view.

use core::fmt;
use core::str::FromStr;

use crate::features::{Orientation, ParseChoiceError};
use crate::growl::median_nearest_distance;
use crate::scene::{CapacityExceeded, Frame, Grouping, Person, MAX_PEOPLE};

/// Rounds of the descent at most; real frames settle in a handful.
pub const MAX_ITERATIONS: usize = 32;

/// The frame's spacing, metres, is clamped to this range before it scales anything: a frame of one
/// or two people, or people reported at one place, has no meaningful spacing.
pub const SPACING_RANGE_M: (f32, f32) = (0.3, 1.5);

/// Largest stride accepted, in its own units (metres or spacings): beyond it nobody shares a space.
pub const MAX_STRIDE: f32 = 10.0;

/// What the stride, the visibility radius and the label cost are measured in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StrideScale {
    /// Metres (and square metres for the label cost).
    #[default]
    Metric,
    /// Multiples of the frame's median nearest-neighbour distance (per-frame scale normalisation).
    Spacing,
}

impl StrideScale {
    pub const ALL: [StrideScale; 2] = [Self::Metric, Self::Spacing];

    /// The command-line name (`metric`, `spacing`).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Metric => "metric",
            Self::Spacing => "spacing",
        }
    }
}

impl fmt::Display for StrideScale {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for StrideScale {
    type Err = ParseChoiceError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| ParseChoiceError {
            what: "stride scale",
            got: s.to_owned(),
            expected: "metric, spacing",
        })
    }
}

/// The detector's parameters (see the module documentation for their meaning).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OspaceConfig {
    /// Distance from a person to the o-space centre they vote for, in `scale` units.
    pub stride: f32,
    pub scale: StrideScale,
    /// Cost of one group, in squared `scale` units: a vote farther than its square root from every
    /// group's centre makes its owner stand alone.
    pub label_cost: f32,
    /// Radius, in `scale` units, around the segment from a person to a centre within which somebody
    /// else blocks the membership; 0 turns visibility off.
    pub visibility: f32,
    pub orientation: Orientation,
}

impl Default for OspaceConfig {
    /// Chosen on all four venues' training parts would be a leak for the protocol; this is a
    /// round, GCFF-like set (stride 0.6 m, a group explains votes to within 0.55 m, visibility
    /// 0.2 m); `sang eval groups --protocol lovo --method ospace` tunes per fold instead.
    fn default() -> Self {
        Self {
            stride: 0.6,
            scale: StrideScale::Metric,
            label_cost: 0.3,
            visibility: 0.2,
            orientation: Orientation::Head,
        }
    }
}

/// A parameter the detector cannot run with.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum OspaceError {
    #[error("stride {0} is not in (0, {MAX_STRIDE}]")]
    BadStride(f32),
    #[error("label cost {0} is not a finite non-negative number")]
    BadLabelCost(f32),
    #[error("visibility radius {0} is not a finite non-negative number")]
    BadVisibility(f32),
    #[error(transparent)]
    Capacity(#[from] CapacityExceeded),
}

impl OspaceConfig {
    pub fn validate(&self) -> Result<(), OspaceError> {
        if !(self.stride > 0.0 && self.stride <= MAX_STRIDE) {
            return Err(OspaceError::BadStride(self.stride));
        }
        if !(self.label_cost.is_finite() && self.label_cost >= 0.0) {
            return Err(OspaceError::BadLabelCost(self.label_cost));
        }
        if !(self.visibility.is_finite() && self.visibility >= 0.0) {
            return Err(OspaceError::BadVisibility(self.visibility));
        }
        Ok(())
    }
}

/// What one call of [`OspaceDetector::detect`] did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OspaceReport {
    /// People in the frame.
    pub people: usize,
    /// People who could not vote (non-finite position or orientation) and were left alone.
    pub non_finite: usize,
    /// Rounds of the descent run.
    pub iterations: usize,
    /// The labelling stopped changing before [`MAX_ITERATIONS`].
    pub converged: bool,
    /// Length unit of the frame, metres (1 for [`StrideScale::Metric`]).
    pub unit_m: f32,
}

/// No label: the slot is free.
const FREE: u8 = u8::MAX;

/// Cost differences below this are ties (squared metres; far below any measurement).
const EPS: f64 = 1e-12;

/// What a person does in one pass of [`OspaceDetector::move_people`].
#[derive(Clone, Copy)]
enum Move {
    Stay,
    To(usize),
    Alone,
}

/// The direction `p` votes along: the head where measured, finite and asked for, the body otherwise
/// (as AHC's o-space features and GROWL's graph read it).
fn vote_angle(p: &Person, orientation: Orientation) -> f32 {
    match orientation {
        Orientation::Head if p.has_head() && p.theta_head.is_finite() => p.theta_head,
        _ => p.theta,
    }
}

/// The o-space detector with all its buffers (a few KiB, inline): build once, call every cycle.
#[derive(Debug, Clone)]
pub struct OspaceDetector {
    config: OspaceConfig,
    /// Which people vote (finite position and orientation).
    valid: [bool; MAX_PEOPLE],
    position: [[f64; 2]; MAX_PEOPLE],
    vote: [[f64; 2]; MAX_PEOPLE],
    /// Label slot of each voting person (slots are 0..MAX_PEOPLE).
    label: [u8; MAX_PEOPLE],
    centre: [[f64; 2]; MAX_PEOPLE],
    members: [u8; MAX_PEOPLE],
    /// The voting people, packed, for the frame's spacing.
    voters: [Person; MAX_PEOPLE],
    /// Labels handed to `Grouping` (non-voters get one of their own beyond the slots).
    out_labels: [usize; MAX_PEOPLE],
    last: OspaceReport,
}

impl OspaceDetector {
    pub fn new(config: OspaceConfig) -> Result<Self, OspaceError> {
        config.validate()?;
        Ok(Self {
            config,
            valid: [false; MAX_PEOPLE],
            position: [[0.0; 2]; MAX_PEOPLE],
            vote: [[0.0; 2]; MAX_PEOPLE],
            label: [FREE; MAX_PEOPLE],
            centre: [[0.0; 2]; MAX_PEOPLE],
            members: [0; MAX_PEOPLE],
            voters: [Person::default(); MAX_PEOPLE],
            out_labels: [0; MAX_PEOPLE],
            last: OspaceReport::default(),
        })
    }

    pub fn config(&self) -> &OspaceConfig {
        &self.config
    }

    /// What the last call did.
    pub fn last_report(&self) -> OspaceReport {
        self.last
    }

    /// Groups `frame`'s people into `out` (every person in exactly one group). Never fails on the
    /// frame's content; people who cannot vote are counted in the report and stand alone.
    pub fn detect(&mut self, frame: &Frame, out: &mut Grouping) -> Result<OspaceReport, OspaceError> {
        let people = frame.people();
        let n = people.len().min(MAX_PEOPLE);
        let c = self.config;
        let mut voters = 0;
        for (i, p) in people.iter().take(n).enumerate() {
            let theta = vote_angle(p, c.orientation);
            self.valid[i] = p.x.is_finite() && p.y.is_finite() && theta.is_finite();
            if self.valid[i] {
                self.voters[voters] = Person::new(p.id, p.x, p.y, theta);
                voters += 1;
            }
        }
        let unit_m = match c.scale {
            StrideScale::Metric => 1.0,
            StrideScale::Spacing => {
                median_nearest_distance(&self.voters[..voters]).clamp(SPACING_RANGE_M.0, SPACING_RANGE_M.1)
            }
        };
        let unit = f64::from(unit_m);
        let stride = f64::from(c.stride) * unit;
        let label_cost = f64::from(c.label_cost) * unit * unit;
        let radius = f64::from(c.visibility) * unit;
        for (i, p) in people.iter().take(n).enumerate() {
            self.label[i] = FREE;
            self.members[i] = 0;
            if !self.valid[i] {
                continue;
            }
            let theta = vote_angle(p, c.orientation);
            let (s, co) = f64::from(theta).sin_cos();
            self.position[i] = [f64::from(p.x), f64::from(p.y)];
            self.vote[i] = [self.position[i][0] + stride * co, self.position[i][1] + stride * s];
            // Everyone starts alone, at their own vote.
            self.label[i] = i as u8;
            self.centre[i] = self.vote[i];
            self.members[i] = 1;
        }
        let mut iterations = 0;
        let mut converged = false;
        while iterations < MAX_ITERATIONS {
            iterations += 1;
            let merged = self.merge_labels(n, label_cost, radius);
            let moved = self.move_people(n, label_cost, radius);
            let dropped = self.drop_labels(n, label_cost, radius);
            self.recentre(n);
            if !merged && !moved && !dropped {
                converged = true;
                break;
            }
        }
        for i in 0..n {
            self.out_labels[i] = if self.valid[i] { usize::from(self.label[i]) } else { MAX_PEOPLE + i };
        }
        out.set_from_labels(&self.out_labels[..n])?;
        self.last = OspaceReport { people: n, non_finite: n - voters, iterations, converged, unit_m };
        Ok(self.last)
    }

    /// Squared distance from `i`'s vote to label `k`'s centre, or infinity when someone else stands
    /// between `i` and that centre. A person alone at their own label sees their own vote always.
    fn unary(&self, n: usize, i: usize, k: usize, radius: f64) -> f64 {
        let [cx, cy] = self.centre[k];
        let [vx, vy] = self.vote[i];
        let d2 = (vx - cx) * (vx - cx) + (vy - cy) * (vy - cy);
        let alone_here = usize::from(self.label[i]) == k && self.members[k] == 1;
        if radius > 0.0 && !alone_here && self.blocked(n, i, [cx, cy], radius) {
            return f64::INFINITY;
        }
        d2
    }

    /// Somebody other than `i` stands within `radius` of the segment from `i` to `centre` (ahead of
    /// `i`, up to and including the centre: the o-space of a conversation is kept free).
    fn blocked(&self, n: usize, i: usize, centre: [f64; 2], radius: f64) -> bool {
        let [px, py] = self.position[i];
        let (sx, sy) = (centre[0] - px, centre[1] - py);
        let len2 = sx * sx + sy * sy;
        if len2 <= 0.0 || !len2.is_finite() {
            return false;
        }
        (0..n).any(|j| {
            if j == i || !self.valid[j] {
                return false;
            }
            let (qx, qy) = (self.position[j][0] - px, self.position[j][1] - py);
            let t = (qx * sx + qy * sy) / len2;
            if !(t > 0.0 && t <= 1.0) {
                return false;
            }
            let (ex, ey) = (qx - t * sx, qy - t * sy);
            ex * ex + ey * ey < radius * radius
        })
    }

    /// Merges labels while a merge lowers the cost, best merge first; true when any was merged.
    /// Centres are the mean votes of their members here, so merging labels `a` and `b` (sizes
    /// `na`, `nb`, centres `ca`, `cb`) adds `na nb / (na + nb) |ca - cb|^2` to the distances and
    /// saves one label cost; a merge that would hide the merged centre from a member is skipped.
    /// This is what brings together two people whose votes are farther apart than a single move
    /// accepts (a pair of votes `e` apart costs `e^2 / 2` together but `e^2` for a one-sided move).
    fn merge_labels(&mut self, n: usize, label_cost: f64, radius: f64) -> bool {
        let mut merged = false;
        loop {
            let mut best: Option<(usize, usize, [f64; 2])> = None;
            let mut best_delta = -EPS;
            for a in (0..n).filter(|&a| self.members[a] > 0) {
                for b in ((a + 1)..n).filter(|&b| self.members[b] > 0) {
                    let (na, nb) = (f64::from(self.members[a]), f64::from(self.members[b]));
                    let [ax, ay] = self.centre[a];
                    let [bx, by] = self.centre[b];
                    let gap2 = (ax - bx) * (ax - bx) + (ay - by) * (ay - by);
                    let delta = na * nb / (na + nb) * gap2 - label_cost;
                    if delta < best_delta {
                        let m = [(na * ax + nb * bx) / (na + nb), (na * ay + nb * by) / (na + nb)];
                        if !self.merge_hidden(n, a, b, m, radius) {
                            best_delta = delta;
                            best = Some((a, b, m));
                        }
                    }
                }
            }
            let Some((a, b, m)) = best else { break };
            for i in 0..n {
                if self.valid[i] && usize::from(self.label[i]) == b {
                    self.assign(i, a);
                }
            }
            self.centre[a] = m;
            merged = true;
        }
        merged
    }

    /// Some member of label `a` or `b` cannot see the merged centre `m`.
    fn merge_hidden(&self, n: usize, a: usize, b: usize, m: [f64; 2], radius: f64) -> bool {
        radius > 0.0
            && (0..n).any(|i| {
                self.valid[i]
                    && matches!(usize::from(self.label[i]), l if l == a || l == b)
                    && self.blocked(n, i, m, radius)
            })
    }

    /// One pass of single-person moves at fixed centres; true when anyone moved.
    fn move_people(&mut self, n: usize, label_cost: f64, radius: f64) -> bool {
        let mut moved = false;
        for i in 0..n {
            if !self.valid[i] {
                continue;
            }
            let from = usize::from(self.label[i]);
            // Costs of i's options against staying where it is (infinite when its view is blocked).
            let stay = self.unary(n, i, from, radius);
            // Leaving a label it was alone in saves that label's cost.
            let saved = if self.members[from] == 1 { label_cost } else { 0.0 };
            let mut best_cost = stay;
            let mut best = Move::Stay;
            if self.members[from] > 1 && label_cost < best_cost - EPS {
                // A fresh label at i's own vote: no distance, one more label.
                best_cost = label_cost;
                best = Move::Alone;
            }
            for k in 0..n {
                if k == from || self.members[k] == 0 {
                    continue;
                }
                let cost = self.unary(n, i, k, radius) - saved;
                // Strictly better only (ties keep the earlier choice), so equal labellings cannot
                // make the descent cycle.
                if cost < best_cost - EPS {
                    best_cost = cost;
                    best = Move::To(k);
                }
            }
            match best {
                Move::Stay => {}
                Move::To(k) => {
                    self.assign(i, k);
                    moved = true;
                }
                Move::Alone => {
                    // A free slot exists: i's label holds someone else too, so fewer than n are used.
                    if let Some(k) = (0..n).find(|&k| self.members[k] == 0) {
                        self.centre[k] = self.vote[i];
                        self.assign(i, k);
                        moved = true;
                    }
                }
            }
        }
        moved
    }

    /// Drops every label whose members all have a cheaper-overall home elsewhere (saving its label
    /// cost), one at a time in slot order; true when any was dropped.
    fn drop_labels(&mut self, n: usize, label_cost: f64, radius: f64) -> bool {
        let mut dropped = false;
        for k in 0..n {
            if self.members[k] < 2 {
                // A label of one is merged by the single-person moves already.
                continue;
            }
            let mut delta = -label_cost;
            for i in (0..n).filter(|&i| self.valid[i] && usize::from(self.label[i]) == k) {
                let here = self.unary(n, i, k, radius);
                let alt = self.best_other(n, i, k, radius).map_or(f64::INFINITY, |(_, u)| u);
                delta += alt - here;
            }
            if delta < -EPS {
                for i in 0..n {
                    if self.valid[i] && usize::from(self.label[i]) == k {
                        if let Some((to, _)) = self.best_other(n, i, k, radius) {
                            self.assign(i, to);
                        }
                    }
                }
                dropped = true;
            }
        }
        dropped
    }

    /// The cheapest label other than `k` for `i`, with its finite cost.
    fn best_other(&self, n: usize, i: usize, k: usize, radius: f64) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        for j in (0..n).filter(|&j| j != k && self.members[j] > 0) {
            let u = self.unary(n, i, j, radius);
            if u.is_finite() && best.is_none_or(|(_, b)| u < b) {
                best = Some((j, u));
            }
        }
        best
    }

    fn assign(&mut self, i: usize, k: usize) {
        let from = usize::from(self.label[i]);
        if from < MAX_PEOPLE && self.members[from] > 0 {
            self.members[from] -= 1;
        }
        self.label[i] = k as u8;
        self.members[k] += 1;
    }

    /// Every used label's centre to the mean of its members' votes.
    fn recentre(&mut self, n: usize) {
        let mut sum = [[0.0f64; 2]; MAX_PEOPLE];
        for i in (0..n).filter(|&i| self.valid[i]) {
            let k = usize::from(self.label[i]);
            sum[k][0] += self.vote[i][0];
            sum[k][1] += self.vote[i][1];
        }
        for k in (0..n).filter(|&k| self.members[k] > 0) {
            let m = f64::from(self.members[k]);
            self.centre[k] = [sum[k][0] / m, sum[k][1] / m];
        }
    }
}

#[cfg(test)]
mod tests;
