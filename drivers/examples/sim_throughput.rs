//! Environment steps per second on one core with 18 humans (SALSA's count).
//!
//! `cargo run --release -p sang-drivers --example sim_throughput [steps]`
//!
//! Steps a `VecEnv` of 16 synthetic-crowd environments with a fixed pseudo-random action sequence,
//! resetting finished episodes (resets are included in the time), on the calling thread only.
//! Prints steps/s for SANG and Do et al. and how many steps needed ORCA.

use std::time::Instant;

use sang_drivers::sim::{CrowdSource, EnvConfig, StepOutcome, VecEnv, WorldConfig};
use sang_drivers::synthetic::CrowdConfig;
use sang_planner::observation::OBS_LEN;
use sang_planner::robot::PolicyKind;

fn main() {
    let steps: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(400_000);
    let n = 16;
    for (policy, world) in [(PolicyKind::Sang, WorldConfig::cpp()), (PolicyKind::Do2019, WorldConfig::ps())] {
        let crowd = CrowdConfig { people_min: 18, people_max: 18, ..CrowdConfig::default() };
        let source = CrowdSource::Synthetic { config: crowd, generator_seed: 2023 };
        let cfg = EnvConfig::new(policy, world);
        let Ok(mut venv) = VecEnv::new(cfg, source, n, 7) else {
            eprintln!("cannot build the environments");
            return;
        };
        let mut obs = vec![0.0f32; n * OBS_LEN];
        let mut out = vec![StepOutcome { done: None, info: *venv.envs()[0].info() }; n];
        let mut actions = vec![0usize; n];
        if venv.reset_all(&mut obs).is_err() {
            return;
        }
        let mut k: u32 = 0;
        let mut orca = 0u64;
        let mut episodes = 0usize;
        let start = Instant::now();
        let rounds = steps / n as u64;
        for _ in 0..rounds {
            for a in actions.iter_mut() {
                k = k.wrapping_add(1);
                *a = ((k.wrapping_mul(2_654_435_761) >> 9) % 14) as usize;
            }
            let before: u64 = venv.envs().iter().map(|e| e.crowd().orca_calls()).sum();
            if venv.step(&actions, &mut obs, &mut out).is_err() {
                return;
            }
            let after: u64 = venv.envs().iter().map(|e| e.crowd().orca_calls()).sum();
            orca += after.saturating_sub(before);
            match venv.reset_done(&mut obs) {
                Ok(r) => episodes += r,
                Err(_) => return,
            }
        }
        let secs = start.elapsed().as_secs_f64();
        let total = rounds * n as u64;
        println!(
            "{}: {total} steps of {n} envs x 18 humans in {secs:.2} s = {:.0} steps/s on one core \
             ({episodes} episodes, {:.2} ORCA calls per step)",
            policy.name(),
            total as f64 / secs,
            orca as f64 / total as f64
        );
    }
}
