//! A short A2C run on sparse synthetic crowds must beat random actions by a wide margin, both
//! measured here on the same held-out episodes (greedy network vs uniform actions). Seeded; the
//! assertion fails whenever training does not learn (without the scalar gain, i.e. the first
//! trainer's network, this run's policy reaches 1 % on default crowds, the random level).

use sang_drivers::synthetic::CrowdConfig;
use sang_planner::policy::PolicyArch;
use sang_tools::eval::nav::{run_episodes, summarise, Driver, NavEvalOptions};
use sang_tools::train::policy::{train_policy, PolicyTrainOptions, RewardChoice, Setting};

#[test]
fn short_training_beats_random_actions() {
    let synthetic = CrowdConfig { people_min: 2, people_max: 3, ..CrowdConfig::default() };
    let opts = PolicyTrainOptions {
        reward: RewardChoice::Sang,
        setting: Setting::Ps,
        synthetic: synthetic.clone(),
        t_max_steps: 150,
        updates: 300,
        seed: 3,
        envs: 16,
        gae_lambda: 0.95,
        normalize_advantages: true,
        arch: PolicyArch::tiny(4),
        ..PolicyTrainOptions::default()
    };
    let trained = train_policy(&opts, false).unwrap();
    let eval = NavEvalOptions {
        synthetic,
        episodes: 100,
        seed: 11,
        t_max_steps: 150,
        ..NavEvalOptions::new(opts.reward.policy(), opts.setting)
    };
    let learned = summarise(&run_episodes(&eval, &mut Driver::Net(Box::new(trained.net))).unwrap());
    let random = summarise(&run_episodes(&eval, &mut Driver::Random(5)).unwrap());
    println!(
        "success: trained {:.2} (collisions {:.2}), random {:.2}; training {:.0} s, {:.0} steps/s",
        learned.success_rate,
        learned.collision_rate,
        random.success_rate,
        trained.seconds,
        trained.steps_per_s
    );
    assert!(
        learned.success_rate >= random.success_rate + 0.25
            && learned.success_rate >= 2.0 * random.success_rate,
        "trained {:.2} vs random {:.2}",
        learned.success_rate,
        random.success_rate
    );
}

/// Trained inside the governed stack (`--governed`: the governor between policy and robot, its
/// shield masking what training samples), a short run beats random actions driven through the
/// same governor on the same held-out episodes, both evaluated governed. Governed learning is
/// slower (the robot ramps up at the governor's 1.5 m/s^2 and the greedy network has to learn
/// to start): 600 updates reached 0.31 greedy held-out success in the release build (the
/// sampled policy 0.92) where 300 reached 0.17.
#[test]
fn short_governed_training_beats_governed_random_actions() {
    let synthetic = CrowdConfig { people_min: 2, people_max: 3, ..CrowdConfig::default() };
    let opts = PolicyTrainOptions {
        reward: RewardChoice::Sang,
        setting: Setting::Ps,
        synthetic: synthetic.clone(),
        t_max_steps: 150,
        updates: 600,
        seed: 3,
        envs: 16,
        gae_lambda: 0.95,
        normalize_advantages: true,
        governed: true,
        arch: PolicyArch::tiny(4),
        ..PolicyTrainOptions::default()
    };
    let trained = train_policy(&opts, false).unwrap();
    let eval = NavEvalOptions {
        synthetic,
        episodes: 100,
        seed: 11,
        t_max_steps: 150,
        governed: true,
        ..NavEvalOptions::new(opts.reward.policy(), opts.setting)
    };
    let learned = summarise(&run_episodes(&eval, &mut Driver::Net(Box::new(trained.net))).unwrap());
    let random = summarise(&run_episodes(&eval, &mut Driver::Random(5)).unwrap());
    println!(
        "governed success: trained {:.2} (collisions {:.2}), random {:.2}; training {:.0} s",
        learned.success_rate, learned.collision_rate, random.success_rate, trained.seconds
    );
    assert!(
        learned.success_rate >= random.success_rate + 0.15
            && learned.success_rate >= 2.0 * random.success_rate,
        "trained {:.2} vs random {:.2}",
        learned.success_rate,
        random.success_rate
    );
}
