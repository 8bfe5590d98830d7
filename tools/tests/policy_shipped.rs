//! The shipped SANG policy for synthetic crowds (models/sang-synthetic.safetensors, the file `sang
//! run` loads) loads with its provenance and keeps its measured navigation on held-out synthetic
//! crowds, through the governed stack as `sang run` drives it. Floor = measured minus a margin:
//! `sang eval nav --policy sang --setting cpp --episodes 50` (governed) gave success 0.68 and no
//! collision for the file shipped now, trained inside the governed stack (1000 episodes: 0.742 /
//! 0.001); random actions 0.06. The file shipped before, trained without the governor, reached 0.92
//! behind the clearance shield alone and 0.08-0.12 governed with the governor of that time.

use sang_planner::robot::PolicyKind;
use sang_tools::eval::nav::{
    resolve_driver, run_episodes, shipped_policy, summarise, Driver, NavEvalOptions,
};
use sang_tools::train::policy::Setting;

#[test]
fn shipped_sang_policy_carries_its_provenance() {
    let net = sang_planner::policy::PolicyNet::from_file(shipped_policy(PolicyKind::Sang, true)).unwrap();
    let meta = net.metadata();
    for key in [
        "policy",
        "reward",
        "seed",
        "updates",
        "git_commit",
        "command_line",
        "eval_success_rate",
        "scalar_gain",
    ] {
        assert!(meta.contains_key(key), "metadata lacks {key}: {meta:?}");
    }
    assert_eq!(meta["policy"], "sang");
    assert_eq!(net.arch().channels, 4);
}

#[test]
fn shipped_sang_policy_keeps_its_measured_success_on_synthetic_crowds() {
    let (kind, mut driver, _) = resolve_driver("sang", true, 0).unwrap();
    assert_eq!(kind, PolicyKind::Sang);
    let opts =
        NavEvalOptions { episodes: 50, seed: 0, governed: true, ..NavEvalOptions::new(kind, Setting::Cpp) };
    let s = summarise(&run_episodes(&opts, &mut driver).unwrap());
    let random = summarise(&run_episodes(&opts, &mut Driver::Random(1)).unwrap());
    println!(
        "shipped SANG, governed: success {:.2}, collisions {:.2}; random {:.2}",
        s.success_rate, s.collision_rate, random.success_rate
    );
    assert!(s.success_rate >= 0.58, "success {:.2} below the floor 0.58 (measured 0.68)", s.success_rate);
    assert!(
        s.collision_rate <= 0.06,
        "collisions {:.2} above the ceiling 0.06 (measured 0.00)",
        s.collision_rate
    );
    assert!(s.success_rate > random.success_rate + 0.3);
}

/// Governed evaluation (`sang eval nav --governed`): the robot executes only what the onboard
/// governor lets through (at most 1 m/s, no reverse, the acceleration bound), and with the governor
/// slowing and stopping for what is ahead, people are not run into. Measured for the shipped file,
/// 200 episodes: no collisions with people in either setting; success 12 % CPP, 66 % PS (the
/// governor's 0.7 m corridor rarely fits between CPP's groups; `sang-synthetic-shield-ft`, trained
/// behind the clearance shield, manages 7.5 % and 48.5 %).
#[test]
fn governed_evaluation_keeps_the_commands_within_the_governors_bounds_and_off_people() {
    use sang_stack::robot::safety_config;
    use sang_tools::eval::nav::run_episodes_logged;
    let (kind, mut driver, _) = resolve_driver("sang", true, 0).unwrap();
    let opts =
        NavEvalOptions { episodes: 30, seed: 0, governed: true, ..NavEvalOptions::new(kind, Setting::Ps) };
    let (eps, log) = run_episodes_logged(&opts, &mut driver, Some((0, "governed"))).unwrap();
    let s = summarise(&eps);
    println!("governed: success {:.2}, people collisions {:.2}", s.success_rate, s.human_collision_rate);
    assert!(s.human_collision_rate <= 0.05, "people collisions {:.2} (measured 0)", s.human_collision_rate);
    let cfg = safety_config(kind);
    let steps = log.unwrap().steps;
    assert!(steps.len() > 20);
    for pair in steps.windows(2) {
        let (a, b) = (pair[0].cmd, pair[1].cmd);
        assert!(b[0] >= 0.0 && b[0] <= cfg.v_max + 1e-6 && b[1].abs() <= cfg.w_max + 1e-6, "{b:?}");
        assert!((b[0] - a[0]).abs() <= cfg.a_max * cfg.dt + 1e-5, "v {} -> {}", a[0], b[0]);
        assert!((b[1] - a[1]).abs() <= cfg.alpha_max * cfg.dt + 1e-5, "w {} -> {}", a[1], b[1]);
    }
}

/// The thesis-protocol files (`models/*-salsa-cpp.safetensors`, trained on the first half of
/// SALSA-CPP) carry the dataset's licence note and say how they were trained.
#[test]
fn shipped_salsa_policies_carry_the_licence_note_and_their_recipe() {
    for kind in [PolicyKind::Sang, PolicyKind::Do2019] {
        let path = shipped_policy(kind, false);
        let net = sang_planner::policy::PolicyNet::from_file(&path).unwrap();
        let meta = net.metadata();
        assert_eq!(meta["policy"], kind.name(), "{}", path.display());
        assert!(
            meta.get("licence").is_some_and(|l| l.contains("CC BY-NC-SA 3.0")),
            "{} lacks the SALSA licence: {meta:?}",
            path.display()
        );
        assert!(meta["crowd"].contains("salsa-cpp") && meta["crowd"].contains("first-half"), "{meta:?}");
        for key in
            ["command_line", "git_commit", "crowd_augmentation", "shield_clearance_m", "eval_success_rate"]
        {
            assert!(meta.contains_key(key), "{} lacks {key}: {meta:?}", path.display());
        }
    }
}

/// The SALSA-trained SANG file on the held-out second half of SALSA-CPP, behind its shield, as
/// `docs/nav_results.md` evaluates it. Floors = measured minus a margin (50 episodes, evaluation
/// seed 0: see the constants); runs where the data is (CI), skips elsewhere.
#[test]
fn shipped_salsa_sang_policy_keeps_its_measured_result_on_the_held_out_half() {
    use sang_tools::eval::nav::{load_crowd, CrowdPart};
    if !sang_tools::data::shared_data_available() {
        eprintln!("skipping: ../shared/datasets is absent (set SANG_DATA to check the SALSA-trained policy)");
        return;
    }
    // `sang eval nav --policy sang --setting cpp --crowd salsa-cpp --episodes 50` (release build).
    const MEASURED_SUCCESS: f64 = 0.92;
    const MEASURED_MIN_DIST_M: f64 = 0.715;
    let crowd = load_crowd("salsa-cpp", CrowdPart::SecondHalf).unwrap();
    assert!(crowd.is_some());
    let (kind, mut driver, _) = resolve_driver("sang", false, 0).unwrap();
    let opts = NavEvalOptions { crowd, episodes: 50, seed: 0, ..NavEvalOptions::new(kind, Setting::Cpp) };
    let s = summarise(&run_episodes(&opts, &mut driver).unwrap());
    println!(
        "SALSA-CPP second half: success {:.2}, people collisions {:.2}, min distance {:.3} m",
        s.success_rate, s.human_collision_rate, s.min_dist_humans_m
    );
    let floor = MEASURED_SUCCESS - 0.1;
    assert!(
        s.success_rate >= floor,
        "success {:.2} below {floor:.2} (measured {MEASURED_SUCCESS})",
        s.success_rate
    );
    assert!(s.human_collision_rate <= 0.06, "people collisions {:.2}", s.human_collision_rate);
    let dist_floor = MEASURED_MIN_DIST_M - 0.05;
    assert!(
        s.min_dist_humans_m >= dist_floor,
        "mean minimum distance {:.3} m below {dist_floor:.3} (measured {MEASURED_MIN_DIST_M})",
        s.min_dist_humans_m
    );
}
