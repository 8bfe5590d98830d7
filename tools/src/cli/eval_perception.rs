//! `sang eval perception`: the shipped (or given) detector and orientation networks on rendered
//! synthetic scenes held out from training, or on a recorded crowd's frames (`--crowd`; see
//! `eval::perception`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use sang_perception::ahc::AhcConfig;
use sang_perception::people::onnx::{OrientationEstimator, PersonDetector};

use crate::detect::{SHIPPED_DETECTOR, SHIPPED_ORIENTATION};
use crate::eval::nav::{load_crowd, CrowdPart};
use crate::eval::perception::{evaluate_perception, EvalScenes};
use sang_perception::people::place::MIN_PERSON_SEPARATION_M;

/// First generator seed of the evaluation scenes: far from the training seeds (0 by default).
pub const EVAL_SEED: u64 = 1_000_000;

#[derive(Debug, Args)]
pub struct EvalPerceptionArgs {
    /// Scenes to render and score.
    #[arg(long, default_value_t = 200)]
    pub frames: usize,
    /// Generator seed of the scenes (the shipped networks trained on seed 0); with --crowd, it
    /// places the robot.
    #[arg(long, default_value_t = EVAL_SEED)]
    pub seed: u64,
    /// Whose people: `synthetic` (the generator's held-out scenes), a dataset name (salsa-ps,
    /// salsa-cpp, cocktail-party, ...) or a frames JSON-lines file; a recording's annotated frames
    /// are taken evenly spaced over it.
    #[arg(long, default_value = "synthetic")]
    pub crowd: String,
    #[command(flatten)]
    pub networks: NetworkFiles,
    /// Lowest detector score kept (default: the detector's decoding default).
    #[arg(long)]
    pub threshold: Option<f32>,
    /// Detections closer than this on the floor are merged into the best one (m; 0 merges none).
    #[arg(long, default_value_t = MIN_PERSON_SEPARATION_M)]
    pub merge_m: f32,
    /// Print one JSON object as the last line.
    #[arg(long)]
    pub json: bool,
}

/// The detector and orientation networks `sang eval perception` and `sang bench perception` run.
#[derive(Debug, Args)]
pub struct NetworkFiles {
    /// Detector ONNX file (default: the shipped one).
    #[arg(long)]
    pub detector: Option<PathBuf>,
    /// Orientation ONNX file (default: the shipped one).
    #[arg(long)]
    pub orientation: Option<PathBuf>,
}

impl NetworkFiles {
    /// Loads both networks (the shipped ones where no file is given).
    pub fn load(&self) -> anyhow::Result<(PersonDetector, OrientationEstimator)> {
        let detector = PersonDetector::from_bytes(&read_or(&self.detector, SHIPPED_DETECTOR)?)
            .context("loading the detector")?;
        let orientation = OrientationEstimator::from_bytes(&read_or(&self.orientation, SHIPPED_ORIENTATION)?)
            .context("loading the orientation network")?;
        Ok((detector, orientation))
    }
}

fn read_or(
    path: &Option<PathBuf>,
    shipped: &'static [u8],
) -> anyhow::Result<std::borrow::Cow<'static, [u8]>> {
    Ok(match path {
        Some(p) => std::fs::read(p).with_context(|| format!("reading {}", p.display()))?.into(),
        None => shipped.into(),
    })
}

pub fn run(a: &EvalPerceptionArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.frames > 0, "--frames must be at least 1");
    let (mut detector, mut orientation) = a.networks.load()?;
    if let Some(t) = a.threshold {
        anyhow::ensure!((0.0..=1.0).contains(&t), "--threshold must lie in [0, 1], got {t}");
        detector.decode.threshold = t;
    }
    let crowd = load_crowd(&a.crowd, CrowdPart::All)?;
    anyhow::ensure!(a.merge_m.is_finite() && a.merge_m >= 0.0, "--merge-m must be finite and >= 0");
    let scenes = EvalScenes { frames: a.frames, seed: a.seed, crowd: crowd.as_ref() };
    let e = evaluate_perception(
        &mut detector,
        &mut orientation,
        &AhcConfig::default(),
        scenes,
        a.merge_m,
        !a.json,
    )?;
    println!("people from {}", crowd.as_ref().map_or("synthetic scenes", |c| c.name.as_str()));
    println!(
        "{} frames ({:.1} people in view each), seeds from {}\n\
         detection @IoU 0.4: precision {:.3}, recall {:.3} (unoccluded within 6 m: {:.3}), mean IoU {:.3}; \
         detector boxes before the floor merge: precision {:.3}, recall {:.3}, {:.1} merged per frame\n\
         orientation: mean absolute error {:.1} deg over {} people (crops from true boxes: {:.1} deg); \
         median {:.1} deg, {:.1} % read facing the other way (error > 135 deg), the rest {:.1} deg\n\
         detection + orientation per frame: p50 {:.0} us, p99 {:.0} us, max {:.0} us; in CPU time (cycle thread + workers) p50 {:.0} us, \
         p99 {:.0} us, max {:.0} us (detector p50 {:.0} / p99 {:.0} us; \
         placement + orientation p50 {:.0} / p99 {:.0} us; {:.1} people placed per frame, at most {})\n\
         groups (AHC default), F1@2/3: from raw sensors {:.3} (missed people kept: {:.3}), from ground truth {:.3}",
        e.frames,
        e.mean_people_per_frame,
        a.seed,
        e.det_precision,
        e.det_recall,
        e.det_recall_unoccluded_6m,
        e.det_mean_iou,
        e.det_precision_boxes,
        e.det_recall_boxes,
        e.mean_merged_per_frame,
        e.orient_mae_deg,
        e.orient_samples,
        e.orient_mae_truth_box_deg,
        e.orient_median_deg,
        100.0 * e.orient_flip_share,
        e.orient_mae_without_flips_deg,
        e.latency_p50_us,
        e.latency_p99_us,
        e.latency_max_us,
        e.latency_cpu_p50_us,
        e.latency_cpu_p99_us,
        e.latency_cpu_max_us,
        e.detect_p50_us,
        e.detect_p99_us,
        e.orient_p50_us,
        e.orient_p99_us,
        e.mean_detections_per_frame,
        e.max_detections_per_frame,
        e.group_f1_raw,
        e.group_f1_raw_all,
        e.group_f1_gt
    );
    if a.json {
        println!("{}", serde_json::to_string(&e)?);
    }
    Ok(())
}

/// `sang bench perception`: the people stage's detection, placement and orientation per frame,
/// timed on the most crowded of many held-out scenes rendered beforehand.
#[derive(Debug, Args)]
pub struct PerceptionBenchArgs {
    /// Held-out synthetic scenes to render (generator seeds from 1,000,000).
    #[arg(long, default_value_t = 400)]
    pub scenes: usize,
    /// The most crowded scenes kept and timed, round-robin.
    #[arg(long, default_value_t = 20)]
    pub keep: usize,
    /// Timed runs.
    #[arg(long, default_value_t = 2000)]
    pub runs: usize,
    #[command(flatten)]
    pub networks: NetworkFiles,
    /// Print one JSON object as the last line.
    #[arg(long)]
    pub json: bool,
}

pub fn bench(a: &PerceptionBenchArgs) -> anyhow::Result<()> {
    let (mut detector, mut orientation) = a.networks.load()?;
    let progress = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let b = crate::eval::perception::bench_people_latency(
        &mut detector,
        &mut orientation,
        a.scenes,
        a.keep,
        a.runs,
        EVAL_SEED,
        progress,
    )?;
    println!(
        "people stage (detect, place, one orientation run) on the {} most crowded of {} held-out scenes \
         ({}-{} people in view; {:.1} placed per run, at most {}), {} runs",
        b.scenes,
        b.scenes_rendered,
        b.people_in_view_min,
        b.people_in_view_max,
        b.people_placed_mean,
        b.people_placed_max,
        b.runs
    );
    println!(
        "wall clock: p50 {:.0} us, p99 {:.0} us, max {:.0} us, p99/p50 {:.2}",
        b.p50_us, b.p99_us, b.max_us, b.p99_over_p50
    );
    println!(
        "CPU time (cycle thread + network workers): p50 {:.0} us, p99 {:.0} us, max {:.0} us, p99/p50 {:.2}",
        b.cpu_p50_us, b.cpu_p99_us, b.cpu_max_us, b.cpu_p99_over_p50
    );
    for s in &b.sections {
        println!(
            "  {:<20} CPU p50 {:>6.0} us  p99 {:>6.0} us  max {:>6.0} us  p99/p50 {:.2}",
            s.name, s.p50_us, s.p99_us, s.max_us, s.p99_over_p50
        );
    }
    if a.json {
        println!("{}", serde_json::to_string(&b)?);
    }
    Ok(())
}
