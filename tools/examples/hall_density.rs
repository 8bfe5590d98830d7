//! How dense the evaluation's halls are: for each episode of `sang eval nav` (same seeds), the
//! people at the start and the crowd's part of the hall (its x extent, the hall's full y depth) per
//! person, m², with the Fruin level it falls in; a summary line at the end.
//!
//! `cargo run --release -p sang-tools --example hall_density -- cpp synthetic 1000 [SEED]`, or a
//! recorded crowd (`salsa-cpp`: its held-out second half; `salsa-ps`: all of it).

use anyhow::Context;
use sang_drivers::synthetic::FruinLevel;
use sang_planner::observation::OBS_LEN;
use sang_planner::robot::PolicyKind;
use sang_tools::eval::nav::{eval_env, eval_episode_seed, load_crowd, CrowdPart, NavEvalOptions};
use sang_tools::train::policy::Setting;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: hall_density ps|cpp synthetic|DATASET EPISODES [SEED]";
    let (setting, crowd, episodes) = match args.as_slice() {
        [s, c, n, ..] => (s.as_str(), c.as_str(), n.parse::<usize>().context(usage)?),
        _ => anyhow::bail!(usage),
    };
    let setting = match setting {
        "ps" => Setting::Ps,
        "cpp" => Setting::Cpp,
        other => anyhow::bail!("setting {other:?}: {usage}"),
    };
    let mut opts = NavEvalOptions::new(PolicyKind::Sang, setting);
    opts.seed = args.get(3).map(|s| s.parse()).transpose().context(usage)?.unwrap_or(0);
    opts.episodes = episodes;
    if crowd != "synthetic" {
        let part = if crowd.contains("cpp") { CrowdPart::SecondHalf } else { CrowdPart::All };
        opts.crowd = load_crowd(crowd, part)?;
    }
    let mut env = eval_env(&opts)?;
    let mut obs = vec![0f32; OBS_LEN];
    let mut areas = Vec::with_capacity(episodes);
    println!("episode people area_per_person_m2 level hall_depth_m crowd_extent_m");
    for k in 0..episodes {
        env.reset(eval_episode_seed(&opts, k), &mut obs)?;
        let w = env.world();
        let people = env.people().people().len();
        let extent = w.crowd[2] - w.crowd[0];
        let area = extent * w.depth() / people.max(1) as f32;
        let level = match FruinLevel::of_area_per_person(area) {
            Some(l) => l.name(),
            None if area >= FruinLevel::B.area_per_person_m2().1 => "A",
            None => "E-F",
        };
        println!("{k} {people} {area:.3} {level} {:.3} {extent:.3}", w.depth());
        areas.push(area);
    }
    areas.sort_by(f32::total_cmp);
    let q = |f: f64| areas[((areas.len() - 1) as f64 * f).round() as usize];
    println!("# area per person, m²: p10 {:.2}, median {:.2}, p90 {:.2}", q(0.1), q(0.5), q(0.9));
    Ok(())
}
