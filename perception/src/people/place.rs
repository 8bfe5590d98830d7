//! Detections -> people on the floor: each box placed at its robust box depth through the camera
//! model, and boxes that land on a person already placed merged into that person.
//!
//! Why merge on the floor rather than in the image: the detector often fires on parts of a person
//! (a leg, the torso, an arm side) as well as on the whole body, with boxes that overlap the whole
//! box by less than image NMS's IoU (the IoU 0.4 NMS keeps them). In the image a fragment and a
//! second person standing behind the first look alike; on the floor they do not: a fragment lands
//! within a body width of the person it belongs to, a second person does not (two people's centres
//! are at least a shoulder width apart). Of the boxes merged into one person the largest stands for
//! it (the whole body rather than a part; measured against keeping the best-scoring box, which is
//! often a fragment: `sang eval perception` recall of unoccluded people 0.81 against 0.68). Allocates
//! nothing.

use glam::Vec2;

use super::boxes::PixelBox;
use super::depth::box_depth;
use super::project::{CameraModel, Pose2};
use super::Detections;
use crate::scene::MAX_PEOPLE;

/// Two placed detections closer than this on the floor are one person (m): about the width of a
/// person's shoulders, under the closest two people stand side by side.
pub const MIN_PERSON_SEPARATION_M: f32 = 0.45;

/// This cycle's placed detections, best first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placements {
    /// Box and world bearing from the camera: the orientation network's input.
    items: [(PixelBox, f32); MAX_PEOPLE],
    /// Floor position (frame of the pose given to [`Placements::place`]).
    floor: [Vec2; MAX_PEOPLE],
    /// Index of each placed box in the detections.
    detection: [usize; MAX_PEOPLE],
    len: usize,
    /// Detections with no valid depth in their box, this call.
    pub unplaced: usize,
    /// Detections merged into another placed within the separation, this call.
    pub merged: usize,
}

impl Default for Placements {
    fn default() -> Self {
        Self {
            items: [(PixelBox::default(), 0.0); MAX_PEOPLE],
            floor: [Vec2::ZERO; MAX_PEOPLE],
            detection: [0; MAX_PEOPLE],
            len: 0,
            unplaced: 0,
            merged: 0,
        }
    }
}

impl Placements {
    /// Places `dets` (best first, as the detector returns them) seen by `camera` at robot `pose`
    /// in the `width x height` depth image `depth_mm`, merging detections closer than
    /// `min_separation_m` on the floor into the better one.
    #[allow(clippy::too_many_arguments)]
    pub fn place(
        &mut self,
        camera: &CameraModel,
        pose: Pose2,
        depth_mm: &[u16],
        width: usize,
        height: usize,
        dets: &Detections,
        min_separation_m: f32,
    ) {
        self.len = 0;
        self.unplaced = 0;
        self.merged = 0;
        let min2 = min_separation_m * min_separation_m;
        for (i, b) in dets.as_slice().iter().enumerate() {
            let (u, v) = b.centre();
            let Some(p) = box_depth(depth_mm, width, height, b).and_then(|d| camera.to_floor(pose, u, v, d))
            else {
                self.unplaced += 1;
                continue;
            };
            if let Some(k) = self.floor[..self.len].iter().position(|q| q.distance_squared(p) < min2) {
                self.merged += 1;
                // The larger box stands for the person: fragments are smaller than the whole body.
                if b.area() > self.items[k].0.area() {
                    self.items[k] = (*b, camera.bearing_to(pose, p));
                    self.floor[k] = p;
                    self.detection[k] = i;
                }
                continue;
            }
            // Detections never exceed MAX_PEOPLE (their capacity), so neither does `len`.
            if self.len < MAX_PEOPLE {
                self.items[self.len] = (*b, camera.bearing_to(pose, p));
                self.floor[self.len] = p;
                self.detection[self.len] = i;
                self.len += 1;
            }
        }
    }

    /// Placed people.
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// `(box, bearing)` of each placed person, for [`super::onnx::OrientationEstimator::estimate_batch`].
    pub fn items(&self) -> &[(PixelBox, f32)] {
        &self.items[..self.len]
    }
    /// Floor position of each placed person.
    pub fn floor(&self) -> &[Vec2] {
        &self.floor[..self.len]
    }
    /// Index in the detections of each placed person.
    pub fn detection(&self) -> &[usize] {
        &self.detection[..self.len]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A depth image of the default camera at `d_mm` everywhere.
    fn flat(d_mm: u16) -> Vec<u16> {
        let cam = CameraModel::default();
        vec![d_mm; cam.width * cam.height]
    }

    /// `boxes` seen by the default camera at the origin in `depth`, merged at `min_separation_m`.
    fn place(depth: &[u16], boxes: &[PixelBox], min_separation_m: f32) -> Placements {
        let cam = CameraModel::default();
        let mut dets = Detections::default();
        for b in boxes {
            dets.push(*b);
        }
        let mut p = Placements::default();
        p.place(&cam, Pose2::default(), depth, cam.width, cam.height, &dets, min_separation_m);
        p
    }

    #[test]
    fn a_fragment_of_a_placed_person_is_merged_and_a_second_person_is_kept() {
        let depth = flat(3000);
        // Whole body, a leg fragment inside it (IoU with the body well under 0.4), and a person
        // a metre to the side at the same depth.
        let dets = [
            PixelBox::new(300.0, 150.0, 360.0, 400.0, 0.95),
            PixelBox::new(330.0, 280.0, 350.0, 400.0, 0.9),
            PixelBox::new(480.0, 150.0, 540.0, 400.0, 0.8),
        ];
        assert!(dets[0].iou(&dets[1]) < 0.4);
        let p = place(&depth, &dets, MIN_PERSON_SEPARATION_M);
        assert_eq!((p.len(), p.merged, p.unplaced), (2, 1, 0));
        assert_eq!(p.detection(), &[0, 2]);
        assert!(p.floor()[0].distance(p.floor()[1]) > 0.8);
        // A fragment that scores better than its whole body: the body's box still stands for it.
        let frag_first = [
            PixelBox::new(330.0, 280.0, 350.0, 400.0, 0.97),
            PixelBox::new(300.0, 150.0, 360.0, 400.0, 0.95),
        ];
        let p = place(&depth, &frag_first, MIN_PERSON_SEPARATION_M);
        assert_eq!((p.len(), p.merged), (1, 1));
        assert_eq!(p.detection(), &[1]);
        assert_eq!(p.items()[0].0, frag_first[1]);
        // With no merging, all three are placed.
        let p = place(&depth, &dets, 0.0);
        assert_eq!((p.len(), p.merged), (3, 0));
    }

    #[test]
    fn a_person_behind_another_in_the_image_is_kept() {
        // Left half of the image at 2 m, right half at 4 m: two overlapping boxes straddling the
        // edge sample different depths.
        let w = CameraModel::default().width;
        let mut depth = flat(2000);
        for row in depth.chunks_mut(w) {
            row[w / 2..].fill(4000);
        }
        let dets =
            [PixelBox::new(250.0, 150.0, 310.0, 400.0, 0.9), PixelBox::new(330.0, 200.0, 380.0, 360.0, 0.8)];
        let p = place(&depth, &dets, MIN_PERSON_SEPARATION_M);
        assert_eq!((p.len(), p.merged), (2, 0));
    }

    #[test]
    fn a_box_without_depth_is_unplaced() {
        let p = place(&flat(0), &[PixelBox::new(300.0, 150.0, 360.0, 400.0, 0.95)], MIN_PERSON_SEPARATION_M);
        assert_eq!((p.len(), p.unplaced), (0, 1));
    }
}
