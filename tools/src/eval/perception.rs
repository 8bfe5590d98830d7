//! `sang eval perception`: people from the simulated depth camera against the renderer's ground
//! truth, on scenes from generator seeds the networks never trained on.
//!
//! - Detection: what the people stage outputs is scored: the detector's boxes after fragments of
//!   one person are merged on the floor ([`Placements`]); the detector's own boxes are scored too
//!   (`det_precision_boxes`). A detection is correct when its IoU with a ground-truth box (the person's amodal
//!   box, as in training) reaches 0.4, the thesis's Fig. 4.1 measure; boxes are matched greedily by
//!   score. Detections on people the training set ignores (mostly hidden or tiny) are neither
//!   correct nor false. Recall is also reported for the subset: people at least 90 % visible
//!   within 6 m.
//! - Orientation: mean absolute angular error (degrees) of the estimate on correctly detected
//!   people at least 70 % visible, against their true body orientation.
//! - Latency: detection plus orientation of every detection in a frame, per frame (hdrhistogram),
//!   on the wall clock and in the thread's CPU time.
//! - Groups: the same group detector on people from raw sensors (detected box, robust depth,
//!   metric projection, estimated orientation) and on the ground-truth people in view, scored with
//!   the GCFF rule at T = 2/3. Undetected people are counted both ways (thesis, RICA-Y): removed from
//!   the ground truth (`group_f1_raw`: how well the detected people are grouped), or kept in it
//!   (`group_f1_raw_all`: missed people cost their groups).

use glam::Vec2;
use hdrhistogram::Histogram;
use serde::Serialize;
use std::time::{Duration, Instant};

use anyhow::{ensure, Context};
use sang_drivers::sensors::DepthCameraConfig;
use sang_drivers::sim::CrowdRecording;
use sang_perception::ahc::{AhcConfig, AhcDetector};
use sang_perception::people::onnx::{OrientationEstimate, OrientationEstimator, PersonDetector};
use sang_perception::people::place::Placements;
use sang_perception::people::project::{CameraModel, Pose2};
use sang_perception::people::stage::facing_towards;
use sang_perception::people::{Detections, PixelBox};
use sang_perception::{wrap_angle, Frame, Grouping, Person};

use super::groups::{evaluate, FramePair};
use crate::detect::ids_of;
use crate::train::perception::{ground_truth_boxes, render_frames, render_scenes, RenderedScene};

/// IoU a detection needs to count.
pub const IOU_THRESHOLD: f32 = 0.4;

/// What `sang eval perception` reports (field names as DESIGN.md fixes them, plus extras).
#[derive(Debug, Clone, Serialize)]
pub struct PerceptionEvaluation {
    pub frames: usize,
    pub det_precision: f64,
    pub det_recall: f64,
    /// Precision and recall of the detector's boxes before the floor merge (what image NMS leaves).
    pub det_precision_boxes: f64,
    pub det_recall_boxes: f64,
    /// Detections merged on the floor into a better one, per frame.
    pub mean_merged_per_frame: f64,
    /// Recall on people at least 90 % visible within 6 m.
    pub det_recall_unoccluded_6m: f64,
    pub det_mean_iou: f64,
    pub orient_mae_deg: f64,
    pub orient_samples: usize,
    /// The same error with the crop taken from the person's true box instead of the detected one
    /// (what the orientation network alone gets wrong, detector box errors aside).
    pub orient_mae_truth_box_deg: f64,
    /// Median of the orientation error (crops from the placed boxes).
    pub orient_median_deg: f64,
    /// Share of those errors above 135 degrees: the body read facing the other way.
    pub orient_flip_share: f64,
    /// Mean absolute error of the rest (errors up to 135 degrees).
    pub orient_mae_without_flips_deg: f64,
    pub latency_p50_us: f64,
    pub latency_p99_us: f64,
    pub latency_max_us: f64,
    /// The same work in CPU time (the cycle thread and both networks' worker threads): what the code
    /// costs, without the time the threads waited while other processes ran (on a virtual machine,
    /// time the host took is still in it).
    pub latency_cpu_p50_us: f64,
    pub latency_cpu_p99_us: f64,
    pub latency_cpu_max_us: f64,
    /// The detector alone (one run on the image, decoding, NMS).
    pub detect_p50_us: f64,
    pub detect_p99_us: f64,
    /// Placement and the orientation network (one run on a batch of `ORIENT_BATCH` placed boxes).
    pub orient_p50_us: f64,
    pub orient_p99_us: f64,
    /// People placed per frame (detections after the floor merge), mean and largest.
    pub mean_detections_per_frame: f64,
    pub max_detections_per_frame: usize,
    pub mean_people_per_frame: f64,
    /// Group F1@2/3 from raw sensors, undetected people removed from the ground truth.
    pub group_f1_raw: f64,
    /// Group F1@2/3 from raw sensors, undetected people kept in the ground truth.
    pub group_f1_raw_all: f64,
    /// Group F1@2/3 from the ground-truth people in view.
    pub group_f1_gt: f64,
}

/// The time on `clock` (zero if it cannot be read).
fn clock_time(clock: libc::clockid_t) -> std::time::Duration {
    let mut t = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `t` is a valid, writable timespec; the call only writes it.
    if unsafe { libc::clock_gettime(clock, &mut t) } != 0 {
        return std::time::Duration::ZERO;
    }
    std::time::Duration::new(t.tv_sec.max(0) as u64, t.tv_nsec.clamp(0, 999_999_999) as u32)
}

/// CPU time this thread has used (zero if the clock cannot be read, which Linux does not do).
pub(crate) fn thread_cpu_time() -> std::time::Duration {
    clock_time(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// CPU time another thread of this process has used (its POSIX CPU-time clock); zero if it cannot
/// be read (the thread has ended).
pub(crate) fn pthread_cpu_time(thread: std::os::unix::thread::RawPthread) -> std::time::Duration {
    let mut clock: libc::clockid_t = 0;
    // SAFETY: `thread` is a thread of this process that has not been joined (the caller holds its
    // worker); the call only writes `clock`.
    if unsafe { libc::pthread_getcpuclockid(thread as libc::pthread_t, &mut clock) } != 0 {
        return std::time::Duration::ZERO;
    }
    clock_time(clock)
}

/// CPU time of a network's worker thread so far (zero without one).
fn worker_cpu_time(net: &sang_perception::people::onnx::OnnxNet) -> Duration {
    net.worker().pthread().map_or(Duration::ZERO, pthread_cpu_time)
}

/// A latency histogram, 1 us to 60 s.
fn latency_histogram() -> anyhow::Result<Histogram<u64>> {
    Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).context("histogram")
}

fn record_us(h: &mut Histogram<u64>, d: Duration) {
    h.saturating_record(d.as_micros().max(1) as u64);
}

/// How long one frame of the people stage's work took.
struct PeopleWorkTime {
    /// Detection alone, wall clock.
    detect: Duration,
    /// Detection, placement and the orientation run: wall clock, and CPU time of this thread and
    /// both networks' worker threads.
    total: Duration,
    total_cpu: Duration,
    /// CPU time of this (the cycle) thread: detect (input, decoding, hand-over), place, orient (crops,
    /// decoding, hand-over).
    cycle_detect_cpu: Duration,
    cycle_place_cpu: Duration,
    cycle_orient_cpu: Duration,
    /// CPU time of the detector's and the orientation network's worker threads.
    detector_worker_cpu: Duration,
    orientation_worker_cpu: Duration,
    /// Placed people the orientation network estimated (at most its batch).
    estimated: usize,
}

/// The people stage's per-frame work, timed: detect, place each box on the floor (merging
/// fragments within `separation` m), one batched orientation run into `thetas[..placements.len()]`.
#[allow(clippy::too_many_arguments)]
fn timed_people_work(
    detector: &mut PersonDetector,
    orientation: &mut OrientationEstimator,
    camera: &CameraModel,
    pose: Pose2,
    depth: &[u16],
    separation: f32,
    dets: &mut Detections,
    placements: &mut Placements,
    thetas: &mut [Option<OrientationEstimate>],
) -> anyhow::Result<PeopleWorkTime> {
    let (w, h) = (camera.width, camera.height);
    let (det0, orient0) = (worker_cpu_time(detector.net()), worker_cpu_time(orientation.net()));
    let (start, start_cpu) = (Instant::now(), thread_cpu_time());
    detector.detect(depth, w, h, dets)?;
    let (detect, detect_cpu) = (start.elapsed(), thread_cpu_time());
    placements.place(camera, pose, depth, w, h, dets, separation);
    let place_cpu = thread_cpu_time();
    let estimated =
        orientation.estimate_batch(depth, w, h, placements.items(), &mut thetas[..placements.len()])?;
    let (total, end_cpu) = (start.elapsed(), thread_cpu_time());
    let detector_worker_cpu = worker_cpu_time(detector.net()).saturating_sub(det0);
    let orientation_worker_cpu = worker_cpu_time(orientation.net()).saturating_sub(orient0);
    Ok(PeopleWorkTime {
        detect,
        total,
        total_cpu: end_cpu.saturating_sub(start_cpu) + detector_worker_cpu + orientation_worker_cpu,
        cycle_detect_cpu: detect_cpu.saturating_sub(start_cpu),
        cycle_place_cpu: place_cpu.saturating_sub(detect_cpu),
        cycle_orient_cpu: end_cpu.saturating_sub(place_cpu),
        detector_worker_cpu,
        orientation_worker_cpu,
        estimated,
    })
}

fn angle_error_deg(a: f32, b: f32) -> f64 {
    f64::from(wrap_angle(a - b).abs()).to_degrees()
}

/// Greedy matching by score: for each detection (best first) the unmatched truth of highest IoU
/// at or above the threshold. Returns, per detection, the matched truth index.
fn match_boxes(dets: &[PixelBox], truth: &[PixelBox]) -> Vec<Option<usize>> {
    let mut taken = vec![false; truth.len()];
    dets.iter()
        .map(|d| {
            let best = truth
                .iter()
                .enumerate()
                .filter(|(i, _)| !taken[*i])
                .map(|(i, t)| (i, d.iou(t)))
                .filter(|(_, iou)| *iou >= IOU_THRESHOLD)
                .max_by(|a, b| a.1.total_cmp(&b.1));
            best.map(|(i, _)| {
                taken[i] = true;
                i
            })
        })
        .collect()
}

/// Which scenes `sang eval perception` scores.
#[derive(Debug, Clone, Copy)]
pub struct EvalScenes<'a> {
    pub frames: usize,
    /// Generator seed of the synthetic scenes, or with `crowd`, of the robot placements.
    pub seed: u64,
    /// `frames` of this recording's frames, evenly spaced, instead of synthetic scenes.
    pub crowd: Option<&'a CrowdRecording>,
}

/// Evaluates the networks on `scenes`, merging detections closer than `min_separation_m` on the
/// floor (the people stage uses [`sang_perception::people::place::MIN_PERSON_SEPARATION_M`]) and
/// grouping with `ahc`.
pub fn evaluate_perception(
    detector: &mut PersonDetector,
    orientation: &mut OrientationEstimator,
    ahc: &AhcConfig,
    scenes: EvalScenes<'_>,
    min_separation_m: f32,
    progress: bool,
) -> anyhow::Result<PerceptionEvaluation> {
    let EvalScenes { frames, seed, crowd } = scenes;
    let camera_cfg = DepthCameraConfig::default();
    let camera = camera_cfg.camera;
    let mut groups = AhcDetector::new(*ahc).context("invalid AHC configuration")?;
    let (mut latency, mut detect_lat, mut orient_lat) =
        (latency_histogram()?, latency_histogram()?, latency_histogram()?);
    let mut latency_cpu = latency_histogram()?;
    let mut thetas = [None; sang_perception::MAX_PEOPLE];
    let (mut n_dets, mut max_dets) = (0usize, 0usize);
    let (mut tp, mut fp, mut n_truth, mut iou_sum) = (0usize, 0usize, 0usize, 0.0f64);
    let (mut tp_boxes, mut fp_boxes, mut n_merged) = (0usize, 0usize, 0usize);
    let (mut unocc_truth, mut unocc_found) = (0usize, 0usize);
    let mut orient_errs: Vec<f64> = Vec::new();
    let (mut truth_box_err, mut truth_box_n) = (0.0f64, 0usize);
    let mut people_seen = 0usize;
    let (mut pairs_raw, mut pairs_raw_all, mut pairs_gt) = (Vec::new(), Vec::new(), Vec::new());
    let bar =
        if progress { indicatif::ProgressBar::new(frames as u64) } else { indicatif::ProgressBar::hidden() };
    let mut dets = Detections::default();
    let mut placements = Placements::default();
    let mut kept = Detections::default();
    let mut grouping = Grouping::default();
    let mut rendered = 0usize;
    let visit = |r: &RenderedScene| -> anyhow::Result<()> {
        let cam = &r.camera;
        let depth = cam.depth_mm();
        let (w, h) = (camera.width, camera.height);
        let (pos, ign) = ground_truth_boxes(cam);
        let truth: Vec<PixelBox> = pos.iter().map(|(_, b)| *b).collect();
        let ignored: Vec<PixelBox> = ign.iter().map(|(_, b)| *b).collect();
        people_seen += truth.len();

        let t = timed_people_work(
            detector,
            orientation,
            &camera,
            r.pose,
            depth,
            min_separation_m,
            &mut dets,
            &mut placements,
            &mut thetas,
        )?;
        record_us(&mut latency, t.total);
        record_us(&mut latency_cpu, t.total_cpu);
        record_us(&mut detect_lat, t.detect);
        record_us(&mut orient_lat, t.total - t.detect);
        let (estimated, thetas) = (t.estimated, &thetas[..placements.len()]);
        n_merged += placements.merged;
        // The stage's people: placed boxes (best first) with floor point and orientation.
        kept.clear();
        for &(b, _) in placements.items() {
            kept.push(b);
        }
        // As the stage does: people beyond the orientation batch face the robot, unestimated.
        let robot = Vec2::new(r.pose.x, r.pose.y);
        let estimates: Vec<Option<(Vec2, f32, bool)>> = placements
            .floor()
            .iter()
            .zip(thetas.iter())
            .enumerate()
            .map(|(k, (p, e))| match e {
                Some(e) => Some((*p, e.theta, true)),
                None if k >= estimated => Some((*p, facing_towards(*p, robot), false)),
                None => None,
            })
            .collect();
        n_dets += kept.len();
        max_dets = max_dets.max(kept.len());
        let is_false = |d: &PixelBox, m: &Option<usize>| {
            m.is_none() && !ignored.iter().any(|g| d.iou(g) >= IOU_THRESHOLD)
        };
        for (d, m) in dets.as_slice().iter().zip(match_boxes(dets.as_slice(), &truth)) {
            tp_boxes += usize::from(m.is_some());
            fp_boxes += usize::from(is_false(d, &m));
        }

        // Detection scores.
        let matched = match_boxes(kept.as_slice(), &truth);
        let origin = camera.origin(r.pose).truncate();
        n_truth += truth.len();
        for (k, &(idx, _)) in pos.iter().enumerate() {
            let person = r.people[idx];
            let view = cam.views()[idx];
            let dist = (person.x - origin.x).hypot(person.y - origin.y);
            if view.visible_fraction() >= 0.9 && dist <= 6.0 {
                unocc_truth += 1;
                if matched.contains(&Some(k)) {
                    unocc_found += 1;
                }
            }
        }
        let mut raw_people = Vec::new();
        for (d, (m, est)) in kept.as_slice().iter().zip(matched.iter().zip(&estimates)) {
            match m {
                Some(k) => {
                    tp += 1;
                    iou_sum += f64::from(d.iou(&truth[*k]));
                    let (idx, _) = pos[*k];
                    if let Some((p, theta, estimated)) = est {
                        if *estimated && cam.views()[idx].visible_fraction() >= 0.7 {
                            orient_errs.push(angle_error_deg(*theta, r.people[idx].theta));
                            let bearing = camera.bearing_to(r.pose, *p);
                            if let Some(e) = orientation.estimate(depth, w, h, &truth[*k], bearing)? {
                                truth_box_err += angle_error_deg(e.theta, r.people[idx].theta);
                                truth_box_n += 1;
                            }
                        }
                        raw_people.push(Person::new(r.people[idx].id, p.x, p.y, *theta));
                    }
                }
                None => {
                    fp += usize::from(is_false(d, m));
                    if let Some((p, theta, _)) = est {
                        // A false detection is a person nobody knows: an id no ground truth uses.
                        raw_people.push(Person::new(1_000_000 + raw_people.len() as u32, p.x, p.y, *theta));
                    }
                }
            }
        }

        // Groups: raw people vs ground truth people in view.
        let in_view: Vec<u32> = pos.iter().map(|(i, _)| r.people[*i].id).collect();
        let detected_ids: Vec<u32> = raw_people.iter().map(|p| p.id).collect();
        let restrict = |keep: &dyn Fn(u32) -> bool| -> Vec<Vec<u32>> {
            r.groups
                .iter()
                .map(|g| g.iter().copied().filter(|id| keep(*id)).collect::<Vec<u32>>())
                .filter(|g| !g.is_empty())
                .collect()
        };
        let truth_in_view = restrict(&|id| in_view.contains(&id));
        let truth_detected = restrict(&|id| detected_ids.contains(&id));
        let mut group_ids = |people: &[Person]| -> anyhow::Result<Vec<Vec<u32>>> {
            let frame = Frame::from_people(0.0, people).context("too many people")?;
            groups.detect(&frame, &mut grouping).context("AHC failed")?;
            Ok(ids_of(&frame, &grouping))
        };
        let raw_groups = group_ids(&raw_people)?;
        let gt_people: Vec<Person> = pos.iter().map(|(i, _)| r.people[*i]).collect();
        let gt_groups = group_ids(&gt_people)?;
        pairs_raw.push(FramePair::new(&raw_groups, &truth_detected));
        pairs_raw_all.push(FramePair::new(&raw_groups, &truth_in_view));
        pairs_gt.push(FramePair::new(&gt_groups, &truth_in_view));
        bar.inc(1);
        rendered += 1;
        Ok(())
    };
    match crowd {
        None => render_scenes(frames, seed, camera_cfg, visit)?,
        Some(rec) => {
            ensure!(!rec.frames.is_empty(), "{} has no annotated frames", rec.name);
            let n = rec.frames.len();
            let picks = (0..frames.min(n)).map(|k| &rec.frames[k * n / frames.min(n)]);
            render_frames(picks.map(|f| (&f.people, &f.grouping)), seed, camera_cfg, visit)?
        }
    }
    bar.finish_and_clear();
    ensure!(rendered > 0, "no frame with people in it to evaluate");
    let frames = rendered;
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    let mean = |v: &mut dyn Iterator<Item = f64>| {
        let (sum, n) = v.fold((0.0, 0usize), |(s, n), e| (s + e, n + 1));
        if n == 0 {
            f64::NAN
        } else {
            sum / n as f64
        }
    };
    let orient_mae_deg = mean(&mut orient_errs.iter().copied());
    let orient_mae_without_flips_deg = mean(&mut orient_errs.iter().copied().filter(|&e| e <= 135.0));
    let orient_flip_share = ratio(orient_errs.iter().filter(|&&e| e > 135.0).count(), orient_errs.len());
    orient_errs.sort_by(f64::total_cmp);
    Ok(PerceptionEvaluation {
        frames,
        det_precision: ratio(tp, tp + fp),
        det_recall: ratio(tp, n_truth),
        det_precision_boxes: ratio(tp_boxes, tp_boxes + fp_boxes),
        det_recall_boxes: ratio(tp_boxes, n_truth),
        mean_merged_per_frame: n_merged as f64 / frames.max(1) as f64,
        det_recall_unoccluded_6m: ratio(unocc_found, unocc_truth),
        det_mean_iou: if tp == 0 { 0.0 } else { iou_sum / tp as f64 },
        orient_mae_deg,
        orient_samples: orient_errs.len(),
        orient_median_deg: orient_errs.get(orient_errs.len() / 2).copied().unwrap_or(f64::NAN),
        orient_flip_share,
        orient_mae_without_flips_deg,
        orient_mae_truth_box_deg: if truth_box_n == 0 {
            f64::NAN
        } else {
            truth_box_err / truth_box_n as f64
        },
        latency_p50_us: latency.value_at_quantile(0.5) as f64,
        latency_p99_us: latency.value_at_quantile(0.99) as f64,
        latency_max_us: latency.max() as f64,
        latency_cpu_p50_us: latency_cpu.value_at_quantile(0.5) as f64,
        latency_cpu_p99_us: latency_cpu.value_at_quantile(0.99) as f64,
        latency_cpu_max_us: latency_cpu.max() as f64,
        detect_p50_us: detect_lat.value_at_quantile(0.5) as f64,
        detect_p99_us: detect_lat.value_at_quantile(0.99) as f64,
        orient_p50_us: orient_lat.value_at_quantile(0.5) as f64,
        orient_p99_us: orient_lat.value_at_quantile(0.99) as f64,
        mean_detections_per_frame: n_dets as f64 / frames.max(1) as f64,
        max_detections_per_frame: max_dets,
        mean_people_per_frame: ratio(people_seen, frames),
        group_f1_raw: evaluate(&pairs_raw).f1_t23,
        group_f1_raw_all: evaluate(&pairs_raw_all).f1_t23,
        group_f1_gt: evaluate(&pairs_gt).f1_t23,
    })
}

/// What `sang bench perception` measured: the people stage's per-frame work (detect, place,
/// one orientation run) on scenes rendered beforehand, so that rendering neither runs between
/// the timed sections nor leaves the caches cold for them.
#[derive(Debug, Clone, Serialize)]
pub struct PeopleLatencyBench {
    /// Distinct scenes timed (the most crowded of `scenes_rendered`).
    pub scenes: usize,
    pub scenes_rendered: usize,
    /// People with a visible pixel in the timed scenes: fewest, most.
    pub people_in_view_min: usize,
    pub people_in_view_max: usize,
    /// People placed (and so given to the orientation network) per run: mean, most.
    pub people_placed_mean: f64,
    pub people_placed_max: usize,
    pub runs: usize,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    /// The same in CPU time: the cycle thread's and both networks' worker threads' together.
    pub cpu_p50_us: f64,
    pub cpu_p99_us: f64,
    pub cpu_max_us: f64,
    /// p99 / p50, wall clock and CPU time (the fixed-latency target: at most 1.2).
    pub p99_over_p50: f64,
    pub cpu_p99_over_p50: f64,
    /// Where the CPU time goes, each section apart: the cycle thread (the whole of it, then its
    /// detect, place and orient sections) and each network's worker thread.
    pub sections: Vec<SectionLatency>,
}

/// One section's CPU time per run in `sang bench perception`.
#[derive(Debug, Clone, Serialize)]
pub struct SectionLatency {
    pub name: &'static str,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    pub p99_over_p50: f64,
}

impl SectionLatency {
    /// The summary of histogram `h` (microseconds).
    fn of(name: &'static str, h: &Histogram<u64>) -> Self {
        let (p50, p99) = (h.value_at_quantile(0.5) as f64, h.value_at_quantile(0.99) as f64);
        Self { name, p50_us: p50, p99_us: p99, max_us: h.max() as f64, p99_over_p50: p99 / p50.max(1.0) }
    }
}

/// Renders `render` held-out synthetic scenes (generator seed `seed`), keeps the `keep` with the
/// most people in view, and times the people stage's work on them `runs` times round-robin.
pub fn bench_people_latency(
    detector: &mut PersonDetector,
    orientation: &mut OrientationEstimator,
    render: usize,
    keep: usize,
    runs: usize,
    seed: u64,
    progress: bool,
) -> anyhow::Result<PeopleLatencyBench> {
    ensure!(render >= 1 && keep >= 1 && runs >= 1, "--scenes, --keep and --runs must be at least 1");
    let camera = DepthCameraConfig::default().camera;
    // (people in view, depth image, robot pose) of every rendered scene.
    let mut scenes = Vec::with_capacity(render);
    render_scenes(render, seed, DepthCameraConfig::default(), |r| {
        let in_view = r.camera.views().iter().filter(|v| v.visible_fraction() > 0.0).count();
        scenes.push((in_view, r.camera.depth_mm().to_vec(), r.pose));
        Ok(())
    })?;
    scenes.sort_by_key(|s| std::cmp::Reverse(s.0));
    scenes.truncate(keep);
    let (mut wall, mut cpu) = (latency_histogram()?, latency_histogram()?);
    const SECTIONS: [&str; 6] = [
        "cycle thread",
        "cycle: detect",
        "cycle: place",
        "cycle: orient",
        "detector worker",
        "orientation worker",
    ];
    let mut sections = SECTIONS.iter().map(|_| latency_histogram()).collect::<anyhow::Result<Vec<_>>>()?;
    let mut dets = Detections::default();
    let mut placements = Placements::default();
    let mut thetas = [None; sang_perception::MAX_PEOPLE];
    let (mut placed_sum, mut placed_max) = (0usize, 0usize);
    let bar =
        if progress { indicatif::ProgressBar::new(runs as u64) } else { indicatif::ProgressBar::hidden() };
    let separation = sang_perception::people::place::MIN_PERSON_SEPARATION_M;
    for k in 0..runs {
        let (_, depth, pose) = &scenes[k % scenes.len()];
        let t = timed_people_work(
            detector,
            orientation,
            &camera,
            *pose,
            depth,
            separation,
            &mut dets,
            &mut placements,
            &mut thetas,
        )?;
        record_us(&mut wall, t.total);
        record_us(&mut cpu, t.total_cpu);
        let parts = [
            t.cycle_detect_cpu + t.cycle_place_cpu + t.cycle_orient_cpu,
            t.cycle_detect_cpu,
            t.cycle_place_cpu,
            t.cycle_orient_cpu,
            t.detector_worker_cpu,
            t.orientation_worker_cpu,
        ];
        for (h, d) in sections.iter_mut().zip(parts) {
            record_us(h, d);
        }
        placed_sum += placements.len();
        placed_max = placed_max.max(placements.len());
        bar.inc(1);
    }
    bar.finish_and_clear();
    let (wall, cpu) = (SectionLatency::of("wall clock", &wall), SectionLatency::of("CPU time", &cpu));
    Ok(PeopleLatencyBench {
        scenes: scenes.len(),
        scenes_rendered: render,
        people_in_view_min: scenes.last().map_or(0, |s| s.0),
        people_in_view_max: scenes.first().map_or(0, |s| s.0),
        people_placed_mean: placed_sum as f64 / runs as f64,
        people_placed_max: placed_max,
        runs,
        p50_us: wall.p50_us,
        p99_us: wall.p99_us,
        max_us: wall.max_us,
        cpu_p50_us: cpu.p50_us,
        cpu_p99_us: cpu.p99_us,
        cpu_max_us: cpu.max_us,
        p99_over_p50: wall.p99_over_p50,
        cpu_p99_over_p50: cpu.p99_over_p50,
        sections: SECTIONS.into_iter().zip(&sections).map(|(name, h)| SectionLatency::of(name, h)).collect(),
    })
}
