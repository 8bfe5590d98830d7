//! The safety governor: the last stage between the policy and the base. Every cycle it turns the
//! policy's [`VelocityCommand`] into a [`SafeCommand`]:
//!
//! 1. non-finite `v` or `w` (NaN, ±inf) is rejected: the target becomes zero, counted, flagged;
//! 2. `v` is clamped to `[v_min, v_max]`, `w` to `[-w_max, w_max]`;
//! 3. a protective field: the braking corridor is a rectangle ahead of the robot,
//!    `robot_width + width_margin` wide and `front_m + v^2/(2 a_max) + v * reaction_time +
//!    length_margin` long (from the robot centre; the LiDAR sits `lidar_offset_x` ahead of it), so it
//!    grows with speed. With `reaction_time = 0` and `front_m = 0` it is the plain
//!    `v^2/(2 a_max) + margin`; the default keeps one cycle of reaction. If a LiDAR beam inside the
//!    corridor for the larger of the current and the target forward speed returns an obstacle:
//!    - with `slow_to_free_distance` (the default), the target speed is lowered to the fastest speed
//!      whose corridor ends before the nearest return ahead (speed and separation monitoring, as
//!      speed-switched protective fields do on industrial mobile robots), so the robot slows as it
//!      nears a person instead of halting 1.2 m short at walking speed;
//!    - when even the corridor at rest (`front_m + length_margin`) holds a return, or without
//!      `slow_to_free_distance`, the target speed becomes zero; the yaw rate too, unless
//!      `turn_when_blocked` lets the robot turn on the spot (a round differential-drive robot sweeps
//!      no new floor turning in place, and a policy that keeps asking to drive on would otherwise
//!      stand still for ever);
//! 4. the change from the previous output is limited to `a_max * dt` and `alpha_max * dt`, so even the
//!    stop ramps down at `a_max`, the deceleration the corridor length assumes.
//!
//! The output is always finite, within the limits and within the acceleration bound (a proptest checks
//! it over random command sequences). Reverse motion is not covered by the forward corridor: keep
//! `v_min` small (default -0.2 m/s). Missing scan: with `require_scan` (default) the governor stops.
//! Fixed-size, `#[repr(C)]`, `Copy` types; no allocation; deterministic.

use thiserror::Error;

/// Most LiDAR beams a [`ScanInput`] holds (a 270° scanner at 0.25°).
pub const MAX_BEAMS: usize = 1081;

/// Output flag: the command was not finite and was replaced by zero.
pub const FLAG_NON_FINITE: u32 = 1 << 0;
/// Output flag: `v` or `w` was clamped to the limits.
pub const FLAG_CLAMPED: u32 = 1 << 1;
/// Output flag: the acceleration limit changed the output.
pub const FLAG_ACCEL_LIMITED: u32 = 1 << 2;
/// Output flag: an obstacle in the braking corridor; stopping.
pub const FLAG_OBSTACLE: u32 = 1 << 3;
/// Output flag: no scan this cycle (with `require_scan`); stopping.
pub const FLAG_NO_SCAN: u32 = 1 << 4;
/// Output flag: no command this cycle; stopping.
pub const FLAG_NO_COMMAND: u32 = 1 << 5;
/// Output flag: an obstacle ahead; the target speed was lowered to what the free distance allows.
pub const FLAG_SLOWED: u32 = 1 << 6;

/// A velocity command from a policy or teleop: forward speed and yaw rate.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VelocityCommand {
    /// Forward velocity, m/s.
    pub v: f32,
    /// Yaw rate, rad/s, counter-clockwise.
    pub w: f32,
}

/// The governor's output: a command the base may follow.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SafeCommand {
    /// Forward velocity, m/s; finite, within limits.
    pub v: f32,
    /// Yaw rate, rad/s; finite, within limits.
    pub w: f32,
    /// `FLAG_*` bits: what the governor changed this cycle.
    pub flags: u32,
}

/// A LiDAR scan for the protective field: beam `i` at angle `angle_min + i * angle_increment` (rad,
/// counter-clockwise from the robot's +x, forward), range in metres. Non-finite ranges and ranges below
/// `range_min` mean "no return" and are ignored (counted).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanInput {
    /// Ranges, m; the first `len` are valid.
    pub ranges: [f32; MAX_BEAMS],
    /// Number of valid beams.
    pub len: u16,
    /// Angle of beam 0, rad.
    pub angle_min: f32,
    /// Angle between beams, rad.
    pub angle_increment: f32,
    /// Shortest valid range, m.
    pub range_min: f32,
}

/// A scan that does not fit [`ScanInput`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error("scan of {0} beams exceeds the capacity of {MAX_BEAMS}")]
pub struct ScanTooLong(pub usize);

impl ScanInput {
    /// An empty scan.
    pub fn empty() -> Self {
        Self {
            ranges: [f32::INFINITY; MAX_BEAMS],
            len: 0,
            angle_min: 0.0,
            angle_increment: 0.0,
            range_min: 0.0,
        }
    }

    /// A scan from a slice of ranges; more than [`MAX_BEAMS`] is an error, not a truncation.
    pub fn from_ranges(
        ranges: &[f32],
        angle_min: f32,
        angle_increment: f32,
        range_min: f32,
    ) -> Result<Self, ScanTooLong> {
        if ranges.len() > MAX_BEAMS {
            return Err(ScanTooLong(ranges.len()));
        }
        let mut s = Self::empty();
        s.ranges[..ranges.len()].copy_from_slice(ranges);
        s.len = ranges.len() as u16;
        s.angle_min = angle_min;
        s.angle_increment = angle_increment;
        s.range_min = range_min;
        Ok(s)
    }

    /// The valid ranges.
    pub fn ranges(&self) -> &[f32] {
        &self.ranges[..usize::from(self.len).min(MAX_BEAMS)]
    }
}

/// Limits and geometry of the governor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyConfig {
    /// Cycle period, s.
    pub dt: f32,
    /// Largest forward speed, m/s.
    pub v_max: f32,
    /// Smallest (most negative) speed, m/s; <= 0.
    pub v_min: f32,
    /// Largest |yaw rate|, rad/s.
    pub w_max: f32,
    /// Largest |linear acceleration|, m/s^2; also the braking deceleration of the corridor.
    pub a_max: f32,
    /// Largest |angular acceleration|, rad/s^2.
    pub alpha_max: f32,
    /// Robot width, m.
    pub robot_width: f32,
    /// Added to the robot width for the corridor width (total, both sides), m.
    pub width_margin: f32,
    /// Added to the braking distance, m.
    pub length_margin: f32,
    /// Distance from the robot centre to its front, m.
    pub front_m: f32,
    /// Reaction time covered by the corridor, s (one cycle by default).
    pub reaction_time: f32,
    /// LiDAR position ahead of the robot centre, m.
    pub lidar_offset_x: f32,
    /// Stop when no scan is given.
    pub require_scan: bool,
    /// With an obstacle in the corridor, keep the commanded yaw rate (turn on the spot) instead of
    /// stopping the turn too. Only for a round robot whose footprint the turn does not change.
    pub turn_when_blocked: bool,
    /// With an obstacle in the corridor, slow to the speed whose corridor is clear rather than stop,
    /// as long as the corridor at rest is clear.
    pub slow_to_free_distance: bool,
}

impl Default for SafetyConfig {
    /// 10 Hz; v in [-0.2, 1.0] m/s, |w| <= 1.5 rad/s, a 1.0 m/s^2, alpha 3.0 rad/s^2; 0.5 m wide robot,
    /// 0.2 m width margin, 0.3 m length margin, front 0.3 m, 0.1 s reaction, LiDAR at the centre;
    /// slows to the free distance, stops turning too when blocked.
    fn default() -> Self {
        Self {
            dt: 0.1,
            v_max: 1.0,
            v_min: -0.2,
            w_max: 1.5,
            a_max: 1.0,
            alpha_max: 3.0,
            robot_width: 0.5,
            width_margin: 0.2,
            length_margin: 0.3,
            front_m: 0.3,
            reaction_time: 0.1,
            lidar_offset_x: 0.0,
            require_scan: true,
            turn_when_blocked: false,
            slow_to_free_distance: true,
        }
    }
}

/// A configuration the governor refuses.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum SafetyConfigError {
    /// A parameter that must be finite and > 0.
    #[error("{name} must be finite and > 0, got {value}")]
    NotPositive {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f32,
    },
    /// A parameter that must be finite and >= 0.
    #[error("{name} must be finite and >= 0, got {value}")]
    Negative {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f32,
    },
    /// `v_min` above zero.
    #[error("v_min must be finite and <= 0, got {0}")]
    VMin(f32),
}

impl SafetyConfig {
    /// Checks the configuration.
    pub fn validate(&self) -> Result<(), SafetyConfigError> {
        for (name, value) in [
            ("dt", self.dt),
            ("v_max", self.v_max),
            ("w_max", self.w_max),
            ("a_max", self.a_max),
            ("alpha_max", self.alpha_max),
            ("robot_width", self.robot_width),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(SafetyConfigError::NotPositive { name, value });
            }
        }
        for (name, value) in [
            ("width_margin", self.width_margin),
            ("length_margin", self.length_margin),
            ("front_m", self.front_m),
            ("reaction_time", self.reaction_time),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SafetyConfigError::Negative { name, value });
            }
        }
        if !(self.v_min.is_finite() && self.v_min <= 0.0) {
            return Err(SafetyConfigError::VMin(self.v_min));
        }
        if !self.lidar_offset_x.is_finite() {
            return Err(SafetyConfigError::Negative { name: "lidar_offset_x", value: self.lidar_offset_x });
        }
        Ok(())
    }

    /// Braking corridor length (from the robot centre) at forward speed `v`, m.
    pub fn corridor_length(&self, v: f32) -> f32 {
        let v = v.max(0.0);
        self.front_m + v * v / (2.0 * self.a_max) + v * self.reaction_time + self.length_margin
    }

    /// Corridor width, m.
    pub fn corridor_width(&self) -> f32 {
        self.robot_width + self.width_margin
    }

    /// The distance from the robot centre to the nearest valid return ahead within the corridor's
    /// width (`None`: nothing ahead), and how many beams were no-returns (non-finite, below
    /// `range_min`, or at a non-finite angle).
    pub fn nearest_ahead(&self, scan: &ScanInput) -> (Option<f32>, u64) {
        let half = 0.5 * self.corridor_width();
        let mut nearest: Option<f32> = None;
        let mut invalid = 0u64;
        for (i, &r) in scan.ranges().iter().enumerate() {
            if !r.is_finite() || r < scan.range_min || r <= 0.0 {
                invalid += 1;
                continue;
            }
            let a = scan.angle_min + i as f32 * scan.angle_increment;
            if !a.is_finite() {
                invalid += 1;
                continue;
            }
            let x = self.lidar_offset_x + r * a.cos();
            let y = r * a.sin();
            if x >= 0.0 && y.abs() <= half && nearest.is_none_or(|n| x < n) {
                nearest = Some(x);
            }
        }
        (nearest, invalid)
    }

    /// The fastest forward speed whose corridor ends at or before `free` metres from the robot
    /// centre (the positive root of `corridor_length(v) = free`); 0 when even the corridor at rest
    /// reaches past `free`.
    pub fn speed_for_free_distance(&self, free: f32) -> f32 {
        let slack = free - self.front_m - self.length_margin;
        if slack.is_nan() || slack <= 0.0 {
            return 0.0;
        }
        let t = self.reaction_time;
        (self.a_max * (-t + (t * t + 2.0 * slack / self.a_max).sqrt())).max(0.0)
    }
}

/// Counters of the governor.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SafetyCounters {
    /// Cycles.
    pub cycles: u64,
    /// Commands rejected as non-finite.
    pub non_finite: u64,
    /// Commands clamped.
    pub clamped: u64,
    /// Cycles limited by the acceleration bound.
    pub accel_limited: u64,
    /// Cycles with an obstacle in the corridor at rest (or any corridor, without
    /// `slow_to_free_distance`): stopping.
    pub obstacle_stops: u64,
    /// Cycles slowed to the free distance ahead.
    pub obstacle_slowdowns: u64,
    /// Cycles without a scan (with `require_scan`).
    pub no_scan: u64,
    /// Cycles without a command.
    pub no_command: u64,
    /// Beams ignored as no-return (non-finite or below `range_min`).
    pub invalid_beams: u64,
}

/// The safety governor stage.
#[derive(Debug, Clone)]
pub struct SafetyGovernor {
    cfg: SafetyConfig,
    last: SafeCommand,
    counters: SafetyCounters,
}

impl SafetyGovernor {
    /// Builds the governor, at rest.
    pub fn new(cfg: SafetyConfig) -> Result<Self, SafetyConfigError> {
        cfg.validate()?;
        Ok(Self { cfg, last: SafeCommand::default(), counters: SafetyCounters::default() })
    }

    /// The configuration.
    pub fn config(&self) -> &SafetyConfig {
        &self.cfg
    }
    /// The last output.
    pub fn last(&self) -> SafeCommand {
        self.last
    }
    /// Counters.
    pub fn counters(&self) -> SafetyCounters {
        self.counters
    }
    /// Back to rest (e.g. after the watchdog stopped the base).
    pub fn reset(&mut self) {
        self.last = SafeCommand::default();
    }

    /// The nearest valid return ahead within the corridor's width ([`SafetyConfig::nearest_ahead`]),
    /// counting the no-return beams.
    fn nearest_ahead(&mut self, scan: &ScanInput) -> Option<f32> {
        let (nearest, invalid) = self.cfg.nearest_ahead(scan);
        self.counters.invalid_beams += invalid;
        nearest
    }

    /// One cycle: the command of this cycle (`None`: none arrived, which stops) and the latest scan.
    pub fn process(&mut self, cmd: Option<VelocityCommand>, scan: Option<&ScanInput>) -> SafeCommand {
        let c = &self.cfg;
        self.counters.cycles += 1;
        let mut flags = 0;
        let (mut v, mut w) = match cmd {
            Some(VelocityCommand { v, w }) if v.is_finite() && w.is_finite() => (v, w),
            Some(_) => {
                flags |= FLAG_NON_FINITE;
                self.counters.non_finite += 1;
                (0.0, 0.0)
            }
            None => {
                flags |= FLAG_NO_COMMAND;
                self.counters.no_command += 1;
                (0.0, 0.0)
            }
        };
        let (cv, cw) = (v.clamp(c.v_min, c.v_max), w.clamp(-c.w_max, c.w_max));
        if cv != v || cw != w {
            flags |= FLAG_CLAMPED;
            self.counters.clamped += 1;
        }
        (v, w) = (cv, cw);

        let reach = self.cfg.corridor_length(v.max(self.last.v));
        match scan.map(|s| self.nearest_ahead(s)) {
            Some(Some(free)) if free <= reach => {
                let slowed =
                    if self.cfg.slow_to_free_distance { self.cfg.speed_for_free_distance(free) } else { 0.0 };
                if slowed > 0.0 {
                    flags |= FLAG_SLOWED;
                    self.counters.obstacle_slowdowns += 1;
                    v = v.min(slowed);
                } else {
                    flags |= FLAG_OBSTACLE;
                    self.counters.obstacle_stops += 1;
                    v = 0.0;
                    if !self.cfg.turn_when_blocked {
                        w = 0.0;
                    }
                }
            }
            Some(_) => {}
            None if self.cfg.require_scan => {
                flags |= FLAG_NO_SCAN;
                self.counters.no_scan += 1;
                (v, w) = (0.0, 0.0);
            }
            None => {}
        }

        let c = &self.cfg;
        let dv = c.a_max * c.dt;
        let dw = c.alpha_max * c.dt;
        let lv = v.clamp(self.last.v - dv, self.last.v + dv).clamp(c.v_min, c.v_max);
        let lw = w.clamp(self.last.w - dw, self.last.w + dw).clamp(-c.w_max, c.w_max);
        if lv != v || lw != w {
            flags |= FLAG_ACCEL_LIMITED;
            self.counters.accel_limited += 1;
        }
        self.last = SafeCommand { v: lv, w: lw, flags };
        self.last
    }
}
