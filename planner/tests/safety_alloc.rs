//! The safety governor allocates nothing per cycle.

use sang_planner::safety::{SafetyConfig, SafetyGovernor, ScanInput, VelocityCommand};
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};
use sang_runtime::message::MAX_BEAMS;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[test]
fn governor_allocates_nothing_per_cycle() {
    let mut g = SafetyGovernor::new(SafetyConfig::default()).unwrap();
    let mut ranges = [10.0f32; MAX_BEAMS];
    ranges[540] = 0.5;
    let blocked = ScanInput::from_ranges(&ranges, -2.356, 0.004363, 0.05).unwrap();
    ranges[540] = 0.9;
    let near = ScanInput::from_ranges(&ranges, -2.356, 0.004363, 0.05).unwrap();
    let clear = ScanInput::from_ranges(&[10.0; MAX_BEAMS], -2.356, 0.004363, 0.05).unwrap();
    let (_, allocs) = count_allocations(|| {
        for k in 0..5000u32 {
            let v = if k % 97 == 0 { f32::NAN } else { (k as f32 * 0.01).sin() };
            let scan = match k % 300 {
                0..20 => &blocked,
                20..40 => &near,
                _ => &clear,
            };
            let out = g.process(Some(VelocityCommand { v, w: 0.5 }), Some(scan));
            assert!(out.v.is_finite());
        }
    });
    assert_eq!(allocs, 0);
    let counters = g.counters();
    assert!(counters.obstacle_stops > 0 && counters.obstacle_slowdowns > 0 && counters.non_finite > 0);
}
