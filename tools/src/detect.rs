//! Running a group detector over dataset frames and turning its groupings into id lists.

use std::time::Instant;

use anyhow::Context;
use sang_perception::ahc::{AhcConfig, AhcDetector};
use sang_perception::growl::{Decoder, GrowlDetector, GrowlModel};
use sang_perception::ospace::{OspaceConfig, OspaceDetector};
use sang_perception::{Frame, Grouping};

use crate::data::AnnotatedFrame;

/// A detector's output on a list of frames, with the time spent inside the detector only.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorRun {
    /// Per frame, the groups as lists of person ids (groups of one included).
    pub groups: Vec<Vec<Vec<u32>>>,
    pub us_per_frame: f64,
}

/// The groups of a grouping, as lists of the frame's person ids, in canonical group order.
pub fn ids_of(frame: &Frame, grouping: &Grouping) -> Vec<Vec<u32>> {
    let people = frame.people();
    (0..grouping.group_count()).map(|g| grouping.members(g).map(|i| people[i].id).collect()).collect()
}

/// Copies a dataset frame into the fixed-capacity onboard frame.
pub fn onboard_frame(f: &AnnotatedFrame) -> anyhow::Result<Frame> {
    Frame::from_people(f.t, &f.people)
        .with_context(|| format!("frame t={} has {} people", f.t, f.people.len()))
}

/// Runs AHC on every frame. Frames are converted up front so the timing covers detection alone.
pub fn run_ahc(config: &AhcConfig, frames: &[&AnnotatedFrame]) -> anyhow::Result<DetectorRun> {
    let onboard: Vec<Frame> = frames.iter().map(|f| onboard_frame(f)).collect::<anyhow::Result<_>>()?;
    let mut detector = AhcDetector::new(*config).context("invalid AHC configuration")?;
    let mut groupings = vec![Grouping::default(); onboard.len()];
    let start = Instant::now();
    for (frame, out) in onboard.iter().zip(groupings.iter_mut()) {
        detector.detect(frame, out).with_context(|| format!("AHC failed on frame t={}", frame.t))?;
    }
    let elapsed = start.elapsed().as_secs_f64();
    let groups = onboard.iter().zip(&groupings).map(|(f, g)| ids_of(f, g)).collect();
    Ok(DetectorRun { groups, us_per_frame: 1e6 * elapsed / onboard.len().max(1) as f64 })
}

/// Runs the o-space detector on every frame. Frames are converted up front so the timing covers
/// detection alone. People it could not use (non-finite input) are counted and reported once.
pub fn run_ospace(config: &OspaceConfig, frames: &[&AnnotatedFrame]) -> anyhow::Result<DetectorRun> {
    let onboard: Vec<Frame> = frames.iter().map(|f| onboard_frame(f)).collect::<anyhow::Result<_>>()?;
    let mut detector = OspaceDetector::new(*config).context("invalid o-space configuration")?;
    let mut groupings = vec![Grouping::default(); onboard.len()];
    let mut non_finite = 0;
    let start = Instant::now();
    for (frame, out) in onboard.iter().zip(groupings.iter_mut()) {
        let report =
            detector.detect(frame, out).with_context(|| format!("o-space failed on frame t={}", frame.t))?;
        non_finite += report.non_finite;
    }
    let elapsed = start.elapsed().as_secs_f64();
    if non_finite > 0 {
        eprintln!(
            "o-space: {non_finite} person-frame(s) had a non-finite position or orientation and stood alone"
        );
    }
    let groups = onboard.iter().zip(&groupings).map(|(f, g)| ids_of(f, g)).collect();
    Ok(DetectorRun { groups, us_per_frame: 1e6 * elapsed / onboard.len().max(1) as f64 })
}

/// GROWL's link probabilities blended with the o-space detector's co-membership (1 for a pair it
/// puts in one group, 0 otherwise) with weight `weight`, decoded by average linkage
/// ([`GrowlDetector::detect_blended`]). The timing covers both detectors.
pub fn run_growl_ospace(
    model: &GrowlModel,
    ospace: &OspaceConfig,
    weight: f32,
    frames: &[&AnnotatedFrame],
) -> anyhow::Result<DetectorRun> {
    let onboard: Vec<Frame> = frames.iter().map(|f| onboard_frame(f)).collect::<anyhow::Result<_>>()?;
    let mut growl = GrowlDetector::new(model, Decoder::AverageLinkage);
    let mut votes = OspaceDetector::new(*ospace).context("invalid o-space configuration")?;
    let mut together = Grouping::default();
    let mut groupings = vec![Grouping::default(); onboard.len()];
    let start = Instant::now();
    for (frame, out) in onboard.iter().zip(groupings.iter_mut()) {
        votes
            .detect(frame, &mut together)
            .with_context(|| format!("o-space failed on frame t={}", frame.t))?;
        let labels = together.labels();
        growl
            .detect_blended(frame, weight, |i, j| f32::from(u8::from(labels[i] == labels[j])), out)
            .with_context(|| format!("GROWL failed on frame t={}", frame.t))?;
    }
    let elapsed = start.elapsed().as_secs_f64();
    let groups = onboard.iter().zip(&groupings).map(|(f, g)| ids_of(f, g)).collect();
    Ok(DetectorRun { groups, us_per_frame: 1e6 * elapsed / onboard.len().max(1) as f64 })
}

/// The networks built into the binaries live with the onboard stack, which runs them.
pub use sang_stack::robot::{shipped_growl, SHIPPED_DETECTOR, SHIPPED_ORIENTATION};

/// Runs GROWL with the thesis's decoder (threshold at 0.5, connected components) on every frame.
pub fn run_growl(model: &GrowlModel, frames: &[&AnnotatedFrame]) -> anyhow::Result<DetectorRun> {
    run_growl_with(model, Decoder::Threshold, frames)
}

/// Runs GROWL with a chosen decoder. Frames are converted up front so the timing covers detection alone.
pub fn run_growl_with(
    model: &GrowlModel,
    decoder: Decoder,
    frames: &[&AnnotatedFrame],
) -> anyhow::Result<DetectorRun> {
    let onboard: Vec<Frame> = frames.iter().map(|f| onboard_frame(f)).collect::<anyhow::Result<_>>()?;
    let mut detector = GrowlDetector::new(model, decoder);
    let mut groupings = vec![Grouping::default(); onboard.len()];
    let start = Instant::now();
    for (frame, out) in onboard.iter().zip(groupings.iter_mut()) {
        detector.detect(frame, out).with_context(|| format!("GROWL failed on frame t={}", frame.t))?;
    }
    let elapsed = start.elapsed().as_secs_f64();
    let groups = onboard.iter().zip(&groupings).map(|(f, g)| ids_of(f, g)).collect();
    Ok(DetectorRun { groups, us_per_frame: 1e6 * elapsed / onboard.len().max(1) as f64 })
}

/// Each person's ground-truth group index (people the annotation leaves out stand alone).
pub fn truth_group_of(f: &AnnotatedFrame) -> anyhow::Result<Vec<usize>> {
    let groups = f.groups.as_ref().with_context(|| format!("frame t={} has no ground truth", f.t))?;
    let alone = groups.len();
    Ok(f.people
        .iter()
        .enumerate()
        .map(|(i, p)| groups.iter().position(|g| g.contains(&p.id)).unwrap_or(alone + i))
        .collect())
}

/// GROWL with the authors' published test graph: messages pass only between members of the same
/// ground-truth group. **This leaks ground truth**; it exists only for `--protocol thesis-code`.
pub fn run_growl_truth_graph(
    model: &GrowlModel,
    decoder: Decoder,
    frames: &[&AnnotatedFrame],
) -> anyhow::Result<DetectorRun> {
    let onboard: Vec<Frame> = frames.iter().map(|f| onboard_frame(f)).collect::<anyhow::Result<_>>()?;
    let truth: Vec<Vec<usize>> = frames.iter().map(|f| truth_group_of(f)).collect::<anyhow::Result<_>>()?;
    let mut detector = GrowlDetector::new(model, decoder);
    let mut groupings = vec![Grouping::default(); onboard.len()];
    let start = Instant::now();
    for ((frame, g), out) in onboard.iter().zip(&truth).zip(groupings.iter_mut()) {
        detector
            .detect_with_truth_graph(frame, g, out)
            .with_context(|| format!("GROWL failed on frame t={}", frame.t))?;
    }
    let elapsed = start.elapsed().as_secs_f64();
    let groups = onboard.iter().zip(&groupings).map(|(f, g)| ids_of(f, g)).collect();
    Ok(DetectorRun { groups, us_per_frame: 1e6 * elapsed / onboard.len().max(1) as f64 })
}
