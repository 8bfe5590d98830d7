//! The people stage on the simulator's rendered depth image and scan: people in the camera's view
//! come from the shipped networks near where the simulator has them, people outside it from the
//! LiDAR (orientation flagged as guessed), and the stage degrades to the LiDAR alone, then to an
//! error, as its inputs go missing; and `sang eval perception` scores a recorded crowd's people.

mod common;

use sang_drivers::stage::{SimOutput, SimSource};
use sang_perception::people::stage::PeopleInput;
use sang_runtime::message::{status, People, PersonMsg, Stamped};
use sang_runtime::stage::{Cycle, Stage, StageError};

/// A simulated episode's first cycle with the default head camera: the source and its outputs.
fn first_cycle(seed: u64) -> (SimSource, SimOutput, Box<PeopleInput>) {
    let mut sim = common::camera_sim(seed);
    let mut out = SimOutput::default();
    sim.process(Cycle { k: 0, t_ns: 0 }, &Stamped::default(), &mut out).unwrap();
    let input = common::people_input(&sim, &out);
    (sim, out, input)
}

fn nearest(p: &PersonMsg, truth: &People) -> f32 {
    truth.as_slice().iter().map(|t| (t.x - p.x).hypot(t.y - p.y)).fold(f32::INFINITY, f32::min)
}

#[test]
fn camera_people_lie_near_the_truth_and_lidar_covers_the_rest() {
    let mut stage = sang_stack::robot::people_stage().unwrap();
    let (mut camera_people, mut close) = (0usize, 0usize);
    for seed in 0..4 {
        let (_, out, input) = first_cycle(seed);
        let mut people = Stamped::default();
        stage.process(Cycle { k: 0, t_ns: 0 }, &input, &mut people).unwrap();
        assert!(people.header.usable() && !people.header.has(status::GROUND_TRUTH));
        for p in people.payload.as_slice() {
            assert!(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite(), "{p:?}");
            if p.flags & PersonMsg::ORIENTATION_GUESSED == 0 {
                camera_people += 1;
                // Within a body width of somebody the simulator has there.
                if nearest(p, &out.people.payload) < 0.5 {
                    close += 1;
                }
            }
        }
    }
    let c = stage.counters();
    assert!(c.from_camera > 0, "the networks found nobody in 4 scenes: {c:?}");
    assert_eq!(c.network_errors, 0);
    assert!(close * 10 >= camera_people * 7, "{close} of {camera_people} camera people near a true one");
}

#[test]
fn without_depth_the_lidar_serves_and_without_both_the_stage_fails() {
    let mut stage = sang_stack::robot::people_stage().unwrap();
    let (_, _, mut input) = first_cycle(1);
    input.depth.header.flags = status::NO_DATA;
    let mut people = Stamped::default();
    stage.process(Cycle { k: 0, t_ns: 0 }, &input, &mut people).unwrap();
    assert!(people.payload.as_slice().iter().all(|p| p.flags & PersonMsg::ORIENTATION_GUESSED != 0));
    assert_eq!(stage.counters().depth_unavailable, 1);
    // Last cycle's inputs are stale in cycle 1.
    let r = sang_runtime::stage::run(&mut stage, Cycle { k: 1, t_ns: 100_000_000 }, &input, &mut people);
    assert_eq!(r, Err(StageError::Unavailable("depth image and scan")));
    assert!(people.header.has(status::FAULT));
    assert_eq!(people.payload.count, 0);
}

#[test]
fn a_depth_image_from_another_camera_is_not_used() {
    let mut stage = sang_stack::robot::people_stage().unwrap();
    let (_, _, mut input) = first_cycle(2);
    input.depth.payload.fx *= 2.0;
    let mut people = Stamped::default();
    stage.process(Cycle { k: 0, t_ns: 0 }, &input, &mut people).unwrap();
    assert_eq!(stage.counters().from_camera, 0);
    assert_eq!(stage.counters().depth_unavailable, 1);
}

/// `sang eval perception --crowd salsa-ps`: the recording's people, rendered, are what is scored.
/// Measured on 100 frames: detector recall 0.873, F1 from ground truth 0.936; from raw sensors
/// 0.782 with fragments of a person merged on the floor and the 24-epoch orientation network (0.731
/// with the 12-epoch one, 0.294 before the merge).
#[test]
fn perception_is_evaluated_on_a_recorded_crowd() {
    use sang_perception::ahc::AhcConfig;
    use sang_perception::people::onnx::{OrientationEstimator, PersonDetector};
    use sang_perception::people::place::MIN_PERSON_SEPARATION_M;
    use sang_tools::detect::{SHIPPED_DETECTOR, SHIPPED_ORIENTATION};
    use sang_tools::eval::nav::{load_crowd, CrowdPart};
    use sang_tools::eval::perception::{evaluate_perception, EvalScenes};
    if !sang_tools::data::shared_data_available() {
        eprintln!("skipping: ../shared/datasets is absent (set SANG_DATA to evaluate on SALSA-PS)");
        return;
    }
    let crowd = load_crowd("salsa-ps", CrowdPart::All).unwrap().expect("a recording");
    let mut det = PersonDetector::from_bytes(SHIPPED_DETECTOR).unwrap();
    let mut orient = OrientationEstimator::from_bytes(SHIPPED_ORIENTATION).unwrap();
    // 100 frames, the figures above: on 10, F1 from raw sensors swung from 0.603 (orientation network
    // of 12 epochs) to 0.477 (24 epochs) while on 100 it went from 0.731 to 0.782.
    let scenes = EvalScenes { frames: 100, seed: 1_000_000, crowd: Some(&crowd) };
    let e = evaluate_perception(
        &mut det,
        &mut orient,
        &AhcConfig::default(),
        scenes,
        MIN_PERSON_SEPARATION_M,
        false,
    )
    .unwrap();
    assert_eq!(e.frames, 100);
    assert!(e.mean_people_per_frame > 3.0, "{} people in view", e.mean_people_per_frame);
    assert!(e.det_recall_boxes > 0.7, "detector recall {}", e.det_recall_boxes);
    // The floor merge trades recall (0.698 on 100 frames) for precision (0.870 against 0.620).
    assert!(e.det_precision > e.det_precision_boxes, "{} vs {}", e.det_precision, e.det_precision_boxes);
    assert!(e.group_f1_raw > 0.5, "F1 from raw sensors {}", e.group_f1_raw);
    assert!(e.group_f1_gt > 0.7, "F1 from ground truth {}", e.group_f1_gt);
}

/// Fixed latency: the orientation network runs once on its fixed batch, whatever the people in view;
/// those beyond the batch get no estimate rather than a second run.
#[test]
fn the_orientation_network_estimates_at_most_one_batch() {
    use sang_perception::people::onnx::{OrientationEstimator, ORIENT_BATCH};
    use sang_perception::people::PixelBox;
    let (_, _, input) = first_cycle(0);
    let img = &input.depth.payload;
    let (w, h) = (img.width as usize, img.height as usize);
    let mut orient = OrientationEstimator::from_bytes(sang_tools::detect::SHIPPED_ORIENTATION).unwrap();
    // Boxes over the middle of the image, every one with valid depth (the hall's far wall at least).
    let items: Vec<(PixelBox, f32)> = (0..ORIENT_BATCH + 5)
        .map(|k| {
            let x = 20.0 + 20.0 * k as f32;
            (PixelBox::new(x, 100.0, x + 60.0, 400.0, 0.9), 0.0)
        })
        .collect();
    let mut out = vec![None; items.len()];
    let n = orient.estimate_batch(&img.depth_mm[..w * h], w, h, &items, &mut out).unwrap();
    assert_eq!(n, ORIENT_BATCH);
    assert!(out[..n].iter().all(Option::is_some), "{out:?}");
    assert!(out[n..].iter().all(Option::is_none), "{out:?}");
    // The same box gets the same estimate in a batch of one.
    let alone = orient.estimate(&img.depth_mm[..w * h], w, h, &items[3].0, 0.0).unwrap();
    let (a, b) = (alone.unwrap().theta, out[3].unwrap().theta);
    assert!(sang_perception::wrap_angle(a - b).abs() < 1e-4, "{a} vs {b}");
}
