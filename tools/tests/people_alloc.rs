//! The people stage allocates nothing on the cycle thread: thousands of cycles on simulated crowds
//! with the shipped networks (which run on their worker threads), through every path: camera and
//! LiDAR, LiDAR alone when the depth image is stale, and the error when both inputs are. The output
//! of a frame is the same bits every time it comes round.

mod common;

use sang_drivers::stage::SimOutput;
use sang_perception::people::onnx::{DETECTOR_RUN_ALLOCATIONS_MAX, ORIENTATION_RUN_ALLOCATIONS_MAX};
use sang_perception::people::stage::PeopleInput;
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};
use sang_runtime::message::{People, PlantMotion, Stamped};
use sang_runtime::stage::{Cycle, Stage, StageError};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

const CYCLE_NS: u64 = 100_000_000;

/// The people stage's inputs of `n` cycles of a simulated episode, one every `stride` cycles.
fn frames(seed: u64, n: usize, stride: u64) -> Vec<(u64, Box<PeopleInput>)> {
    let mut sim = common::camera_sim(seed);
    let mut out = SimOutput::default();
    let mut frames = Vec::with_capacity(n);
    for k in 0..n as u64 * stride {
        // The robot stands still; the crowd moves.
        let still = Stamped::new(Cycle { k: k.saturating_sub(1), t_ns: 0 }.header(), PlantMotion::default());
        sim.process(Cycle { k, t_ns: k * CYCLE_NS }, &still, &mut out).unwrap();
        if k % stride == 0 {
            frames.push((k, common::people_input(&sim, &out)));
        }
    }
    frames
}

#[test]
fn the_people_stage_allocates_nothing_per_cycle() {
    const CYCLES: usize = 2000;
    let mut stage = sang_stack::robot::people_stage().unwrap();
    let mut all = frames(3, 6, 5);
    all.extend(frames(4, 6, 5));
    // A frame whose depth image is stale (the LiDAR alone serves), and one whose scan is stale too.
    let (k, lidar_only) = (all[1].0, {
        let mut f = PeopleInput::boxed();
        *f = *all[1].1;
        f.depth.header.cycle = f.depth.header.cycle.wrapping_sub(1);
        f
    });
    let unavailable = {
        let mut f = PeopleInput::boxed();
        *f = *lidar_only;
        f.scan.header.cycle = f.scan.header.cycle.wrapping_sub(1);
        f
    };
    let mut first: Vec<Option<Stamped<People>>> = vec![None; all.len()];
    let mut out = Stamped::<People>::default();
    let (mut camera_cycles, mut failed) = (0usize, 0usize);
    let (stats0, stats1) = (stage.detector().net().stats(), stage.orientation().net().stats());
    let ((), allocs) = count_allocations(|| {
        for c in 0..CYCLES {
            let r = match c % 50 {
                17 => stage.process(Cycle { k, t_ns: k * CYCLE_NS }, &lidar_only, &mut out),
                33 => stage.process(Cycle { k, t_ns: k * CYCLE_NS }, &unavailable, &mut out),
                _ => {
                    let i = c % all.len();
                    let (k, input) = &all[i];
                    let r = stage.process(Cycle { k: *k, t_ns: k * CYCLE_NS }, input, &mut out);
                    camera_cycles += 1;
                    match &first[i] {
                        // Same input, same bits (`Stamped` compares the floats by value; NaN never
                        // occurs in an output).
                        Some(f) => assert!(*f == out, "frame {i} gave another output in cycle {c}"),
                        None => first[i] = Some(out),
                    }
                    r
                }
            };
            if let Err(e) = r {
                assert_eq!(e, StageError::Unavailable("depth image and scan"), "cycle {c}");
                failed += 1;
            }
        }
    });
    assert_eq!(allocs, 0, "{allocs} allocations on the cycle thread over {CYCLES} cycles");
    let c = stage.counters();
    assert_eq!(c.cycles, CYCLES as u64);
    assert_eq!(failed, CYCLES / 50);
    assert_eq!(c.network_errors, 0);
    assert_eq!(c.depth_unavailable, (CYCLES / 50) as u64);
    assert!(c.from_camera > 0 && c.from_lidar > 0, "{c:?}");
    // The detector ran once per camera cycle, the orientation network once per camera cycle with
    // somebody placed, on their workers, within the documented bound.
    let (det, orient) = (stage.detector().net().stats(), stage.orientation().net().stats());
    assert_eq!(det.runs - stats0.runs, camera_cycles as u64);
    let orient_runs = orient.runs - stats1.runs;
    assert!(orient_runs > 0 && orient_runs <= camera_cycles as u64, "{orient_runs} orientation runs");
    assert!(det.allocations > stats0.allocations, "the worker's allocations are not counted");
    assert!(det.allocations_max <= DETECTOR_RUN_ALLOCATIONS_MAX, "{det:?}");
    assert!(orient.allocations_max <= ORIENTATION_RUN_ALLOCATIONS_MAX, "{orient:?}");
}
