//! Top-down scene types shared by every group detector: people, frames and groupings.
//!
//! Everything here is fixed-capacity and `#[repr(C)]` so it can travel between stages as a zero-copy
//! message later. Exceeding [`MAX_PEOPLE`] is reported (an error from [`Frame::push`] and a flag in
//! the frame), never a panic and never a silent truncation.

use core::f32::consts::PI;

/// The most people one frame carries: the [`sang_runtime::message::People`] message's capacity,
/// defined there once. SALSA has 18, a busy reception rarely more than 40 in range.
pub use sang_runtime::message::MAX_PEOPLE;

/// One person seen from above: metres and radians counter-clockwise from +x, in the scene's frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Person {
    /// Identity as the dataset or the tracker gives it.
    pub id: u32,
    /// Bit set of `Person::HAS_HEAD`.
    pub flags: u32,
    pub x: f32,
    pub y: f32,
    /// Body orientation, wrapped to (-pi, pi].
    pub theta: f32,
    /// Head orientation, wrapped to (-pi, pi]; meaningful only when `has_head()`.
    pub theta_head: f32,
}

impl Person {
    /// `theta_head` holds a measured head orientation.
    pub const HAS_HEAD: u32 = 1;

    /// A person with body orientation only. Angles are wrapped here.
    pub fn new(id: u32, x: f32, y: f32, theta: f32) -> Self {
        Self { id, flags: 0, x, y, theta: wrap_angle(theta), theta_head: 0.0 }
    }

    /// Adds a head orientation (wrapped).
    pub fn with_head(mut self, theta_head: f32) -> Self {
        self.theta_head = wrap_angle(theta_head);
        self.flags |= Self::HAS_HEAD;
        self
    }

    pub fn has_head(&self) -> bool {
        self.flags & Self::HAS_HEAD != 0
    }

    /// True when every coordinate is finite, the precondition of every detector.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite() && self.theta_head.is_finite()
    }
}

/// Wraps an angle to (-pi, pi]. Non-finite input stays non-finite so callers can reject it.
pub fn wrap_angle(a: f32) -> f32 {
    if !a.is_finite() {
        return a;
    }
    let w = a - (2.0 * PI) * ((a + PI) / (2.0 * PI)).floor();
    // `w` is in [-pi, pi); move the lower end to +pi so the interval is (-pi, pi].
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

/// The capacity of a fixed-size container was exceeded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("capacity of {capacity} exceeded")]
pub struct CapacityExceeded {
    pub capacity: usize,
}

/// The people of one instant.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Time of validity, seconds.
    pub t: f64,
    count: u32,
    /// Bit set of `Frame::OVERFLOW`.
    pub flags: u32,
    people: [Person; MAX_PEOPLE],
}

impl Default for Frame {
    fn default() -> Self {
        Self::new(0.0)
    }
}

impl Frame {
    /// More people were offered than fit; the extra ones were refused.
    pub const OVERFLOW: u32 = 1;

    pub const fn new(t: f64) -> Self {
        Self {
            t,
            count: 0,
            flags: 0,
            people: [Person { id: 0, flags: 0, x: 0.0, y: 0.0, theta: 0.0, theta_head: 0.0 }; MAX_PEOPLE],
        }
    }

    /// Appends a person, or refuses and sets `OVERFLOW` when the frame is full.
    pub fn push(&mut self, p: Person) -> Result<(), CapacityExceeded> {
        let n = self.count as usize;
        if n >= MAX_PEOPLE {
            self.flags |= Self::OVERFLOW;
            return Err(CapacityExceeded { capacity: MAX_PEOPLE });
        }
        self.people[n] = p;
        self.count += 1;
        Ok(())
    }

    /// Builds a frame from a slice, failing (not truncating) when it holds more than `MAX_PEOPLE`.
    pub fn from_people(t: f64, people: &[Person]) -> Result<Self, CapacityExceeded> {
        let mut f = Self::new(t);
        for p in people {
            f.push(*p)?;
        }
        Ok(f)
    }

    pub fn clear(&mut self) {
        self.count = 0;
        self.flags = 0;
    }

    pub fn people(&self) -> &[Person] {
        &self.people[..self.count as usize]
    }

    pub fn len(&self) -> usize {
        self.count as usize
    }

    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    pub fn overflowed(&self) -> bool {
        self.flags & Self::OVERFLOW != 0
    }
}

/// A partition of a frame's people into groups: `label(i)` is the group of `frame.people()[i]`.
///
/// Labels are canonical (groups numbered in order of their first member), so two groupings of the
/// same people are equal exactly when they are the same partition. A person alone is a group of one.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Grouping {
    count: u32,
    group_count: u32,
    labels: [u8; MAX_PEOPLE],
}

/// Equal when they are the same partition of the same people (the unused tail of the label array,
/// which may hold stale labels, is not compared).
impl PartialEq for Grouping {
    fn eq(&self, other: &Self) -> bool {
        self.group_count == other.group_count && self.labels() == other.labels()
    }
}

impl Eq for Grouping {}

impl Default for Grouping {
    fn default() -> Self {
        Self { count: 0, group_count: 0, labels: [0; MAX_PEOPLE] }
    }
}

impl Grouping {
    /// Everyone alone.
    pub fn singletons(n: usize) -> Result<Self, CapacityExceeded> {
        let mut g = Self::default();
        g.set_singletons(n)?;
        Ok(g)
    }

    /// Resets to everyone alone without building a new value.
    pub fn set_singletons(&mut self, n: usize) -> Result<(), CapacityExceeded> {
        if n > MAX_PEOPLE {
            return Err(CapacityExceeded { capacity: MAX_PEOPLE });
        }
        for (i, l) in self.labels.iter_mut().enumerate().take(n) {
            *l = i as u8;
        }
        self.count = n as u32;
        self.group_count = n as u32;
        Ok(())
    }

    /// Builds a grouping from arbitrary per-person labels (any integers; equal means same group).
    pub fn from_labels(labels: &[usize]) -> Result<Self, CapacityExceeded> {
        let mut g = Self::default();
        g.set_from_labels(labels)?;
        Ok(g)
    }

    /// Canonicalises `labels` into `self` without allocating.
    pub fn set_from_labels(&mut self, labels: &[usize]) -> Result<(), CapacityExceeded> {
        let n = labels.len();
        if n > MAX_PEOPLE {
            return Err(CapacityExceeded { capacity: MAX_PEOPLE });
        }
        let mut next = 0u8;
        for i in 0..n {
            // The first earlier person with the same raw label gives the canonical label.
            match (0..i).find(|&j| labels[j] == labels[i]) {
                Some(j) => self.labels[i] = self.labels[j],
                None => {
                    self.labels[i] = next;
                    next += 1;
                }
            }
        }
        self.count = n as u32;
        self.group_count = u32::from(next);
        Ok(())
    }

    /// Number of people covered.
    pub fn len(&self) -> usize {
        self.count as usize
    }

    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Number of groups, groups of one included.
    pub fn group_count(&self) -> usize {
        self.group_count as usize
    }

    /// Canonical labels, one per person.
    pub fn labels(&self) -> &[u8] {
        &self.labels[..self.count as usize]
    }

    /// Indices (into the frame's people) of the members of group `g`, in order.
    pub fn members(&self, g: usize) -> impl Iterator<Item = usize> + '_ {
        self.labels().iter().enumerate().filter(move |(_, &l)| usize::from(l) == g).map(|(i, _)| i)
    }

    pub fn group_size(&self, g: usize) -> usize {
        self.labels().iter().filter(|&&l| usize::from(l) == g).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_maps_into_half_open_interval() {
        for (a, w) in [
            (0.0f32, 0.0f32),
            (PI, PI),
            (-PI, PI),
            (3.0 * PI, PI),
            (9.6, 9.6 - 4.0 * PI),
            (-4.76, -4.76 + 2.0 * PI),
        ] {
            assert!((wrap_angle(a) - w).abs() < 1e-5, "wrap({a}) = {} want {w}", wrap_angle(a));
        }
        assert!(wrap_angle(f32::NAN).is_nan());
    }

    #[test]
    fn frame_reports_overflow_instead_of_truncating() {
        let mut f = Frame::new(1.0);
        for i in 0..MAX_PEOPLE {
            f.push(Person::new(i as u32, 0.0, 0.0, 0.0)).unwrap();
        }
        assert!(!f.overflowed());
        assert_eq!(f.push(Person::new(99, 0.0, 0.0, 0.0)), Err(CapacityExceeded { capacity: MAX_PEOPLE }));
        assert!(f.overflowed());
        assert_eq!(f.len(), MAX_PEOPLE);
        let too_many = vec![Person::default(); MAX_PEOPLE + 1];
        assert!(Frame::from_people(0.0, &too_many).is_err());
    }

    #[test]
    fn grouping_labels_are_canonical() {
        let a = Grouping::from_labels(&[7, 3, 7, 9, 3]).unwrap();
        let b = Grouping::from_labels(&[0, 1, 0, 2, 1]).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.labels(), &[0, 1, 0, 2, 1]);
        assert_eq!(a.group_count(), 3);
        assert_eq!(a.members(1).collect::<Vec<_>>(), vec![1, 4]);
        assert_eq!(a.group_size(0), 2);
        assert_eq!(Grouping::singletons(3).unwrap().group_count(), 3);
        assert!(Grouping::from_labels(&[0; MAX_PEOPLE + 1]).is_err());
        // Reusing a grouping for fewer people leaves stale labels behind; equality ignores them.
        let mut reused = Grouping::from_labels(&[0, 1, 2, 3]).unwrap();
        reused.set_from_labels(&[5, 5]).unwrap();
        assert_eq!(reused, Grouping::from_labels(&[1, 1]).unwrap());
    }
}
