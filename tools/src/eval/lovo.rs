//! Leave-one-venue-out: for each venue in turn, a detector is tuned or trained on the other venues
//! (and, optionally, generated scenes) and scored on every annotated frame of the venue it never saw.
//!
//! The folds are built here and nowhere else, and every fold is checked for leaks before anything
//! learns from it: no frame of the held-out venue may appear, by content, among the training frames
//! (see [`Fold::new`]). The check looks at the geometry of a frame, not at its name or timestamp, so
//! the same recording loaded under two names, or a converted copy of it, is caught too.

use std::collections::BTreeSet;

use anyhow::ensure;

use crate::data::AnnotatedFrame;

/// The venues of issue 20, in report order: dataset names as `data::load` resolves them.
pub const DEFAULT_VENUES: [&str; 4] = ["salsa-ps", "salsa-cpp", "cocktail-party", "synth"];

/// One venue: a label for reports and its annotated frames (unannotated frames are dropped on load).
#[derive(Debug, Clone)]
pub struct Venue {
    pub label: String,
    pub frames: Vec<AnnotatedFrame>,
}

impl Venue {
    /// Keeps the annotated frames of `frames`; fails when none is annotated.
    pub fn new(label: &str, frames: Vec<AnnotatedFrame>) -> anyhow::Result<Self> {
        let frames: Vec<AnnotatedFrame> = frames.into_iter().filter(|f| f.groups.is_some()).collect();
        ensure!(!frames.is_empty(), "venue {label} has no annotated frames");
        Ok(Self { label: label.to_owned(), frames })
    }
}

/// A named set of training frames (one venue, or the generated scenes).
#[derive(Debug, Clone)]
pub struct TrainingSet<'a> {
    pub label: String,
    pub frames: Vec<&'a AnnotatedFrame>,
}

/// One fold of the protocol: the held-out venue's frames and what may be learnt from.
#[derive(Debug, Clone)]
pub struct Fold<'a> {
    pub held_out: usize,
    pub test: Vec<&'a AnnotatedFrame>,
    /// The other venues, in venue order, then the generated scenes (when given).
    pub train: Vec<TrainingSet<'a>>,
}

impl<'a> Fold<'a> {
    /// Fold `held_out` of `venues`, with `synthetic` as one more training set when it is not empty.
    /// Fails when the held-out venue shares a frame (by [`fingerprint`]) with any training set.
    pub fn new(venues: &'a [Venue], held_out: usize, synthetic: Option<&'a Venue>) -> anyhow::Result<Self> {
        ensure!(held_out < venues.len(), "fold {held_out} of {} venues", venues.len());
        ensure!(venues.len() >= 2, "leave-one-venue-out needs at least two venues");
        let test: Vec<&AnnotatedFrame> = venues[held_out].frames.iter().collect();
        let train: Vec<TrainingSet> = venues
            .iter()
            .enumerate()
            .filter(|&(v, _)| v != held_out)
            .map(|(_, v)| v)
            .chain(synthetic)
            .map(|v| TrainingSet { label: v.label.clone(), frames: v.frames.iter().collect() })
            .collect();
        let fold = Self { held_out, test, train };
        fold.check_no_leak(&venues[held_out].label)?;
        Ok(fold)
    }

    /// Every training frame, set after set.
    pub fn train_frames(&self) -> Vec<&'a AnnotatedFrame> {
        self.train.iter().flat_map(|s| s.frames.iter().copied()).collect()
    }

    /// The training sets' frames, one list per set: all a per-fold tuning may score.
    pub fn training_sets(&self) -> Vec<Vec<&'a AnnotatedFrame>> {
        self.train.iter().map(|s| s.frames.clone()).collect()
    }

    /// The training sets as `label (N frames)`, for reports and checkpoints.
    pub fn describe_training(&self) -> Vec<String> {
        self.train.iter().map(|s| format!("{} ({} frames)", s.label, s.frames.len())).collect()
    }

    fn check_no_leak(&self, held_out: &str) -> anyhow::Result<()> {
        let held: BTreeSet<Vec<u32>> = self.test.iter().filter_map(|f| fingerprint(f)).collect();
        for set in &self.train {
            let shared =
                set.frames.iter().filter_map(|f| fingerprint(f)).filter(|p| held.contains(p)).count();
            ensure!(
                shared == 0,
                "leak: {shared} frame(s) of training set {} are frames of the held-out venue {held_out} \
                 (same people at the same distances); the venues overlap",
                set.label
            );
        }
        Ok(())
    }
}

/// Stretches `frame` about its centroid so that its people's median nearest-neighbour distance is
/// `target_m` (per-frame scale normalisation: the frame's own people only, so nothing crosses
/// frames or venues). Frames of fewer than two people are left as they are.
pub fn normalise_spacing(frame: &mut AnnotatedFrame, target_m: f32) {
    if frame.people.len() < 2 {
        return;
    }
    let k = target_m / sang_perception::growl::median_nearest_distance(&frame.people);
    let n = frame.people.len() as f32;
    let cx = frame.people.iter().map(|p| p.x).sum::<f32>() / n;
    let cy = frame.people.iter().map(|p| p.y).sum::<f32>() / n;
    for p in &mut frame.people {
        p.x = cx + k * (p.x - cx);
        p.y = cy + k * (p.y - cy);
    }
}

/// What identifies a frame's content whatever its timestamp, ids, origin or heading: the sorted
/// pairwise distances of its people in centimetres. `None` for frames of fewer than three people,
/// whose one distance (or none) could repeat by chance between unrelated recordings.
pub fn fingerprint(frame: &AnnotatedFrame) -> Option<Vec<u32>> {
    let p = &frame.people;
    if p.len() < 3 {
        return None;
    }
    let mut d = Vec::with_capacity(p.len() * (p.len() - 1) / 2);
    for i in 0..p.len() {
        for j in (i + 1)..p.len() {
            let (dx, dy) = (f64::from(p[i].x - p[j].x), f64::from(p[i].y - p[j].y));
            d.push((100.0 * (dx * dx + dy * dy).sqrt()).round() as u32);
        }
    }
    d.sort_unstable();
    Some(d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sang_perception::Person;

    fn frame(t: f64, offset: f32, spacing: f32) -> AnnotatedFrame {
        let people: Vec<Person> = (0..4)
            .map(|i| Person::new(i + 1, offset + spacing * i as f32, 0.3 * (i * i) as f32, 0.0))
            .collect();
        AnnotatedFrame { t, people, groups: Some(vec![vec![1, 2], vec![3, 4]]) }
    }

    fn venue(label: &str, first_spacing: f32) -> Venue {
        let frames = (0..5).map(|k| frame(k as f64, 0.0, first_spacing + 0.1 * k as f32)).collect();
        Venue::new(label, frames).unwrap()
    }

    #[test]
    fn the_held_out_venue_never_reaches_training() {
        let venues = [venue("a", 1.0), venue("b", 2.0), venue("c", 3.0)];
        let synth = venue("generated", 4.0);
        for held_out in 0..venues.len() {
            let fold = Fold::new(&venues, held_out, Some(&synth)).unwrap();
            assert_eq!(fold.test.len(), venues[held_out].frames.len());
            assert!(fold.test.iter().all(|f| venues[held_out].frames.iter().any(|g| std::ptr::eq(*f, g))));
            let labels: Vec<&str> = fold.train.iter().map(|s| s.label.as_str()).collect();
            let mut want: Vec<&str> = venues
                .iter()
                .enumerate()
                .filter(|(v, _)| *v != held_out)
                .map(|(_, v)| v.label.as_str())
                .collect();
            want.push("generated");
            assert_eq!(labels, want);
            // Every training frame belongs to another venue or the generated set, never to the held-out one.
            for f in fold.train_frames() {
                assert!(!venues[held_out].frames.iter().any(|g| std::ptr::eq(f, g)));
            }
            assert_eq!(fold.train_frames().len(), 5 * venues.len());
        }
    }

    #[test]
    fn per_fold_tuning_scores_training_frames_only() {
        use crate::detect::DetectorRun;
        use crate::tune::{ospace_grid, search, tune_ospace};
        use sang_perception::features::Orientation;
        use sang_perception::ospace::StrideScale;
        let venues = [venue("a", 1.0), venue("b", 2.0), venue("c", 3.0)];
        let synth = venue("generated", 4.0);
        let configs = [1u8, 2, 3];
        for held_out in 0..venues.len() {
            let fold = Fold::new(&venues, held_out, Some(&synth)).unwrap();
            // What the o-space tuning of `run_lovo` scores: `fold.training_sets()`, through `search`.
            let mut seen: Vec<*const AnnotatedFrame> = Vec::new();
            search("spy", &configs, &fold.training_sets(), false, |_, frames| {
                seen.extend(frames.iter().map(|f| *f as *const AnnotatedFrame));
                Ok(DetectorRun {
                    groups: frames.iter().map(|f| f.groups.clone().unwrap_or_default()).collect(),
                    us_per_frame: 0.0,
                })
            })
            .unwrap();
            assert_eq!(seen.len(), configs.len() * fold.train_frames().len());
            for f in &seen {
                assert!(!venues[held_out].frames.iter().any(|g| std::ptr::eq(*f, g)), "fold {held_out}");
                assert!(fold.train_frames().iter().any(|g| std::ptr::eq(*f, *g)));
            }
            let grid = ospace_grid(&[Orientation::Body], &[StrideScale::Spacing]);
            assert!(tune_ospace(&grid[..4], &fold.training_sets(), false).is_ok());
        }
    }

    #[test]
    fn a_copy_of_a_held_out_frame_in_training_is_refused() {
        let mut b = venue("b", 2.0);
        // Venue b holds one frame of venue a, moved, renumbered and retimed: still a leak.
        let mut copy = frame(99.0, 7.5, 1.2);
        for p in &mut copy.people {
            p.id += 10;
        }
        copy.groups = Some(vec![vec![11, 12], vec![13, 14]]);
        b.frames.push(copy);
        let venues = [venue("a", 1.0), b, venue("c", 3.0)];
        let err = Fold::new(&venues, 0, None).unwrap_err().to_string();
        assert!(err.contains("leak") && err.contains("training set b"), "{err}");
        // The same overlap through the generated set is caught as well.
        let venues = [venue("a", 1.0), venue("c", 3.0)];
        let mut synth = venue("generated", 4.0);
        synth.frames.push(frame(0.0, -3.0, 1.0));
        assert!(Fold::new(&venues, 0, Some(&synth)).is_err());
        assert!(Fold::new(&venues, 1, Some(&synth)).is_ok());
    }

    #[test]
    fn normalised_spacing_is_the_target_and_keeps_the_shape() {
        let mut f = frame(0.0, 2.0, 1.7);
        let before = fingerprint(&f).unwrap();
        normalise_spacing(&mut f, 0.7);
        let now = sang_perception::growl::median_nearest_distance(&f.people);
        assert!((now - 0.7).abs() < 1e-5, "{now}");
        let after = fingerprint(&f).unwrap();
        // Every distance shrank by the same factor.
        let k = f64::from(after[after.len() - 1]) / f64::from(before[before.len() - 1]);
        assert!(before.iter().zip(&after).all(|(&b, &a)| (f64::from(b) * k - f64::from(a)).abs() <= 1.5));
        assert!(k < 0.9);
    }

    #[test]
    fn fingerprints_ignore_pose_and_tell_frames_apart() {
        let a = frame(0.0, 0.0, 1.0);
        let moved = frame(5.0, 3.0, 1.0);
        assert_eq!(fingerprint(&a), fingerprint(&moved));
        assert_ne!(fingerprint(&a), fingerprint(&frame(0.0, 0.0, 1.05)));
        let pair = AnnotatedFrame { t: 0.0, people: a.people[..2].to_vec(), groups: None };
        assert_eq!(fingerprint(&pair), None);
    }
}
