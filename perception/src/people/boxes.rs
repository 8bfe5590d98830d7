//! Pixel boxes and fixed-capacity detection lists.

use crate::scene::MAX_PEOPLE;

/// An axis-aligned box in full-resolution image pixels (`x1`, `y1` exclusive) with a score.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PixelBox {
    pub x0: f32,
    pub y0: f32,
    pub x1: f32,
    pub y1: f32,
    /// Detector confidence in [0, 1] (1 for ground truth).
    pub score: f32,
}

impl PixelBox {
    /// A box from its corners.
    pub const fn new(x0: f32, y0: f32, x1: f32, y1: f32, score: f32) -> Self {
        Self { x0, y0, x1, y1, score }
    }
    pub fn width(&self) -> f32 {
        (self.x1 - self.x0).max(0.0)
    }
    pub fn height(&self) -> f32 {
        (self.y1 - self.y0).max(0.0)
    }
    pub fn area(&self) -> f32 {
        self.width() * self.height()
    }
    /// Centre `(x, y)`.
    pub fn centre(&self) -> (f32, f32) {
        (0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1))
    }
    /// All four corners finite and `x0 <= x1`, `y0 <= y1`.
    pub fn is_valid(&self) -> bool {
        [self.x0, self.y0, self.x1, self.y1, self.score].iter().all(|v| v.is_finite())
            && self.x0 <= self.x1
            && self.y0 <= self.y1
    }
    /// Intersection over union (0 when either box is empty).
    pub fn iou(&self, other: &PixelBox) -> f32 {
        let w = (self.x1.min(other.x1) - self.x0.max(other.x0)).max(0.0);
        let h = (self.y1.min(other.y1) - self.y0.max(other.y0)).max(0.0);
        let inter = w * h;
        let union = self.area() + other.area() - inter;
        if union > 0.0 {
            inter / union
        } else {
            0.0
        }
    }
}

/// At most [`MAX_PEOPLE`] boxes, best first after [`Detections::nms`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detections {
    boxes: [PixelBox; MAX_PEOPLE],
    count: usize,
    /// Candidates refused because the list was full (reported, never silent).
    pub dropped: u32,
}

impl Default for Detections {
    fn default() -> Self {
        Self { boxes: [PixelBox::default(); MAX_PEOPLE], count: 0, dropped: 0 }
    }
}

impl Detections {
    pub fn clear(&mut self) {
        self.count = 0;
        self.dropped = 0;
    }
    /// Appends `b`; counts it as dropped when full.
    pub fn push(&mut self, b: PixelBox) -> bool {
        if self.count == MAX_PEOPLE {
            self.dropped += 1;
            return false;
        }
        self.boxes[self.count] = b;
        self.count += 1;
        true
    }
    pub fn as_slice(&self) -> &[PixelBox] {
        &self.boxes[..self.count]
    }
    pub fn len(&self) -> usize {
        self.count
    }
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Greedy non-maximum suppression of the list in place (see [`nms_in_place`]).
    pub fn nms(&mut self, iou: f32) {
        self.count = nms_in_place(&mut self.boxes[..self.count], iou);
    }
}

/// Greedy non-maximum suppression over `b` in place: sorts by score (descending, ties broken by
/// position for determinism), keeps a box unless it overlaps an already kept one by IoU above `iou`,
/// and returns how many are kept (at the front of `b`). Allocates nothing.
pub fn nms_in_place(b: &mut [PixelBox], iou: f32) -> usize {
    b.sort_unstable_by(|p, q| {
        q.score.total_cmp(&p.score).then(p.x0.total_cmp(&q.x0)).then(p.y0.total_cmp(&q.y0))
    });
    let mut kept = 0;
    for i in 0..b.len() {
        let cand = b[i];
        if b[..kept].iter().all(|k| k.iou(&cand) <= iou) {
            b[kept] = cand;
            kept += 1;
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_hand_computed_boxes() {
        let a = PixelBox::new(0.0, 0.0, 10.0, 10.0, 1.0);
        let b = PixelBox::new(5.0, 0.0, 15.0, 10.0, 1.0);
        assert!((a.iou(&b) - 50.0 / 150.0).abs() < 1e-6);
        assert_eq!(a.iou(&PixelBox::new(20.0, 20.0, 30.0, 30.0, 1.0)), 0.0);
        assert_eq!(a.iou(&a), 1.0);
        assert_eq!(PixelBox::default().iou(&PixelBox::default()), 0.0);
    }

    #[test]
    fn nms_keeps_the_best_of_overlapping_boxes() {
        let mut d = Detections::default();
        d.push(PixelBox::new(0.0, 0.0, 10.0, 10.0, 0.6));
        d.push(PixelBox::new(1.0, 0.0, 11.0, 10.0, 0.9));
        d.push(PixelBox::new(50.0, 0.0, 60.0, 10.0, 0.7));
        d.nms(0.4);
        let s: Vec<f32> = d.as_slice().iter().map(|b| b.score).collect();
        assert_eq!(s, vec![0.9, 0.7]);
    }

    #[test]
    fn a_full_list_counts_what_it_refuses() {
        let mut d = Detections::default();
        for i in 0..MAX_PEOPLE + 3 {
            d.push(PixelBox::new(i as f32, 0.0, i as f32 + 1.0, 1.0, 0.5));
        }
        assert_eq!((d.len(), d.dropped), (MAX_PEOPLE, 3));
    }
}
