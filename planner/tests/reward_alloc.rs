//! The rewards allocate nothing (they run inside the training and evaluation step).

use sang_perception::{Grouping, Person};
use sang_planner::reward::{reward, RewardInput, RewardParams};
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[test]
fn rewards_allocate_nothing() {
    let people: Vec<Person> =
        (0..18).map(|i| Person::new(i, (i % 6) as f32 * 0.8, (i / 6) as f32 * 0.9, 0.0)).collect();
    let labels: Vec<usize> = (0..18).map(|i| i / 3).collect();
    let grouping = Grouping::from_labels(&labels).unwrap();
    let params = [RewardParams::sang(), RewardParams::do2019(), RewardParams::continuous()];
    let (sum, allocs) = count_allocations(|| {
        let mut sum = 0.0f32;
        for k in 0..3000 {
            let x = (k % 100) as f32 * 0.05;
            let input = RewardInput {
                robot: [x, 1.0],
                people: &people,
                grouping: &grouping,
                goal_distance: 4.0 - x * 0.1,
                prev_goal_distance: 4.0,
                collided_obstacle: false,
                collided_human: false,
                reached_goal: false,
            };
            sum += reward(&params[k % 3], &input).total();
        }
        sum
    });
    assert!(sum.is_finite());
    assert_eq!(allocs, 0);
}
