//! The robot: a unicycle driven at 10 Hz by one of 14 discrete velocity commands.
//!
//! # Limits (thesis section 6.1 and 6.3)
//!
//! | policy | v (m/s) | w (rad/s) |
//! | --- | --- | --- |
//! | SANG | [-0.5, 1.25] | [-pi/3, pi/3] |
//! | Do et al. | [0, 1.2] | [-pi/6, pi/6] |
//!
//! Both drive the same body, a Pepper-sized disc of radius 0.25 m (the thesis's simulated robot is
//! a Pepper, about 0.48 m x 0.43 m at the base).
//!
//! # The 14 actions (`N_a = 14`, Table 6.1)
//!
//! Neither the thesis nor Do et al. list their 14 actions, so they are chosen here, the same shape
//! for both policies, scaled to each one's limits (`vM` = max forward speed, `wM` = max turn rate):
//!
//! | index | v | w | why |
//! | --- | --- | --- | --- |
//! | 0-4 | vM | -wM, -wM/2, 0, wM/2, wM | cruise: the corners and middle of the top of the velocity box |
//! | 5-9 | vM/2 | -wM, -wM/2, 0, wM/2, wM | half speed, for threading between people |
//! | 10, 11 | 0 | +wM, -wM | turn on the spot (left, right) |
//! | 12 | 0 | 0 | stop and let people move |
//! | 13 | SANG: v_min = -0.5; Do et al.: vM/4 = 0.3 | 0 | SANG backs off (the reverse the thesis added); Do et al., who cannot reverse, creeps |
//!
//! Two speeds times five turn rates cover the box's extreme points (a discrete policy can only
//! ever reach the limits it has actions for) and a finer ring for crowds; the remaining four give
//! the stationary and slow manoeuvres a crowd needs. Every entry lies within the policy's limits
//! (tested).

use core::f32::consts::PI;

/// Number of discrete actions of either policy.
pub const N_ACTIONS: usize = 14;

/// Which policy's limits and action table to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PolicyKind {
    /// This project's (and the thesis's) group-aware policy.
    Sang,
    /// The Do et al. baseline.
    Do2019,
}

impl PolicyKind {
    pub fn name(self) -> &'static str {
        match self {
            PolicyKind::Sang => "sang",
            PolicyKind::Do2019 => "do2019",
        }
    }

    /// Whether the observation carries the group-label channel (SANG only).
    pub fn sees_group_labels(self) -> bool {
        matches!(self, PolicyKind::Sang)
    }
}

/// Velocity and size limits of the robot under one policy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotLimits {
    pub v_min: f32,
    pub v_max: f32,
    pub w_max: f32,
    /// Body radius, metres.
    pub radius: f32,
}

/// Pepper-sized body.
pub const ROBOT_RADIUS_M: f32 = 0.25;

impl RobotLimits {
    pub const SANG: Self = Self { v_min: -0.5, v_max: 1.25, w_max: PI / 3.0, radius: ROBOT_RADIUS_M };
    pub const DO2019: Self = Self { v_min: 0.0, v_max: 1.2, w_max: PI / 6.0, radius: ROBOT_RADIUS_M };

    pub const fn of(kind: PolicyKind) -> Self {
        match kind {
            PolicyKind::Sang => Self::SANG,
            PolicyKind::Do2019 => Self::DO2019,
        }
    }

    /// Clamps a command into the limits (non-finite components become 0).
    pub fn clamp(&self, v: f32, w: f32) -> Velocity {
        let v = if v.is_finite() { v.clamp(self.v_min, self.v_max) } else { 0.0 };
        let w = if w.is_finite() { w.clamp(-self.w_max, self.w_max) } else { 0.0 };
        Velocity { v, w }
    }
}

/// A unicycle command: forward speed (m/s) and turn rate (rad/s, counter-clockwise positive).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Velocity {
    pub v: f32,
    pub w: f32,
}

/// The 14 actions of `kind`, as documented in the module.
pub fn action_table(kind: PolicyKind) -> [Velocity; N_ACTIONS] {
    let l = RobotLimits::of(kind);
    let (vm, wm) = (l.v_max, l.w_max);
    let turns = [-wm, -0.5 * wm, 0.0, 0.5 * wm, wm];
    let mut t = [Velocity::default(); N_ACTIONS];
    for (k, &w) in turns.iter().enumerate() {
        t[k] = Velocity { v: vm, w };
        t[5 + k] = Velocity { v: 0.5 * vm, w };
    }
    t[10] = Velocity { v: 0.0, w: wm };
    t[11] = Velocity { v: 0.0, w: -wm };
    t[12] = Velocity { v: 0.0, w: 0.0 };
    t[13] = match kind {
        PolicyKind::Sang => Velocity { v: l.v_min, w: 0.0 },
        PolicyKind::Do2019 => Velocity { v: 0.25 * vm, w: 0.0 },
    };
    t
}

/// Pose and the command being executed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotState {
    pub x: f32,
    pub y: f32,
    /// Heading, wrapped to (-pi, pi].
    pub theta: f32,
    /// The command applied during the last step.
    pub v: f32,
    pub w: f32,
}

impl RobotState {
    pub fn new(x: f32, y: f32, theta: f32) -> Self {
        Self { x, y, theta: sang_perception::scene::wrap_angle(theta), v: 0.0, w: 0.0 }
    }

    /// Drives `cmd` for `dt` seconds with exact unicycle integration: a straight line when `w` is
    /// (nearly) zero, otherwise an arc of radius `v / w`.
    pub fn step(&mut self, cmd: Velocity, dt: f32) {
        let Velocity { v, w } = cmd;
        let th0 = self.theta;
        let th1 = th0 + w * dt;
        if w.abs() < 1e-6 {
            self.x += v * dt * th0.cos();
            self.y += v * dt * th0.sin();
        } else {
            let r = v / w;
            self.x += r * (th1.sin() - th0.sin());
            self.y -= r * (th1.cos() - th0.cos());
        }
        self.theta = sang_perception::scene::wrap_angle(th1);
        self.v = v;
        self.w = w;
    }

    /// World-frame velocity of the body.
    pub fn velocity_xy(&self) -> (f32, f32) {
        (self.v * self.theta.cos(), self.v * self.theta.sin())
    }
}
