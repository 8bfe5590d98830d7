//! The README's main job does its job: with the shipped policy, ground-truth people and the safety
//! governor in the loop, the built-in scenario's episodes end at the goal. (Before the governor
//! slowed to the free distance and the policy was shielded, seeds 1-4 stood still facing a person
//! until the time limit.) Seeds 0-7 all reached the goal when this was written; 39 of seeds 0-49.

mod common;

use sang_stack::run;

#[test]
fn the_shipped_policy_reaches_the_goal_through_the_onboard_loop() {
    let policy =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/sang-synthetic.safetensors");
    for seed in 0..5 {
        let args = common::run_args(&policy, seed, 60.0, None);
        let rep = run::execute(&args, |_, _, _| {}).unwrap();
        assert_eq!(
            rep.done,
            Some("goal"),
            "seed {seed}: ended {:?} {:.2} m from the goal after {} cycles",
            rep.done,
            rep.goal_distance_m,
            rep.latency.cycles
        );
        assert!(rep.min_human_distance_m > 0.5, "seed {seed}: came within {} m", rep.min_human_distance_m);
    }
}
