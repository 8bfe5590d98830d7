//! What a group detector clusters on: a fixed-capacity matrix of per-person feature vectors.
//!
//! Two sources fill it without allocating:
//! - a top-down [`Frame`]: positions, o-space centres (a point `stride` metres in front of each person,
//!   where a conversational group's shared space is), or both;
//! - image-space bounding boxes ([`BoxObservation`]): the thesis's feature sets A = {x, y, w, h},
//!   B = {cx, cy}, C = A ∪ B, each optionally with the depth d appended (A^d, B^d, C^d).
//!
//! Either can be min-max normalised per column over the rows of the frame (V. Schmuck, section 4.2.2).
//! Every value in a [`FeatureMatrix`] is finite and bounded by [`MAX_ABS_FEATURE`], which the clustering
//! code relies on: no squared distance or Lance-Williams update can overflow.

use core::fmt;
use core::str::FromStr;

use crate::scene::{Frame, MAX_PEOPLE};

/// Most columns a feature matrix holds (C^d has 7).
pub const MAX_FEATURES: usize = 8;

/// Largest magnitude a feature may have. Far beyond any metre or pixel value, and small enough that
/// squared distances summed over [`MAX_FEATURES`] columns and [`MAX_PEOPLE`] rows stay finite.
pub const MAX_ABS_FEATURE: f64 = 1e100;

/// Finite and within ±[`MAX_ABS_FEATURE`] (false for NaN, as every comparison with it is).
fn in_range(v: f64) -> bool {
    v.abs() <= MAX_ABS_FEATURE
}

/// Why a feature matrix could not be built. Nothing is truncated: the matrix is left empty.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FeatureError {
    #[error("person {index} (id {id}) has a non-finite position or orientation")]
    NonFinitePerson { index: usize, id: u32 },
    #[error("box {index} has a non-finite x, y, w, h or depth")]
    NonFiniteBox { index: usize },
    #[error("stride {0} m is not finite")]
    NonFiniteStride(f64),
    #[error("value {value} at row {row}, column {col} is not finite or exceeds ±{MAX_ABS_FEATURE:e}")]
    BadValue { row: usize, col: usize, value: f64 },
    #[error("{rows} rows exceed the capacity of {capacity}")]
    TooManyRows { rows: usize, capacity: usize },
    #[error("{cols} columns requested; a feature matrix has 1 to {MAX_FEATURES}")]
    BadColumnCount { cols: usize },
    #[error("row of {got} values for a matrix of {cols} columns")]
    RowLength { got: usize, cols: usize },
}

/// Top-down features of a person at (x, y) facing θ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TopDownFeatures {
    /// (x, y).
    #[default]
    Position,
    /// The o-space centre (x + D cos θ, y + D sin θ), D = stride.
    OSpace,
    /// (x, y, x + D cos θ, y + D sin θ).
    Both,
}

impl TopDownFeatures {
    pub const ALL: [TopDownFeatures; 3] = [Self::Position, Self::OSpace, Self::Both];

    /// The command-line name (`pos`, `ospace`, `both`).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Position => "pos",
            Self::OSpace => "ospace",
            Self::Both => "both",
        }
    }

    pub const fn cols(self) -> usize {
        match self {
            Self::Position | Self::OSpace => 2,
            Self::Both => 4,
        }
    }
}

impl fmt::Display for TopDownFeatures {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not one of the accepted choices.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} {got:?}; expected one of {expected}")]
pub struct ParseChoiceError {
    pub what: &'static str,
    pub got: String,
    pub expected: &'static str,
}

impl FromStr for TopDownFeatures {
    type Err = ParseChoiceError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|f| f.name() == s).ok_or_else(|| ParseChoiceError {
            what: "top-down feature set",
            got: s.to_owned(),
            expected: "pos, ospace, both",
        })
    }
}

/// Which orientation places the o-space centre.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Orientation {
    #[default]
    Body,
    /// Head orientation where measured (`Person::has_head`), body orientation otherwise.
    Head,
}

impl Orientation {
    pub const fn name(self) -> &'static str {
        match self {
            Self::Body => "body",
            Self::Head => "head",
        }
    }
}

impl fmt::Display for Orientation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Orientation {
    type Err = ParseChoiceError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Self::Body, Self::Head].into_iter().find(|o| o.name() == s).ok_or_else(|| ParseChoiceError {
            what: "orientation",
            got: s.to_owned(),
            expected: "body, head",
        })
    }
}

/// A person's bounding box in an image (pixels, upper-left corner) and the depth measured in it (metres).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BoxObservation {
    pub x: f64,
    pub y: f64,
    pub w: f64,
    pub h: f64,
    pub depth: f64,
}

impl BoxObservation {
    pub fn is_finite(&self) -> bool {
        self.x.is_finite()
            && self.y.is_finite()
            && self.w.is_finite()
            && self.h.is_finite()
            && self.depth.is_finite()
    }
}

/// The thesis's image-space feature sets (section 4.2.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ImageFeatures {
    /// {x, y, w, h}.
    A,
    /// {cx, cy}, the box centre.
    #[default]
    B,
    /// {x, y, w, h, cx, cy}.
    C,
}

impl ImageFeatures {
    /// Columns without depth.
    pub const fn cols(self) -> usize {
        match self {
            Self::A => 4,
            Self::B => 2,
            Self::C => 6,
        }
    }
}

/// Up to [`MAX_PEOPLE`] rows of up to [`MAX_FEATURES`] finite values, with explicit counts.
///
/// 4 KiB inline, so a detector keeps one and refills it every cycle.
#[derive(Clone, PartialEq)]
pub struct FeatureMatrix {
    rows: usize,
    cols: usize,
    data: [[f64; MAX_FEATURES]; MAX_PEOPLE],
}

impl fmt::Debug for FeatureMatrix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut l = f.debug_list();
        for r in 0..self.rows {
            l.entry(&self.row(r));
        }
        l.finish()
    }
}

impl Default for FeatureMatrix {
    fn default() -> Self {
        Self::new()
    }
}

impl FeatureMatrix {
    /// An empty matrix with two columns.
    pub const fn new() -> Self {
        Self { rows: 0, cols: 2, data: [[0.0; MAX_FEATURES]; MAX_PEOPLE] }
    }

    /// Builds a matrix from rows of `D` values (convenient in tests and tools).
    pub fn from_rows<const D: usize>(rows: &[[f64; D]]) -> Result<Self, FeatureError> {
        let mut m = Self::new();
        m.clear(D)?;
        for r in rows {
            m.push_row(r)?;
        }
        Ok(m)
    }

    /// Empties the matrix and sets its column count.
    pub fn clear(&mut self, cols: usize) -> Result<(), FeatureError> {
        if cols == 0 || cols > MAX_FEATURES {
            return Err(FeatureError::BadColumnCount { cols });
        }
        self.rows = 0;
        self.cols = cols;
        Ok(())
    }

    /// Appends a row, checking its length, capacity and that every value is finite and in range.
    pub fn push_row(&mut self, row: &[f64]) -> Result<(), FeatureError> {
        if row.len() != self.cols {
            return Err(FeatureError::RowLength { got: row.len(), cols: self.cols });
        }
        if self.rows >= MAX_PEOPLE {
            return Err(FeatureError::TooManyRows { rows: self.rows + 1, capacity: MAX_PEOPLE });
        }
        for (col, &value) in row.iter().enumerate() {
            if !in_range(value) {
                return Err(FeatureError::BadValue { row: self.rows, col, value });
            }
        }
        self.data[self.rows][..self.cols].copy_from_slice(row);
        self.rows += 1;
        Ok(())
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    pub fn is_empty(&self) -> bool {
        self.rows == 0
    }

    /// Row `i`; an empty slice when `i` is out of range.
    pub fn row(&self, i: usize) -> &[f64] {
        match self.data.get(i) {
            Some(r) if i < self.rows => &r[..self.cols],
            _ => &[],
        }
    }

    /// Value at (`row`, `col`), `None` out of range.
    pub fn get(&self, row: usize, col: usize) -> Option<f64> {
        (row < self.rows && col < self.cols).then(|| self.data[row][col])
    }

    /// Maps every column to [0, 1] by (v - min) / (max - min) over the rows; a constant column maps to 0.
    pub fn normalise_min_max(&mut self) {
        for c in 0..self.cols {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for r in &self.data[..self.rows] {
                lo = lo.min(r[c]);
                hi = hi.max(r[c]);
            }
            let range = hi - lo;
            for r in &mut self.data[..self.rows] {
                r[c] = if range > 0.0 {
                    // Values are bounded by MAX_ABS_FEATURE, so `range` is finite and the result in [0, 1].
                    ((r[c] - lo) / range).clamp(0.0, 1.0)
                } else {
                    0.0
                };
            }
        }
    }

    /// Fills the matrix from a top-down frame. On error the matrix is left empty.
    pub fn set_top_down(
        &mut self,
        frame: &Frame,
        features: TopDownFeatures,
        orientation: Orientation,
        stride: f64,
        normalise: bool,
    ) -> Result<(), FeatureError> {
        self.rows = 0;
        self.cols = features.cols();
        if !stride.is_finite() {
            return Err(FeatureError::NonFiniteStride(stride));
        }
        for (index, p) in frame.people().iter().enumerate() {
            if !p.is_finite() {
                self.rows = 0;
                return Err(FeatureError::NonFinitePerson { index, id: p.id });
            }
            let (x, y) = (f64::from(p.x), f64::from(p.y));
            let ospace = || {
                let theta = match orientation {
                    Orientation::Head if p.has_head() => f64::from(p.theta_head),
                    _ => f64::from(p.theta),
                };
                let (s, c) = theta.sin_cos();
                (x + stride * c, y + stride * s)
            };
            let row = &mut self.data[index];
            match features {
                TopDownFeatures::Position => row[..2].copy_from_slice(&[x, y]),
                TopDownFeatures::OSpace => {
                    let (ox, oy) = ospace();
                    row[..2].copy_from_slice(&[ox, oy]);
                }
                TopDownFeatures::Both => {
                    let (ox, oy) = ospace();
                    row[..4].copy_from_slice(&[x, y, ox, oy]);
                }
            }
            // f32 inputs are below 3.5e38, but a huge stride could still leave the bound.
            if let Some(col) = row[..self.cols].iter().position(|&v| !in_range(v)) {
                let value = row[col];
                self.rows = 0;
                return Err(FeatureError::BadValue { row: index, col, value });
            }
            self.rows = index + 1;
        }
        if normalise {
            self.normalise_min_max();
        }
        Ok(())
    }

    /// Fills the matrix from image-space boxes: the thesis's A, B or C, with depth appended when asked.
    /// More than [`MAX_PEOPLE`] boxes is an error, not a truncation. On error the matrix is left empty.
    pub fn set_image(
        &mut self,
        boxes: &[BoxObservation],
        features: ImageFeatures,
        with_depth: bool,
        normalise: bool,
    ) -> Result<(), FeatureError> {
        self.rows = 0;
        self.cols = features.cols() + usize::from(with_depth);
        if boxes.len() > MAX_PEOPLE {
            return Err(FeatureError::TooManyRows { rows: boxes.len(), capacity: MAX_PEOPLE });
        }
        for (index, b) in boxes.iter().enumerate() {
            if !b.is_finite() {
                self.rows = 0;
                return Err(FeatureError::NonFiniteBox { index });
            }
            let (cx, cy) = (b.x + 0.5 * b.w, b.y + 0.5 * b.h);
            let mut buf = [0.0; MAX_FEATURES];
            let mut n = match features {
                ImageFeatures::A => {
                    buf[..4].copy_from_slice(&[b.x, b.y, b.w, b.h]);
                    4
                }
                ImageFeatures::B => {
                    buf[..2].copy_from_slice(&[cx, cy]);
                    2
                }
                ImageFeatures::C => {
                    buf[..6].copy_from_slice(&[b.x, b.y, b.w, b.h, cx, cy]);
                    6
                }
            };
            if with_depth {
                buf[n] = b.depth;
                n += 1;
            }
            if let Err(e) = self.push_row(&buf[..n]) {
                self.rows = 0;
                return Err(e);
            }
        }
        if normalise {
            self.normalise_min_max();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Person;

    fn frame(people: &[Person]) -> Frame {
        Frame::from_people(0.0, people).unwrap()
    }

    #[test]
    fn top_down_features_follow_orientation_and_fall_back_to_body() {
        let f = frame(&[
            Person::new(1, 1.0, 2.0, 0.0),
            Person::new(2, 3.0, 4.0, core::f32::consts::FRAC_PI_2).with_head(core::f32::consts::PI),
        ]);
        let mut m = FeatureMatrix::new();
        m.set_top_down(&f, TopDownFeatures::Both, Orientation::Head, 0.5, false).unwrap();
        assert_eq!((m.rows(), m.cols()), (2, 4));
        let want = [[1.0, 2.0, 1.5, 2.0], [3.0, 4.0, 2.5, 4.0]];
        for (r, w) in want.iter().enumerate() {
            for (c, w) in w.iter().enumerate() {
                assert!((m.get(r, c).unwrap() - w).abs() < 1e-6, "({r},{c}) {:?}", m.row(r));
            }
        }
        m.set_top_down(&f, TopDownFeatures::OSpace, Orientation::Body, 0.5, false).unwrap();
        assert!((m.get(1, 0).unwrap() - 3.0).abs() < 1e-6 && (m.get(1, 1).unwrap() - 4.5).abs() < 1e-6);
        m.set_top_down(&f, TopDownFeatures::Position, Orientation::Body, 0.5, false).unwrap();
        assert_eq!(m.row(1), &[3.0, 4.0]);
    }

    #[test]
    fn non_finite_input_is_a_typed_error_and_leaves_the_matrix_empty() {
        let mut m = FeatureMatrix::new();
        let f = frame(&[Person::new(1, 0.0, 0.0, 0.0), Person::new(7, f32::NAN, 0.0, 0.0)]);
        let e = m.set_top_down(&f, TopDownFeatures::Position, Orientation::Body, 0.6, false);
        assert_eq!(e, Err(FeatureError::NonFinitePerson { index: 1, id: 7 }));
        assert!(m.is_empty());
        let ok = frame(&[Person::new(1, 0.0, 0.0, 0.0)]);
        assert!(matches!(
            m.set_top_down(&ok, TopDownFeatures::OSpace, Orientation::Body, f64::INFINITY, false),
            Err(FeatureError::NonFiniteStride(_))
        ));
        let b = [BoxObservation { x: 1.0, y: 1.0, w: 1.0, h: 1.0, depth: f64::NAN }];
        assert_eq!(
            m.set_image(&b, ImageFeatures::B, false, false),
            Err(FeatureError::NonFiniteBox { index: 0 })
        );
        assert!(matches!(m.push_row(&[1.0, 2.0, 3.0]), Err(FeatureError::RowLength { .. })));
        m.clear(2).unwrap();
        assert!(matches!(m.push_row(&[1.0, f64::NAN]), Err(FeatureError::BadValue { col: 1, .. })));
        assert!(matches!(m.push_row(&[1.0, 1e300]), Err(FeatureError::BadValue { .. })));
        assert!(m.clear(0).is_err() && m.clear(MAX_FEATURES + 1).is_err());
        let many = [BoxObservation::default(); MAX_PEOPLE + 1];
        assert!(matches!(
            m.set_image(&many, ImageFeatures::A, true, false),
            Err(FeatureError::TooManyRows { .. })
        ));
    }

    #[test]
    fn image_feature_sets_match_the_thesis() {
        let b = [BoxObservation { x: 10.0, y: 20.0, w: 4.0, h: 8.0, depth: 2.5 }];
        let mut m = FeatureMatrix::new();
        m.set_image(&b, ImageFeatures::A, false, false).unwrap();
        assert_eq!(m.row(0), &[10.0, 20.0, 4.0, 8.0]);
        m.set_image(&b, ImageFeatures::B, true, false).unwrap();
        assert_eq!(m.row(0), &[12.0, 24.0, 2.5]);
        m.set_image(&b, ImageFeatures::C, true, false).unwrap();
        assert_eq!(m.row(0), &[10.0, 20.0, 4.0, 8.0, 12.0, 24.0, 2.5]);
    }

    #[test]
    fn min_max_normalisation_maps_columns_to_unit_interval_and_constants_to_zero() {
        let mut m = FeatureMatrix::from_rows(&[[1.0, 5.0, -3.0], [3.0, 5.0, 1.0], [2.0, 5.0, -1.0]]).unwrap();
        m.normalise_min_max();
        assert_eq!(m.row(0), &[0.0, 0.0, 0.0]);
        assert_eq!(m.row(1), &[1.0, 0.0, 1.0]);
        assert_eq!(m.row(2), &[0.5, 0.0, 0.5]);
        let mut one = FeatureMatrix::from_rows(&[[4.0, 2.0]]).unwrap();
        one.normalise_min_max();
        assert_eq!(one.row(0), &[0.0, 0.0]);
        let mut wide = FeatureMatrix::from_rows(&[[-1e100], [1e100], [0.0]]).unwrap();
        wide.normalise_min_max();
        assert_eq!((wide.get(0, 0), wide.get(1, 0), wide.get(2, 0)), (Some(0.0), Some(1.0), Some(0.5)));
    }
}
