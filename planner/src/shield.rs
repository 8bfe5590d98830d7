//! The clearance shield: an action mask from the policy's own observation that keeps the robot's
//! centre at least `clearance_m` from every wall and person its rays see, whatever the learned
//! policy asks.
//!
//! Why: a policy trained on the bare simulator reaches its goal but skims people (about 0.5 m centre
//! to centre, where 0.5 m is a collision), and the safety governor behind it only slows or stops
//! the robot, which under a policy that keeps asking for the same blocked action ends in a timeout.
//! The shield instead removes from the policy's choice every action that would bring the robot too
//! close, and the policy's own ranking picks among the rest (shielded reinforcement learning's
//! action masking, Alshiekh et al. 2018), so the robot keeps moving where it can.
//!
//! # Rule
//!
//! The obstacle and people channels of the observation ([`crate::policy`]: 240 rays over the 240
//! degrees in front, distances over 10 m) give the points where each ray hits a wall or a person's
//! body, in the robot's frame; the shield reads the same numbers as the network, so it behaves
//! alike in training, in evaluation and in `sang run` (where the rays are cast from the perceived
//! people). Each action `(v, w)` is rolled out as an exact unicycle for `horizon_steps` periods of
//! `dt_s` from the robot's current pose, against those points held still. The action's clearance
//! is the smallest distance from any rolled-out position to any point. An action is allowed when
//! its clearance is at least `clearance_m`, or, when the robot is already closer than that
//! (someone stepped in), at least the current clearance: the robot may then turn on the spot or
//! move away, never closer. Turning on the spot and standing still keep the current clearance, so
//! with the 14-action tables some action is always allowed (with none, the one with the most
//! clearance is taken). Reversing drives into what the forward rays cannot see, so it is allowed
//! only when `allow_reverse` is set. The chosen action is the one with the largest logit among the
//! allowed: the greedy action whenever it is allowed.
//!
//! Points beyond `horizon_steps * dt_s * |v|_max + clearance_m` cannot matter and are skipped. The
//! rule allocates nothing and costs at most 14 x horizon x 480 distance checks per cycle. An
//! observation too short or with non-finite distances is read as far as it is usable (the policy
//! itself rejects it).

use std::collections::BTreeMap;

use crate::observation::{ray_angle, N_RAYS, RAY_RANGE_M};
use crate::robot::N_ACTIONS;

/// Offsets of the ray channels the shield reads: obstacles, people.
const CHANNELS: [usize; 2] = [0, N_RAYS];

/// Metadata key of a policy file trained behind the shield: its `clearance_m`.
pub const CLEARANCE_KEY: &str = "shield_clearance_m";
/// Metadata key: its `horizon_steps`.
pub const HORIZON_KEY: &str = "shield_horizon_steps";

/// The shield's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClearanceShield {
    /// Smallest allowed distance from the robot's centre to a return, m (robot radius plus margin).
    pub clearance_m: f32,
    /// Periods each action is rolled out for.
    pub horizon_steps: u32,
    /// Control period, s.
    pub dt_s: f32,
    /// Whether actions with `v < 0` may be chosen.
    pub allow_reverse: bool,
}

impl ClearanceShield {
    /// Robot radius 0.25 m plus 0.05 m, one 10 Hz period ahead, no reversing: the robot's centre
    /// stays 0.3 m from every surface its rays see, 0.55 m from a person's centre (0.5 m is a
    /// collision). Measured on synthetic CPP crowds (200 episodes, the SANG file shipped before the
    /// first one trained behind the shield): 0.3 m and one period kept 94.5 % success with no
    /// collision; 0.35 m left 66 % of episodes timing out, as the robot then stops short of the
    /// 0.65 m at which people step aside; three periods ahead were as restrictive.
    pub const DEFAULT: Self = Self { clearance_m: 0.3, horizon_steps: 1, dt_s: 0.1, allow_reverse: false };

    /// The shield behind the safety governor: its clearance no wider than the governor's field
    /// radius (footprint plus sensing margin, [`crate::safety::SafetyConfig::field_radius`]). Wider
    /// than the field, it refuses every forward action where the governor would let the robot
    /// drive, and a robot whose centre the governor let come to 0.29 m of a wall stood there, its
    /// 0.3 m shield masking all forward motion, until the episode timed out: 1000 governed synthetic
    /// CPP episodes went from 82.9 to 92.2 % success (passable: 93.1 to 96.9 %), no collision
    /// either way. The governor still stops for what its field holds.
    pub fn within_field(mut self, field_radius_m: f32) -> Self {
        if field_radius_m.is_finite() && field_radius_m >= 0.0 {
            self.clearance_m = self.clearance_m.min(field_radius_m);
        }
        self
    }

    /// Whether the parameters are usable (finite, positive, a horizon of 1 to 50 periods).
    pub fn is_valid(&self) -> bool {
        self.clearance_m.is_finite()
            && self.clearance_m >= 0.0
            && self.dt_s.is_finite()
            && self.dt_s > 0.0
            && (1..=50).contains(&self.horizon_steps)
    }

    /// The shield a policy file was trained behind (its metadata's [`CLEARANCE_KEY`] and
    /// [`HORIZON_KEY`]); `None` when it names none or an unusable one.
    pub fn from_metadata(meta: &BTreeMap<String, String>) -> Option<Self> {
        let clearance_m = meta.get(CLEARANCE_KEY)?.parse().ok()?;
        let horizon_steps =
            meta.get(HORIZON_KEY).map_or(Some(Self::DEFAULT.horizon_steps), |h| h.parse().ok())?;
        Some(Self { clearance_m, horizon_steps, ..Self::DEFAULT }).filter(Self::is_valid)
    }

    /// The shield a policy runs behind onboard and in evaluation: the one its file names, else
    /// [`Self::DEFAULT`]. Like the governor, it is part of the stack, not of the network.
    pub fn for_policy(meta: &BTreeMap<String, String>) -> Self {
        Self::from_metadata(meta).unwrap_or(Self::DEFAULT)
    }

    /// The metadata entries [`Self::from_metadata`] reads.
    pub fn metadata(&self) -> [(String, String); 2] {
        [
            (CLEARANCE_KEY.to_owned(), self.clearance_m.to_string()),
            (HORIZON_KEY.to_owned(), self.horizon_steps.to_string()),
        ]
    }

    /// The clearance of each action (metres; infinite with nothing in reach) and the current one,
    /// on observation `obs`.
    pub fn clearances(&self, obs: &[f32], actions: &[(f32, f32); N_ACTIONS]) -> ([f32; N_ACTIONS], f32) {
        let v_max = actions.iter().fold(0.0f32, |m, a| m.max(a.0.abs()));
        let reach = self.horizon_steps as f32 * self.dt_s * v_max + self.clearance_m;
        let mut points = [[0.0f32; 2]; 2 * N_RAYS];
        let mut n = 0;
        let mut current = f32::INFINITY;
        for c in CHANNELS {
            for (i, &x) in obs.iter().skip(c).take(N_RAYS).enumerate() {
                // 1 (or more) is "nothing within range"; negative or non-finite is unusable.
                if !(x.is_finite() && (0.0..1.0).contains(&x)) {
                    continue;
                }
                let r = x * RAY_RANGE_M;
                current = current.min(r);
                if r <= reach {
                    let a = ray_angle(i);
                    points[n] = [r * a.cos(), r * a.sin()];
                    n += 1;
                }
            }
        }
        let points = &points[..n];
        let mut out = [f32::INFINITY; N_ACTIONS];
        for (c, &(v, w)) in out.iter_mut().zip(actions) {
            if v == 0.0 {
                // Turning on the spot or standing: the centre stays where it is.
                *c = current;
                continue;
            }
            for [x, y] in rollout(v, w, self.dt_s, self.horizon_steps) {
                for p in points {
                    *c = c.min((p[0] - x).hypot(p[1] - y));
                }
            }
        }
        (out, current)
    }

    /// Which actions the rule allows on observation `obs` (at least one whenever `actions` has one
    /// with `v = 0`: see the module).
    pub fn allowed(&self, obs: &[f32], actions: &[(f32, f32); N_ACTIONS]) -> [bool; N_ACTIONS] {
        let (clear, current) = self.clearances(obs, actions);
        let need = self.clearance_m.min(current);
        core::array::from_fn(|a| (self.allow_reverse || actions[a].0 >= 0.0) && clear[a] >= need)
    }

    /// The action to execute: `greedy` when it is allowed, else the allowed action with the largest
    /// logit (see the module's rule).
    pub fn choose(
        &self,
        obs: &[f32],
        logits: &[f32; N_ACTIONS],
        actions: &[(f32, f32); N_ACTIONS],
        greedy: usize,
    ) -> usize {
        let allowed = self.allowed(obs, actions);
        if allowed.get(greedy).copied().unwrap_or(false) {
            return greedy;
        }
        // Some action is allowed whenever the table has one with `v = 0` (the 14-action tables
        // have three); with none, the action that keeps the most clearance.
        let best_of = |ok: &dyn Fn(usize) -> bool, key: &dyn Fn(usize) -> f32| {
            (0..N_ACTIONS).filter(|&a| ok(a)).fold(None, |best: Option<usize>, a| match best {
                Some(b) if key(b) >= key(a) => Some(b),
                _ => Some(a),
            })
        };
        best_of(&|a| allowed[a], &|a| logits[a]).unwrap_or_else(|| {
            let (clear, _) = self.clearances(obs, actions);
            best_of(&|_| true, &|a| clear[a]).unwrap_or(0)
        })
    }
}

/// The positions, in the robot's frame, after each of `steps` periods of `dt` at `(v, w)` from the
/// origin facing +x: the exact unicycle, as the simulator's robot moves.
fn rollout(v: f32, w: f32, dt: f32, steps: u32) -> impl Iterator<Item = [f32; 2]> {
    let (mut x, mut y, mut th) = (0.0f32, 0.0f32, 0.0f32);
    (0..steps).map(move |_| {
        if w.abs() < 1e-6 {
            x += v * dt * th.cos();
            y += v * dt * th.sin();
        } else {
            let th1 = th + w * dt;
            x += v / w * (th1.sin() - th.sin());
            y -= v / w * (th1.cos() - th.cos());
            th = th1;
        }
        [x, y]
    })
}

impl Default for ClearanceShield {
    fn default() -> Self {
        Self::DEFAULT
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Forward fast / slow, turn on the spot, stand, reverse: a cut-down SANG table.
    fn table() -> [(f32, f32); N_ACTIONS] {
        let mut t = [(0.0, 0.0); N_ACTIONS];
        let turns = [-1.0, -0.5, 0.0, 0.5, 1.0];
        for (k, &w) in turns.iter().enumerate() {
            t[k] = (1.25, w);
            t[5 + k] = (0.625, w);
        }
        t[10] = (0.0, 1.0);
        t[11] = (0.0, -1.0);
        t[12] = (0.0, 0.0);
        t[13] = (-0.5, 0.0);
        t
    }

    /// An observation with nothing in range but a person's surface at `r` on the rays whose angle
    /// lies in `[lo, hi]` degrees.
    fn obs_with(r: f32, lo: f32, hi: f32) -> Vec<f32> {
        let mut obs = vec![1.0f32; crate::observation::OBS_LEN];
        for i in 0..N_RAYS {
            let deg = -119.5 + i as f32;
            if (lo..=hi).contains(&deg) {
                obs[N_RAYS + i] = r / RAY_RANGE_M;
            }
        }
        obs
    }

    #[test]
    fn an_open_view_keeps_the_greedy_action() {
        let s = ClearanceShield::DEFAULT;
        let logits = [0.0; N_ACTIONS];
        assert_eq!(s.choose(&obs_with(1.0, 1000.0, 1000.0), &logits, &table(), 2), 2);
    }

    #[test]
    fn a_person_straight_ahead_masks_driving_into_them_and_the_next_best_action_is_taken() {
        let s = ClearanceShield { clearance_m: 0.4, horizon_steps: 3, ..ClearanceShield::DEFAULT };
        // Someone 0.7 m ahead over +-10 degrees: straight at 1.25 m/s for 0.3 s ends 0.325 m from them.
        let scan = obs_with(0.7, -10.0, 10.0);
        let mut logits = [0.0; N_ACTIONS];
        logits[2] = 5.0; // straight, fast
        logits[7] = 4.0; // straight, slow: 0.51 m left after 0.3 s, allowed
        logits[0] = 3.0;
        let (clear, current) = s.clearances(&scan, &table());
        assert!((current - 0.7).abs() < 1e-6);
        assert!(clear[2] < 0.4 && clear[7] >= 0.4, "{clear:?}");
        // The wall channel counts the same as the people channel.
        let mut wall = obs_with(1.0, 1000.0, 1000.0);
        wall[..N_RAYS].copy_from_slice(&scan[N_RAYS..2 * N_RAYS]);
        assert_eq!(s.clearances(&wall, &table()), (clear, current));
        assert_eq!(s.choose(&scan, &logits, &table(), 2), 7);
    }

    #[test]
    fn when_already_too_close_only_actions_that_get_no_closer_are_allowed() {
        let s = ClearanceShield { clearance_m: 0.4, horizon_steps: 3, ..ClearanceShield::DEFAULT };
        let scan = obs_with(0.3, -30.0, 30.0);
        let mut logits = [0.0; N_ACTIONS];
        logits[7] = 9.0; // straight on, slowly: closer
        logits[13] = 8.0; // reverse: masked (unseen behind)
        logits[10] = 1.0; // turn on the spot: keeps 0.3 m
        assert_eq!(s.choose(&scan, &logits, &table(), 7), 10);
        let rev = ClearanceShield { allow_reverse: true, ..s };
        assert_eq!(rev.choose(&scan, &logits, &table(), 7), 13);
    }

    #[test]
    fn some_action_is_always_allowed_and_the_rule_never_panics_on_odd_observations() {
        let s = ClearanceShield::DEFAULT;
        let logits = [1.0; N_ACTIONS];
        let mut nan = obs_with(0.0, -120.0, 120.0);
        nan[N_RAYS + 5] = f32::NAN;
        nan[6] = -1.0;
        for obs in [nan, obs_with(0.0, -120.0, 120.0), vec![], vec![0.01; 7]] {
            let allowed = s.allowed(&obs, &table());
            assert!(allowed.iter().any(|&a| a), "{allowed:?}");
            assert!(s.choose(&obs, &logits, &table(), 0) < N_ACTIONS);
        }
        assert!(s.is_valid());
        assert!(!ClearanceShield { horizon_steps: 0, ..s }.is_valid());
        assert!(!ClearanceShield { clearance_m: f32::NAN, ..s }.is_valid());
    }

    #[test]
    fn a_policy_files_metadata_carries_its_shield() {
        let s = ClearanceShield { clearance_m: 0.35, horizon_steps: 4, ..ClearanceShield::DEFAULT };
        let meta: BTreeMap<String, String> = s.metadata().into_iter().collect();
        assert_eq!(ClearanceShield::from_metadata(&meta), Some(s));
        assert_eq!(ClearanceShield::from_metadata(&BTreeMap::new()), None);
        let bad = BTreeMap::from([(CLEARANCE_KEY.to_owned(), "-1".to_owned())]);
        assert_eq!(ClearanceShield::from_metadata(&bad), None);
    }
}
