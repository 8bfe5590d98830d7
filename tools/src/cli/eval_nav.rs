//! `sang eval nav`: run a navigation policy over evaluation episodes and print the Table 6.2
//! metrics (`--json`: DESIGN.md's field names), optionally t-tested against a second policy on
//! the same episodes; `--report F` regenerates `docs/nav_results.md`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde_json::{json, Value};

use crate::eval::episode_log::{self, EpisodeLog};
use crate::eval::nav::{
    governed_passage_m, load_crowd, metric_columns, report_markdown, resolve_driver, run_episodes, summarise,
    welch, CrowdPart, NavEvalOptions, NavSummary, ShieldChoice, ROOMY_PASSAGE_M,
};
use crate::eval::render;
use crate::train::policy::Setting;
use sang_drivers::sim::CrowdRecording;
use sang_planner::robot::PolicyKind;
use sang_planner::shield::ClearanceShield;

#[derive(Debug, Args)]
pub struct EvalNavArgs {
    /// sang | do2019 (the shipped policy for the crowd) | random | random-do2019 | a policy file.
    #[arg(long, default_value = "sang")]
    pub policy: String,
    #[arg(long, value_enum, default_value = "cpp")]
    pub setting: Setting,
    /// `synthetic` or a dataset name, folder or frames JSON-lines file.
    #[arg(long, default_value = "synthetic")]
    pub crowd: String,
    /// Part of a recorded crowd (default: the second half of SALSA-CPP, held out from training;
    /// all of anything else).
    #[arg(long, value_enum)]
    pub crowd_part: Option<CrowdPart>,
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also run this policy on the same episodes and print Welch t-tests against it.
    #[arg(long)]
    pub compare: Option<String>,
    /// Evaluate every policy, setting and crowd and write the markdown table here (e.g.
    /// docs/nav_results.md); the other flags but --episodes and --seed are ignored.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Score the episodes of these episode files (e.g. `sang teleop` recordings) instead of
    /// running a policy; --policy, --setting, --crowd, --episodes, --seed, --compare do not apply.
    #[arg(long, num_args = 1..)]
    pub episodes_from: Vec<PathBuf>,
    /// Drive the robot directly by the policy behind its clearance shield, without the onboard
    /// safety governor. By default the robot drives through the governor and the policy through
    /// the governor's shield, as `sang run` does (acceleration bound, no reverse, at most 1 m/s,
    /// slowing and stopping for what its protective field holds).
    #[arg(long)]
    pub ungoverned: bool,
    /// Governed, point the observation's goal bearing at the goal instead of along the route the
    /// governor lets the robot drive (`sang_planner::route`; what `sang run` does).
    #[arg(long)]
    pub no_route: bool,
    /// Governed, how much the route of a policy that sees groups (SANG) avoids conversations: a
    /// cell inside a group's o-space costs this many cells more (default: the stack's, 4, as in
    /// `sang run`; 0 for the plain route). Do et al. sees no groups and keeps the plain route.
    #[arg(long)]
    pub route_ospace_steps: Option<f32>,
    /// Governed, the route's comfort margin: beyond the governor's clearance, up to this much
    /// farther from a person, a cell costs extra, so the route takes the roomier of two ways
    /// unless the other is much shorter, metres (default: the stack's; 0 for the shortest way).
    #[arg(long)]
    pub route_comfort_m: Option<f32>,
    /// Governed, the comfort margin's most extra cost of a cell, in straight cell steps.
    #[arg(long)]
    pub route_comfort_steps: Option<f32>,
    /// Governed, where no way keeps the governor's clearance, a robot that lingers this many
    /// steps inside an o-space without coming closer to the goal heads out of it (default: the
    /// stack's; 0: it stays). Only for a policy that sees groups.
    #[arg(long)]
    pub route_linger_steps: Option<u32>,
    /// Mask every action that would bring the robot's centre closer than this to what the scan
    /// sees, metres (`sang_planner::shield`), instead of the policy's own (its file's, else the
    /// default 0.3 m).
    #[arg(long, conflicts_with = "no_shield")]
    pub shield_clearance: Option<f32>,
    /// Evaluate the network's greedy actions without the clearance shield.
    #[arg(long)]
    pub no_shield: bool,
    /// Periods each action is rolled out for by the shield.
    #[arg(long, default_value_t = ClearanceShield::DEFAULT.horizon_steps)]
    pub shield_horizon: u32,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
    /// Also write every episode's record (seed, outcome, free passage, the bound, distances,
    /// breaches) as JSON lines to this file, for analysis beyond the summary.
    #[arg(long)]
    pub records: Option<PathBuf>,
}

fn print_summary(label: &str, on: &str, s: &NavSummary) {
    println!(
        "{label} on {on}, {} episodes: success {:.1} %, collisions {:.1} % (people {:.1} %), timeouts {:.1} %",
        s.episodes,
        100.0 * s.success_rate,
        100.0 * s.collision_rate,
        100.0 * s.human_collision_rate,
        100.0 * s.timeout_rate
    );
    println!(
        "time to goal {:.2} s, path {:.2} m, smoothness {:.2} rad/m, min dist humans {:.2} m, group centroids {:.2} m, \
         o-space breaches {:.2}, intrusions 0.45 m {:.2} ({:.0} %), 1.2 m {:.2} ({:.0} %)",
        s.time_to_goal_s,
        s.path_length_m,
        s.smoothness,
        s.min_dist_humans_m,
        s.min_dist_group_centroids_m,
        s.ospace_breaches,
        s.intimate_intrusions,
        100.0 * s.intimate_intrusion_rate,
        s.personal_intrusions,
        100.0 * s.personal_intrusion_rate
    );
    println!(
        "free passage at the start {:.2} m, under {r} m in {:.0} % of episodes; min dist humans where it is \
         >= {r} m: {:.2} m",
        s.passage_clearance_m,
        100.0 * s.narrow_passage_rate,
        s.min_dist_humans_roomy_m,
        r = ROOMY_PASSAGE_M
    );
    // A rate over no episodes is NaN: say "none" rather than print it.
    let pct = |v: f64| if v.is_finite() { format!("{:.1} %", 100.0 * v) } else { "none".to_owned() };
    println!(
        "passable for the governed robot (free passage >= {:.2} m): {:.1} % of episodes; success there {}, \
         elsewhere {} (only people stepping aside open those)",
        governed_passage_m(PolicyKind::Sang),
        100.0 * s.passable_rate,
        pct(s.success_rate_passable),
        pct(s.success_rate_impassable)
    );
}

/// `--episodes-from`: the recorded episodes, scored as a live evaluation scores its own.
fn score_files(a: &EvalNavArgs) -> anyhow::Result<()> {
    let mut eps = Vec::new();
    let mut stopped = 0usize;
    let mut drivers: Vec<String> = Vec::new();
    for path in &a.episodes_from {
        for log in episode_log::load(path)? {
            match episode_log::score_log(&log).with_context(|| format!("scoring {}", path.display()))? {
                Some(rec) => eps.push(rec),
                None => stopped += 1,
            }
            if !drivers.contains(&log.header.driver) {
                drivers.push(log.header.driver.clone());
            }
        }
    }
    if stopped > 0 {
        eprintln!("{stopped} episode(s) stopped before their end (no outcome) are not scored");
    }
    anyhow::ensure!(!eps.is_empty(), "no finished episode to score");
    let s = summarise(&eps);
    let files: Vec<String> = a.episodes_from.iter().map(|p| p.display().to_string()).collect();
    print_summary(&drivers.join(", "), &files.join(", "), &s);
    if a.json {
        let mut obj = serde_json::to_value(s)?;
        if let Value::Object(m) = &mut obj {
            m.insert("unscored_stopped".into(), json!(stopped));
        }
        println!("{obj}");
    }
    Ok(())
}

pub fn run(a: &EvalNavArgs) -> anyhow::Result<()> {
    if let Some(path) = &a.report {
        let cmd =
            format!("sang eval nav --report {} --episodes {} --seed {}", path.display(), a.episodes, a.seed);
        let md = report_markdown(a.episodes, a.seed, &cmd)?;
        std::fs::write(path, &md).with_context(|| format!("writing {}", path.display()))?;
        print!("{md}");
        return Ok(());
    }
    if !a.episodes_from.is_empty() {
        return score_files(a);
    }
    let shield = match (a.shield_clearance, a.no_shield) {
        (Some(c), _) => {
            let s = ClearanceShield {
                clearance_m: c,
                horizon_steps: a.shield_horizon,
                ..ClearanceShield::DEFAULT
            };
            anyhow::ensure!(
                s.is_valid(),
                "--shield-clearance {c} / --shield-horizon {} out of range",
                a.shield_horizon
            );
            ShieldChoice::On(s)
        }
        (None, true) => ShieldChoice::Off,
        (None, false) => ShieldChoice::Stack,
    };
    let crowd = load_held_out_crowd(&a.crowd, a.crowd_part)?;
    let synthetic = crowd.is_none();
    let run_one = |spec: &str| -> anyhow::Result<(String, Vec<crate::eval::nav::EpisodeRecord>)> {
        let (kind, mut driver, label) = resolve_driver(spec, synthetic, a.seed)?;
        let opts = NavEvalOptions {
            crowd: crowd.clone(),
            episodes: a.episodes,
            seed: a.seed,
            governed: !a.ungoverned,
            route: !a.no_route,
            route_ospace_steps: a.route_ospace_steps,
            route_comfort_m: a.route_comfort_m,
            route_comfort_steps: a.route_comfort_steps,
            route_linger_steps: a.route_linger_steps,
            shield,
            ..NavEvalOptions::new(kind, a.setting)
        };
        Ok((label, run_episodes(&opts, &mut driver)?))
    };
    let (label, eps) = run_one(&a.policy)?;
    if let Some(path) = &a.records {
        write_records(path, &eps)?;
    }
    let s = summarise(&eps);
    let on = format!(
        "{} ({} setting{})",
        crowd.as_ref().map_or("synthetic crowds", |c| c.name.as_str()),
        a.setting.name(),
        if a.ungoverned { ", ungoverned" } else { ", governed" }
    );
    print_summary(&label, &on, &s);
    let mut obj = serde_json::to_value(s)?;
    if let Some(other) = &a.compare {
        let (olabel, oeps) = run_one(other)?;
        let mut tests = serde_json::Map::new();
        println!("Welch t-tests, {label} vs {olabel}:");
        for ((name, va), (_, vb)) in metric_columns(&eps).iter().zip(metric_columns(&oeps).iter()) {
            let w = welch(va, vb);
            println!(
                "  {name:<28} {:>9.3} vs {:>9.3}  t {:>7.2}  df {:>6.1}  p {:.4}",
                w.mean_a, w.mean_b, w.t, w.df, w.p
            );
            tests.insert((*name).into(), serde_json::to_value(w)?);
        }
        if let Value::Object(m) = &mut obj {
            m.insert(
                "compare".into(),
                json!({"policy": olabel, "summary": summarise(&oeps), "welch": tests}),
            );
        }
    }
    if a.json {
        println!("{obj}");
    }
    Ok(())
}

/// One JSON line per episode record.
fn write_records(path: &std::path::Path, eps: &[crate::eval::nav::EpisodeRecord]) -> anyhow::Result<()> {
    use std::io::Write;
    let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut out = std::io::BufWriter::new(file);
    for e in eps {
        serde_json::to_writer(&mut out, e)?;
        out.write_all(b"\n")?;
    }
    out.flush().with_context(|| format!("writing {}", path.display()))
}

/// `sang render episode`: a top-down PNG and/or a GIF animation of one episode, either an
/// evaluation episode driven by `--policy` or one read from an episode file (`--from`).
#[derive(Debug, Args)]
pub struct RenderEpisodeArgs {
    /// As `sang eval nav --policy`.
    #[arg(long, default_value = "sang")]
    pub policy: String,
    /// Draw an episode file's episode instead of running `--policy` (e.g. one `sang teleop`
    /// recorded); `--policy`, `--setting`, `--crowd`, `--episode`, `--seed` then do not apply.
    #[arg(long)]
    pub from: Option<PathBuf>,
    /// Which episode of the `--from` file (0 = the first).
    #[arg(long, default_value_t = 0)]
    pub index: usize,
    #[arg(long, value_enum, default_value = "cpp")]
    pub setting: Setting,
    #[arg(long, default_value = "synthetic")]
    pub crowd: String,
    #[arg(long, value_enum)]
    pub crowd_part: Option<CrowdPart>,
    /// Which evaluation episode (the k-th that `sang eval nav --seed S` runs).
    #[arg(long, default_value_t = 0)]
    pub episode: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The top-down PNG of the whole episode.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// A looping GIF of the episode, one frame every `--every` steps.
    #[arg(long)]
    pub animation: Option<PathBuf>,
    /// A second episode for the animation's right-hand panel (Navigation Turing Test): a policy
    /// as `--policy` (run on the same evaluation episode), or an episode file (`.jsonl`).
    #[arg(long)]
    pub side_by_side: Option<String>,
    #[arg(long, default_value_t = 2)]
    pub every: usize,
    /// Width of one panel (PNG or animation), pixels.
    #[arg(long, default_value_t = 480)]
    pub width: u32,
    /// Write the episode (and the side-by-side one) as an episode file.
    #[arg(long)]
    pub save: Option<PathBuf>,
    /// Drive the policy behind its clearance shield only, without the safety governor (as
    /// `sang eval nav --ungoverned`); by default the episode runs through the governed stack.
    #[arg(long)]
    pub ungoverned: bool,
}

/// The crowd `spec` names, by default its held-out part: the second half of SALSA-CPP (the policies
/// train on the first), all of anything else.
pub fn load_held_out_crowd(spec: &str, part: Option<CrowdPart>) -> anyhow::Result<Option<CrowdRecording>> {
    let part = part.unwrap_or(if spec == "salsa-cpp" { CrowdPart::SecondHalf } else { CrowdPart::All });
    load_crowd(spec, part)
}

/// The episode a render argument names: an episode file (`from`, episode `index`) or evaluation
/// episode `a.episode` driven by `policy`.
fn render_source(
    a: &RenderEpisodeArgs,
    policy: &str,
    from: Option<&std::path::Path>,
    index: usize,
    episode: (u64, usize, Setting),
) -> anyhow::Result<EpisodeLog> {
    if let Some(path) = from {
        let mut logs = episode_log::load(path)?;
        anyhow::ensure!(
            index < logs.len(),
            "{} holds {} episodes; --index {index} is past them",
            path.display(),
            logs.len()
        );
        return Ok(logs.swap_remove(index));
    }
    let (seed, k, setting) = episode;
    let crowd = load_held_out_crowd(&a.crowd, a.crowd_part)?;
    let (kind, mut driver, label) = resolve_driver(policy, crowd.is_none(), seed)?;
    let opts = NavEvalOptions {
        crowd,
        episodes: k + 1,
        seed,
        governed: !a.ungoverned,
        ..NavEvalOptions::new(kind, setting)
    };
    crate::eval::nav::trace_episode(&opts, &mut driver, k, &label)
}

pub fn run_render(a: &RenderEpisodeArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.out.is_some() || a.animation.is_some() || a.save.is_some(),
        "nothing to write: give --out F.png, --animation F.gif or --save F.jsonl"
    );
    let log = render_source(a, &a.policy, a.from.as_deref(), a.index, (a.seed, a.episode, a.setting))?;
    let second = match &a.side_by_side {
        Some(spec) if spec.ends_with(".jsonl") => {
            Some(render_source(a, spec, Some(std::path::Path::new(spec)), 0, (a.seed, a.episode, a.setting))?)
        }
        Some(spec) => {
            // A policy beside an episode file drives the file's evaluation episode.
            let episode = match (&a.from, log.header.eval) {
                (None, _) => (a.seed, a.episode, a.setting),
                (Some(_), Some((seed, k))) => {
                    let setting = if log.header.setting == "ps" { Setting::Ps } else { Setting::Cpp };
                    (seed, k, setting)
                }
                (Some(p), None) => anyhow::bail!(
                    "{}'s episode is not an evaluation episode (custom start or goal); \
                     give --side-by-side an episode file instead of a policy",
                    p.display()
                ),
            };
            let other = render_source(a, spec, None, 0, episode)?;
            anyhow::ensure!(
                other.header.seed == log.header.seed && other.header.goal == log.header.goal,
                "--side-by-side {spec} drove a different episode (seed {}) than the left one (seed {}): \
                 give the same --crowd as the file was recorded on",
                other.header.seed,
                log.header.seed
            );
            Some(other)
        }
        None => None,
    };
    let describe = |l: &EpisodeLog| {
        format!(
            "{} (seed {}, {} after {} steps)",
            l.header.driver,
            l.header.seed,
            l.outcome().unwrap_or("stopped"),
            l.steps.len().saturating_sub(1)
        )
    };
    if let Some(path) = &a.out {
        render::render_png(&log, a.width, path)?;
        println!("wrote {}: {}", path.display(), describe(&log));
    }
    if let Some(path) = &a.animation {
        let logs: Vec<&EpisodeLog> = std::iter::once(&log).chain(second.as_ref()).collect();
        let opts = render::AnimationOptions { width: a.width, every: a.every };
        let frames = render::render_gif(&logs, opts, path)?;
        match &second {
            Some(s) => println!(
                "wrote {} ({frames} frames): left {}, right {}",
                path.display(),
                describe(&log),
                describe(s)
            ),
            None => println!("wrote {} ({frames} frames): {}", path.display(), describe(&log)),
        }
    }
    if let Some(path) = &a.save {
        let logs: Vec<EpisodeLog> = std::iter::once(log).chain(second).collect();
        episode_log::save(path, &logs)?;
        println!("wrote {}: {} episode(s)", path.display(), logs.len());
    }
    Ok(())
}
