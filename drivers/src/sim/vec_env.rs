//! A fixed number of environments stepped together, for training.
//!
//! Environment `i`'s episode `k` (counting from 0 at [`VecEnv::reset_all`]) uses the reset seed
//! [`VecEnv::episode_seed`]`(base_seed, i, k)`, so a `VecEnv` of `N` is exactly `N` independent
//! [`Env`]s reset with those seeds (tested), whatever order or thread steps them.
//!
//! Observations are one contiguous row-major buffer, `N x OBS_LEN` floats. Finished environments
//! are not reset inside [`VecEnv::step`]: the caller first scores the final step (the rewards need
//! the final people and groups, read through [`VecEnv::env`]), then calls [`VecEnv::reset_done`],
//! which starts the next episode of every finished environment and overwrites its observation row.

use super::episode::{CrowdSource, Env, EnvConfig, StepOutcome};
use super::SimError;
use sang_planner::observation::OBS_LEN;
use sang_planner::robot::Velocity;

/// `N` environments with deterministic per-episode seeds.
#[derive(Debug, Clone)]
pub struct VecEnv {
    envs: Vec<Env>,
    episodes: Vec<u64>,
    base_seed: u64,
}

/// SplitMix64 finaliser.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl VecEnv {
    /// `n` environments on `source` (a recording is shared, synthetic crowds are drawn per
    /// environment and episode).
    pub fn new(config: EnvConfig, source: CrowdSource, n: usize, base_seed: u64) -> Result<Self, SimError> {
        Self::mixed(&[(config, source)], n, base_seed)
    }

    /// `n` environments over several configurations and sources: environment `i` on
    /// `kinds[i % kinds.len()]` (e.g. a recording and its mirror images, or both settings). Seeds
    /// are as [`VecEnv::new`]'s.
    pub fn mixed(kinds: &[(EnvConfig, CrowdSource)], n: usize, base_seed: u64) -> Result<Self, SimError> {
        if n == 0 || kinds.is_empty() {
            return Err(SimError::Config(
                "a VecEnv needs at least one environment and one crowd source".into(),
            ));
        }
        let firsts = kinds.iter().map(|(c, s)| Env::new(*c, s.clone())).collect::<Result<Vec<_>, _>>()?;
        // Clones share a recording's tracks; a synthetic source's tracks are copied on first write.
        let envs = (0..n).map(|i| firsts[i % firsts.len()].clone()).collect();
        Ok(Self { envs, episodes: vec![0; n], base_seed })
    }

    /// Reset seed of environment `env`'s episode `episode`.
    pub fn episode_seed(base_seed: u64, env: usize, episode: u64) -> u64 {
        mix(mix(base_seed ^ mix(env as u64)) ^ episode)
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    pub fn env(&self, i: usize) -> Option<&Env> {
        self.envs.get(i)
    }

    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// Episode counter of environment `i`.
    pub fn episode(&self, i: usize) -> u64 {
        self.episodes.get(i).copied().unwrap_or(0)
    }

    fn check(&self, obs: &[f32]) -> Result<(), SimError> {
        let want = self.envs.len() * OBS_LEN;
        if obs.len() != want {
            return Err(SimError::ObservationLength { got: obs.len(), expected: want });
        }
        Ok(())
    }

    /// Starts episode 0 everywhere.
    pub fn reset_all(&mut self, obs: &mut [f32]) -> Result<(), SimError> {
        self.check(obs)?;
        for (i, (env, row)) in self.envs.iter_mut().zip(obs.chunks_exact_mut(OBS_LEN)).enumerate() {
            self.episodes[i] = 0;
            env.reset(Self::episode_seed(self.base_seed, i, 0), row)?;
        }
        Ok(())
    }

    /// Steps every running environment with its action; finished ones are left alone and report
    /// their final outcome again (`done` stays set) until [`VecEnv::reset_done`].
    pub fn step(
        &mut self,
        actions: &[usize],
        obs: &mut [f32],
        out: &mut [StepOutcome],
    ) -> Result<(), SimError> {
        self.step_with(actions, obs, out, |_, _, v| v)
    }

    /// [`VecEnv::step`], with each action's velocity passed through `filter(env index, env,
    /// velocity)` before the robot executes it (governed training runs the onboard safety governor
    /// there, on the scan the environment rendered last step).
    pub fn step_with(
        &mut self,
        actions: &[usize],
        obs: &mut [f32],
        out: &mut [StepOutcome],
        mut filter: impl FnMut(usize, &Env, Velocity) -> Velocity,
    ) -> Result<(), SimError> {
        self.check(obs)?;
        if actions.len() != self.envs.len() || out.len() != self.envs.len() {
            return Err(SimError::Config(format!(
                "{} environments but {} actions and {} outcome slots",
                self.envs.len(),
                actions.len(),
                out.len()
            )));
        }
        for (i, ((env, row), (&a, o))) in self
            .envs
            .iter_mut()
            .zip(obs.chunks_exact_mut(OBS_LEN))
            .zip(actions.iter().zip(out.iter_mut()))
            .enumerate()
        {
            *o = if env.done().is_some() {
                StepOutcome { done: env.done(), info: *env.info() }
            } else {
                let v = *env.actions().get(a).ok_or(SimError::InvalidAction { action: a })?;
                let v = filter(i, env, v);
                env.step_velocity(v, row)?
            };
        }
        Ok(())
    }

    /// Starts the next episode of every finished environment; returns how many were reset.
    pub fn reset_done(&mut self, obs: &mut [f32]) -> Result<usize, SimError> {
        self.check(obs)?;
        let mut n = 0;
        for (i, (env, row)) in self.envs.iter_mut().zip(obs.chunks_exact_mut(OBS_LEN)).enumerate() {
            if env.done().is_some() {
                self.episodes[i] += 1;
                env.reset(Self::episode_seed(self.base_seed, i, self.episodes[i]), row)?;
                n += 1;
            }
        }
        Ok(n)
    }
}
