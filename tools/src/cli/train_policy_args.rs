//! `sang train policy`: flags to [`PolicyTrainOptions`], then `train::policy::train_policy`.
//!
//! Files: the weights go to `--out`; the checkpoint to `<out>.ckpt` (+ `.csv`, the curve so far),
//! rewritten every `--checkpoint-every` updates, which `--resume` continues from; the learning curve
//! to `<out>.curve.png` (+ `.csv`).

use std::path::{Path, PathBuf};

use clap::Args;
use sang_drivers::synthetic::CrowdConfig;
use sang_planner::shield::ClearanceShield;
use serde_json::json;

use crate::eval::nav::{load_crowd, run_episodes, summarise, CrowdPart, Driver, NavEvalOptions};
use crate::train::policy::{
    train_policy, ArchChoice, PolicyTrainOptions, RewardChoice, RewardOverrides, Setting,
};

#[derive(Debug, Clone, Args)]
pub struct TrainPolicyArgs {
    /// Reward (and robot): sang (Eq. 6.2, arrival 100), do2019 (circle, arrival 10; the Do et al.
    /// robot), continuous (density-aware social term, SANG robot).
    #[arg(long, value_enum, default_value = "sang")]
    pub reward: RewardChoice,
    /// World: ps (room to go around the crowd) or cpp (narrow: pass between groups).
    #[arg(long, value_enum, default_value = "cpp")]
    pub setting: Setting,
    /// `synthetic` (generated standing crowds, no data needed) or a dataset name, folder or frames
    /// JSON-lines file to replay (e.g. salsa-cpp).
    #[arg(long, default_value = "synthetic")]
    pub crowd: String,
    /// Part of a recorded crowd to train on (the thesis: the first half of SALSA-CPP).
    #[arg(long, value_enum, default_value = "first-half")]
    pub crowd_part: CrowdPart,
    /// Synthetic crowds: fewest and most people per scene.
    #[arg(long, default_value_t = 6)]
    pub people_min: usize,
    #[arg(long, default_value_t = 24)]
    pub people_max: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Gradient updates (each `--envs` x 20 environment steps).
    #[arg(long, default_value_t = 2000)]
    pub updates: u64,
    /// Output weights (safetensors).
    #[arg(long)]
    pub out: PathBuf,
    /// Continue from `<out>.ckpt` when it exists.
    #[arg(long)]
    pub resume: bool,
    /// Environments stepped together.
    #[arg(long, default_value_t = 16)]
    pub envs: usize,
    /// Network size: thesis (FC 512), small (FC 128), tiny (conv 8 filters, FC 32).
    #[arg(long, value_enum, default_value = "small")]
    pub arch: ArchChoice,
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    #[arg(long, default_value_t = 0.01)]
    pub entropy: f64,
    /// Discount (Table 6.1: 0.99).
    #[arg(long, default_value_t = 0.99)]
    pub gamma: f64,
    /// GAE-lambda; 1 is plain n-step A2C.
    #[arg(long, default_value_t = 0.95)]
    pub gae_lambda: f64,
    /// Do not standardise each rollout's advantages.
    #[arg(long)]
    pub raw_advantages: bool,
    /// Gain on the five scalar inputs (goal distance and bearing, robot position).
    #[arg(long, default_value_t = 10.0)]
    pub scalar_gain: f32,
    /// Rewards are multiplied by this inside the loss.
    #[arg(long, default_value_t = 0.1)]
    pub reward_scale: f64,
    /// Episode limit, steps (Table 6.1: 500).
    #[arg(long, default_value_t = 500)]
    pub t_max: u32,
    /// Reward per step in a group's o-space (Eq. 6.1's r_s; Table 6.1: -0.2), replacing the
    /// reward's own.
    #[arg(long, allow_hyphen_values = true)]
    pub social: Option<f32>,
    /// Reward for touching a person (Table 6.1: -10), replacing the reward's own.
    #[arg(long, allow_hyphen_values = true)]
    pub collision_human: Option<f32>,
    /// Reward per step with someone within --personal-space-m (Table 6.1: -0.2), replacing the
    /// reward's own.
    #[arg(long, allow_hyphen_values = true)]
    pub personal_space: Option<f32>,
    /// Radius of that personal space, centre to centre, metres (Table 6.1: 0.9).
    #[arg(long)]
    pub personal_space_m: Option<f32>,
    /// Drive every environment's robot through the onboard safety governor (limits, acceleration
    /// bound, braking corridor: what `sang run` applies), so the policy learns the dynamics it meets
    /// on the robot; the held-out evaluation is then governed too.
    #[arg(long)]
    pub governed: bool,
    /// Train behind the clearance shield (`sang_planner::shield`): every action that would bring
    /// the robot's centre closer than this to what its scan sees, metres, is masked out of the
    /// policy's distribution; the file's metadata names the shield and evaluation applies it.
    #[arg(long)]
    pub shield_clearance: Option<f32>,
    /// Periods each action is rolled out for by that shield.
    #[arg(long, default_value_t = ClearanceShield::DEFAULT.horizon_steps)]
    pub shield_horizon: u32,
    /// Train on the recorded crowd and its three mirror images (reflected in x, in y, in both), a
    /// quarter of the environments each: four arrangements of the same groups instead of one.
    #[arg(long)]
    pub mirror_crowd: bool,
    /// Train half the environments in each setting (CPP and PS halls around the same crowds);
    /// `--setting` then names the one the held-out evaluation after training runs on.
    #[arg(long)]
    pub both_settings: bool,
    /// Held-out evaluation episodes stamped into the metadata after training.
    #[arg(long, default_value_t = 200)]
    pub eval_episodes: usize,
    /// Updates between checkpoints.
    #[arg(long, default_value_t = 50)]
    pub checkpoint_every: usize,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

pub(crate) fn with_suffix(p: &Path, suffix: &str) -> PathBuf {
    let mut s = p.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

pub fn run(a: &TrainPolicyArgs) -> anyhow::Result<()> {
    let crowd = load_crowd(&a.crowd, a.crowd_part)?;
    let crowd_name = crowd.as_ref().map_or_else(
        || format!("synthetic (people {}..={})", a.people_min, a.people_max),
        |c| c.name.clone(),
    );
    let shield = a.shield_clearance.map(|c| ClearanceShield {
        clearance_m: c,
        horizon_steps: a.shield_horizon,
        ..ClearanceShield::DEFAULT
    });
    anyhow::ensure!(
        shield.is_none_or(|s| s.is_valid()),
        "--shield-clearance / --shield-horizon out of range"
    );
    let opts = PolicyTrainOptions {
        reward: a.reward,
        setting: a.setting,
        crowd,
        crowd_name,
        synthetic: CrowdConfig {
            people_min: a.people_min,
            people_max: a.people_max,
            ..CrowdConfig::default()
        },
        t_max_steps: a.t_max,
        reward_overrides: RewardOverrides {
            collision_human: a.collision_human,
            personal_space: a.personal_space,
            personal_space_m: a.personal_space_m,
            social: a.social,
        },
        updates: a.updates,
        seed: a.seed,
        envs: a.envs,
        lr: a.lr,
        entropy_coef: a.entropy,
        gae_lambda: a.gae_lambda,
        gamma: a.gamma,
        normalize_advantages: !a.raw_advantages,
        reward_scale: a.reward_scale,
        scalar_gain: a.scalar_gain,
        arch: a.arch.arch(4),
        checkpoint: Some(with_suffix(&a.out, ".ckpt")),
        checkpoint_every: a.checkpoint_every,
        resume: a.resume,
        curve_png: Some(with_suffix(&a.out, ".curve.png")),
        command_line: std::env::args().collect::<Vec<_>>().join(" "),
        governed: a.governed,
        shield,
        mirror_crowd: a.mirror_crowd,
        both_settings: a.both_settings,
        ..PolicyTrainOptions::default()
    };
    let trained = train_policy(&opts, !a.quiet)?;
    // Held-out check on the training setting, stamped into the metadata: greedy, evaluation seeds
    // (disjoint from training's), the second half of a recorded crowd.
    let eval_crowd = match &opts.crowd {
        None => None,
        Some(_) => load_crowd(&a.crowd, CrowdPart::SecondHalf)?,
    };
    let eval = NavEvalOptions {
        crowd: eval_crowd,
        synthetic: opts.synthetic.clone(),
        episodes: a.eval_episodes,
        seed: 0,
        t_max_steps: a.t_max,
        governed: a.governed,
        ..NavEvalOptions::new(opts.reward.policy(), a.setting)
    };
    let mut net = trained.net.clone();
    let s = summarise(&run_episodes(&eval, &mut Driver::Net(Box::new(net.clone())))?);
    let mut meta = net.metadata().clone();
    let put = |m: &mut std::collections::BTreeMap<String, String>, k: &str, v: String| {
        m.insert(k.to_owned(), v);
    };
    put(&mut meta, "eval_episodes", s.episodes.to_string());
    put(&mut meta, "eval_success_rate", format!("{:.4}", s.success_rate));
    put(&mut meta, "eval_collision_rate", format!("{:.4}", s.collision_rate));
    put(&mut meta, "eval_human_collision_rate", format!("{:.4}", s.human_collision_rate));
    put(
        &mut meta,
        "eval_protocol",
        format!(
            "greedy, {} episodes, setting {}, {}{} (eval seed 0; sang eval nav)",
            s.episodes,
            a.setting.name(),
            if a.governed { "governed, " } else { "" },
            if opts.crowd.is_some() { "second half of the recording" } else { "synthetic crowds" }
        ),
    );
    net = sang_planner::policy::PolicyNet::new(*net.arch(), net.weights().to_vec(), meta)?;
    net.write(&a.out)?;
    eprintln!(
        "held-out: success {:.3}, collisions {:.3} (people {:.3}) over {} episodes",
        s.success_rate, s.collision_rate, s.human_collision_rate, s.episodes
    );
    println!(
        "wrote {}: {} updates, {} env steps, {:.0} s, {:.0} steps/s, success rate {:.3} (last {} episodes)",
        a.out.display(),
        trained.updates,
        trained.env_steps,
        trained.seconds,
        trained.steps_per_s,
        trained.final_success_rate,
        opts.window
    );
    if a.json {
        println!(
            "{}",
            json!({"out": a.out.display().to_string(), "updates": trained.updates, "env_steps": trained.env_steps,
                   "seconds": trained.seconds, "steps_per_s": trained.steps_per_s,
                   "final_success_rate": trained.final_success_rate, "eval": s})
        );
    }
    Ok(())
}
