//! `sang teleop`: drive the simulated robot from the terminal (or a key file) through the
//! evaluation episodes `sang eval nav` runs, and record them as an episode file.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::cli::eval_nav::load_held_out_crowd;
use crate::eval::episode_log::{self, EpisodeHeader};
use crate::eval::nav::{eval_env, eval_episode_seed, summarise, NavEvalOptions};
use crate::teleop::{self, KeySource, ScriptedKeys, TerminalKeys};
use crate::train::policy::Setting;
use sang_planner::robot::{PolicyKind, RobotState};

#[derive(Debug, Args)]
pub struct TeleopArgs {
    /// The robot driven: `sang` (reverses, 60 deg/s) or `do2019` (Do et al.'s limits).
    #[arg(long, default_value = "sang")]
    pub robot: String,
    #[arg(long, value_enum, default_value = "cpp")]
    pub setting: Setting,
    /// As `sang eval nav --crowd`.
    #[arg(long, default_value = "synthetic")]
    pub crowd: String,
    #[arg(long, value_enum)]
    pub crowd_part: Option<crate::eval::nav::CrowdPart>,
    /// First evaluation episode to drive (the k-th that `sang eval nav --seed S` runs).
    #[arg(long, default_value_t = 0)]
    pub episode: usize,
    /// How many episodes to drive in a row.
    #[arg(long, default_value_t = 1)]
    pub episodes: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Start pose `x,y,theta` (metres, radians) instead of the episode's.
    #[arg(long, value_parser = parse_floats::<3>)]
    pub start: Option<[f32; 3]>,
    /// Goal `x,y` instead of the episode's.
    #[arg(long, value_parser = parse_floats::<2>)]
    pub goal: Option<[f32; 2]>,
    /// Read keys from this file, one 100 ms tick per line (see `teleop` module docs), instead of
    /// the terminal.
    #[arg(long)]
    pub keys: Option<PathBuf>,
    /// With --keys: pace the ticks at 10 Hz wall clock as the terminal does (default: as fast as
    /// the simulator runs).
    #[arg(long)]
    pub realtime: bool,
    /// The episode file to write (`sang eval nav --episodes-from`, `sang render episode --from`).
    #[arg(long)]
    pub out: PathBuf,
    /// Print the scored summary as one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

fn parse_floats<const N: usize>(s: &str) -> Result<[f32; N], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|x| x.trim().parse::<f32>().map_err(|e| format!("{x:?}: {e}")))
        .collect::<Result<_, _>>()?;
    let a: [f32; N] = v.try_into().map_err(|_| format!("expected {N} comma-separated numbers"))?;
    if a.iter().all(|x| x.is_finite()) {
        Ok(a)
    } else {
        Err("numbers must be finite".into())
    }
}

/// A line on stderr that also starts at the left margin while the terminal is in raw mode.
fn say(line: &str) {
    use std::io::IsTerminal;
    if std::io::stderr().is_terminal() {
        eprint!("\r\x1b[2K{line}\r\n");
    } else {
        eprintln!("{line}");
    }
}

pub fn run(a: &TeleopArgs) -> anyhow::Result<()> {
    let kind = match a.robot.as_str() {
        "sang" => PolicyKind::Sang,
        "do2019" => PolicyKind::Do2019,
        other => anyhow::bail!("--robot {other:?}: sang or do2019"),
    };
    anyhow::ensure!(a.episodes >= 1, "--episodes must be at least 1");
    let crowd = load_held_out_crowd(&a.crowd, a.crowd_part)?;
    let crowd_name = crowd.as_ref().map_or("synthetic".to_string(), |c| c.name.clone());
    let opts = NavEvalOptions { crowd, seed: a.seed, ..NavEvalOptions::new(kind, a.setting) };
    let mut env = eval_env(&opts)?;
    let mut obs = vec![0.0f32; sang_planner::observation::OBS_LEN];
    let (mut keys, driver): (Box<dyn KeySource>, String) = match &a.keys {
        Some(path) => (
            Box::new(ScriptedKeys::from_file(path, a.realtime)?),
            format!("teleop (keys {})", path.display()),
        ),
        None => (Box::new(TerminalKeys::open()?), "teleop (terminal)".into()),
    };
    let mut logs = Vec::new();
    let mut records = Vec::new();
    for k in a.episode..a.episode + a.episodes {
        let seed = eval_episode_seed(&opts, k);
        env.reset(seed, &mut obs)?;
        let custom = a.start.is_some() || a.goal.is_some();
        if custom {
            let r = *env.robot();
            let [x, y, th] = a.start.unwrap_or([r.x, r.y, r.theta]);
            let goal = a.goal.unwrap_or(env.goal());
            let t0 = env.info().t;
            env.reset_at(seed, RobotState::new(x, y, th), goal, t0, &mut obs)?;
        }
        let eval = (!custom).then_some((a.seed, k));
        let header = EpisodeHeader::of_env(&env, &driver, a.setting, &crowd_name, eval);
        let (rec, log, quit) = teleop::drive(&mut env, &mut obs, keys.as_mut(), header)?;
        logs.push(log);
        // Saved after every episode, so a crash later keeps what was driven.
        episode_log::save(&a.out, &logs)?;
        match rec {
            Some(r) => {
                say(&format!(
                    "episode {k}: {} after {} steps ({:.1} s), path {:.2} m, min distance {:.2} m, o-space breaches {}",
                    r.outcome,
                    r.steps,
                    f64::from(r.steps) * 0.1,
                    r.path_length_m,
                    r.min_dist_humans_m,
                    r.ospace_breaches
                ));
                records.push(r);
            }
            None => say(&format!("episode {k}: stopped before its end (kept in the file, not scored)")),
        }
        if quit {
            break;
        }
    }
    drop(keys);
    println!("wrote {}: {} episode(s), {} finished", a.out.display(), logs.len(), records.len());
    if a.json {
        let s = summarise(&records);
        println!("{}", serde_json::to_string(&s).context("summary")?);
    }
    Ok(())
}
