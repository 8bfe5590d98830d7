//! A short A2C run on sparse synthetic crowds must beat random actions by a wide margin, both
//! measured here on the same held-out episodes (greedy network vs uniform actions), ungoverned and
//! inside the governed stack. Measured: 0.77 vs 0.10 ungoverned, 0.33 vs 0.09 governed. Seeded; the
//! assertion fails whenever training does not learn (without the scalar gain, i.e. the first
//! trainer's network, this run's policy reaches 1 % on default crowds, the random level).

use sang_drivers::synthetic::CrowdConfig;
use sang_planner::policy::PolicyArch;
use sang_tools::eval::nav::{run_episodes, summarise, Driver, NavEvalOptions};
use sang_tools::train::policy::{train_policy, PolicyTrainOptions, RewardChoice, Setting};

/// Trains 2-3-person PS crowds for `updates` (governed or not) and evaluates the greedy network
/// and uniform random actions on the same 100 held-out episodes, both the same way.
fn train_and_compare(governed: bool, updates: u64) -> (f64, f64) {
    let synthetic = CrowdConfig { people_min: 2, people_max: 3, ..CrowdConfig::default() };
    let opts = PolicyTrainOptions {
        reward: RewardChoice::Sang,
        setting: Setting::Ps,
        synthetic: synthetic.clone(),
        t_max_steps: 150,
        updates,
        seed: 3,
        envs: 16,
        gae_lambda: 0.95,
        normalize_advantages: true,
        governed,
        arch: PolicyArch::tiny(4),
        ..PolicyTrainOptions::default()
    };
    let trained = train_policy(&opts, false).unwrap();
    let eval = NavEvalOptions {
        synthetic,
        episodes: 100,
        seed: 11,
        t_max_steps: 150,
        governed,
        ..NavEvalOptions::new(opts.reward.policy(), opts.setting)
    };
    let learned = summarise(&run_episodes(&eval, &mut Driver::Net(Box::new(trained.net))).unwrap());
    let random = summarise(&run_episodes(&eval, &mut Driver::Random(5)).unwrap());
    println!(
        "governed {governed}: success trained {:.2} (collisions {:.2}), random {:.2}; training {:.0} s, \
         {:.0} steps/s",
        learned.success_rate,
        learned.collision_rate,
        random.success_rate,
        trained.seconds,
        trained.steps_per_s
    );
    (learned.success_rate, random.success_rate)
}

#[test]
fn short_training_beats_random_actions() {
    let (learned, random) = train_and_compare(false, 300);
    assert!(
        learned >= random + 0.25 && learned >= 2.0 * random,
        "trained {learned:.2} vs random {random:.2}"
    );
}

/// Trained inside the governed stack (`--governed`: the governor between policy and robot, its
/// shield masking what training samples), a short run beats random actions driven through the
/// same governor on the same held-out episodes, both evaluated governed. Governed learning is
/// slower (the robot ramps up at the governor's 1.5 m/s^2 and the greedy network has to learn
/// to start): 600 updates reach 0.33 greedy held-out success against 0.09 for governed random
/// actions (the sampled policy 0.92 in training), where 300 reached 0.17.
#[test]
fn short_governed_training_beats_governed_random_actions() {
    let (learned, random) = train_and_compare(true, 600);
    assert!(
        learned >= random + 0.15 && learned >= 2.0 * random,
        "trained {learned:.2} vs random {random:.2}"
    );
}
