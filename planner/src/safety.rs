//! The safety governor: the last stage between the policy and the base. Every cycle it turns the
//! policy's [`VelocityCommand`] into a [`SafeCommand`]:
//!
//! 1. non-finite `v` or `w` (NaN, ±inf) is rejected: the target becomes zero, counted, flagged;
//! 2. `v` is clamped to `[v_min, v_max]`, `w` to `[-w_max, w_max]`, and the change from the previous
//!    output is limited to `a_max * dt` and `alpha_max * dt`;
//! 3. a protective field along the path the command drives: the robot's footprint disc, grown by
//!    the sensing margin (radius `footprint_radius_m + margin_m`), swept along the arc of the
//!    command's curvature `w / v`. The free distance is the arc length the grown disc travels
//!    before it first touches a LiDAR return. The output speed is the fastest whose stopping
//!    distance `v * reaction_time_s + v^2 / (2 a_max)` fits in it (speed and separation
//!    monitoring: the protective field grows with speed, as the speed-switched fields of
//!    industrial mobile robots do, and follows the steering, as their curve fields do). When it
//!    slows it keeps the yaw rate, and checks the arc the slowed output drives;
//!    - when no forward speed fits (something within the margin of the footprint on that arc),
//!      the target speed becomes zero; the yaw rate too, unless `turn_when_blocked` lets a round
//!      robot turn on the spot (it sweeps no new floor);
//!    - a robot already closer than the margin to a return may still drive along an arc that
//!      takes it away from it (the return lies behind the footprint's centre), never towards it;
//! 4. the speed never drops by more than `a_max * dt` a cycle, so the stop ramps down at `a_max`,
//!    the deceleration the stopping distance assumes. Only when something appeared inside the
//!    stopping distance (a person stepping in) can the output exceed what the free distance
//!    allows; it then brakes at `a_max` (flagged as an obstacle stop).
//!
//! The output is always finite, within the limits and within the acceleration bound, and its
//! stopping distance never exceeds the free distance along its own arc unless it is braking at
//! `a_max` already (proptests over random command sequences and scans check both). Reverse
//! motion is not covered by the forward field: keep `v_min` small (default -0.2 m/s, 0 onboard).
//! Missing scan: with `require_scan` (default) the governor stops. Fixed-size, `#[repr(C)]`,
//! `Copy` types; the field's points are a buffer sized at construction; deterministic.
//!
//! # Where the numbers come from
//!
//! [`SafetyConfig::for_robot`] derives every field parameter from a [`RobotSafetySpec`] (footprint,
//! cycle, latency, braking deceleration, LiDAR noise and beam spacing) with the rule next to each
//! line: nothing in the field is a free margin. The policy's clearance shield keeps the same
//! 0.05 m, so a shielded policy and the governor agree on what is too close.

use sang_runtime::message::MAX_BEAMS;
use thiserror::Error;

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

/// The robot facts the governor is sized from ([`SafetyConfig::for_robot`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotSafetySpec {
    /// Control period, s.
    pub cycle_s: f32,
    /// Worst-case delay from a scan's instant to the base acting on the command computed from it,
    /// beyond the period itself, s (0 in lockstep; the executor's input deadlines in real time).
    pub latency_s: f32,
    /// Radius of the smallest circle about the robot's centre that holds its whole footprint, m.
    pub footprint_radius_m: f32,
    /// Deceleration the base is commanded to brake at, m/s^2 (at most what the drives guarantee).
    pub brake_decel_mps2: f32,
    /// LiDAR range noise, one standard deviation, m.
    pub range_sigma_m: f32,
    /// Angle between LiDAR beams, rad.
    pub beam_step_rad: f32,
    /// Largest forward speed, m/s.
    pub v_max: f32,
    /// Largest |yaw rate|, rad/s.
    pub w_max: f32,
    /// Largest |angular acceleration|, rad/s^2.
    pub alpha_max: f32,
}

impl RobotSafetySpec {
    /// The simulated robot (`sang_drivers`): a round 0.25 m body at 10 Hz on the lockstep executor;
    /// the CiA 402 drives' profile deceleration is about 3 m/s^2 at the wheel
    /// (`SimDriveConfig::max_accel`), of which the governor commands half (a factor of 2 for floor
    /// grip and payload); the LiDAR is the simulated 0.25-degree scanner with 0.01 m range noise
    /// (`LidarConfig`); 1 m/s and the SANG robot's turn limits.
    pub const SIMULATED: Self = Self {
        cycle_s: 0.1,
        latency_s: 0.0,
        footprint_radius_m: 0.25,
        brake_decel_mps2: 1.5,
        range_sigma_m: 0.01,
        beam_step_rad: 0.25 * core::f32::consts::PI / 180.0,
        v_max: 1.0,
        w_max: core::f32::consts::FRAC_PI_3,
        alpha_max: 3.0,
    };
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
    /// Largest |linear acceleration|, m/s^2; also the braking deceleration the stopping distance
    /// assumes.
    pub a_max: f32,
    /// Largest |angular acceleration|, rad/s^2.
    pub alpha_max: f32,
    /// Radius of the circle about the robot's centre that holds its footprint, m.
    pub footprint_radius_m: f32,
    /// Distance kept between the footprint and any return, m: what the LiDAR may misread.
    pub margin_m: f32,
    /// Time the robot keeps its speed before braking begins, s: the period a command acts for
    /// plus the latency from scan to base.
    pub reaction_time_s: f32,
    /// LiDAR position ahead of the robot centre, m.
    pub lidar_offset_x: f32,
    /// Stop when no scan is given.
    pub require_scan: bool,
    /// With no forward speed allowed, keep the commanded yaw rate (turn on the spot) instead of
    /// stopping the turn too. Only for a round robot, whose footprint a turn in place does not move.
    pub turn_when_blocked: bool,
    /// With an obstacle in the field, slow to the speed whose stopping distance fits rather than
    /// stop, as long as some forward speed fits.
    pub slow_to_free_distance: bool,
}

impl Default for SafetyConfig {
    /// [`RobotSafetySpec::SIMULATED`] through [`SafetyConfig::for_robot`], with `v_min = -0.2`,
    /// `w_max = 1.5` and without turning when blocked.
    fn default() -> Self {
        Self {
            v_min: -0.2,
            w_max: 1.5,
            turn_when_blocked: false,
            ..Self::for_robot(&RobotSafetySpec::SIMULATED)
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

/// Curvatures below this (turn radius over 1 km) are driven as straight lines: over the few
/// metres a stopping distance spans, the arc departs from the line by under 5 mm.
const STRAIGHT_CURVATURE: f64 = 1e-3;

impl SafetyConfig {
    /// The governor for `robot`, every field parameter derived from it:
    /// - `reaction_time_s = cycle_s + latency_s`: a command acts for a whole period before the
    ///   next scan can change it, and reaches the base `latency_s` after its scan;
    /// - `a_max = brake_decel_mps2`: the governor brakes at the deceleration it assumes;
    /// - `margin_m = 3 range_sigma_m + reach * beam_step_rad / 2`, rounded up to the centimetre:
    ///   a return may read up to three standard deviations long, and a surface may lie half a beam
    ///   gap beside the nearest beam at the farthest point the field reaches at full speed
    ///   (`reach` = footprint + stopping distance at `v_max` + the range noise term);
    /// - `footprint_radius_m` as given; `dt`, `v_max`, `w_max`, `alpha_max` from the robot;
    ///   `v_min = 0` (the LiDAR looks ahead only) and `turn_when_blocked` (a round body).
    pub fn for_robot(robot: &RobotSafetySpec) -> Self {
        let reaction_time_s = robot.cycle_s + robot.latency_s;
        let a = robot.brake_decel_mps2;
        let stop_at_vmax = robot.v_max * reaction_time_s + robot.v_max * robot.v_max / (2.0 * a);
        let noise = 3.0 * robot.range_sigma_m;
        let reach = robot.footprint_radius_m + stop_at_vmax + noise;
        let margin_m = ((noise + 0.5 * reach * robot.beam_step_rad) * 100.0).ceil() / 100.0;
        Self {
            dt: robot.cycle_s,
            v_max: robot.v_max,
            v_min: 0.0,
            w_max: robot.w_max,
            a_max: a,
            alpha_max: robot.alpha_max,
            footprint_radius_m: robot.footprint_radius_m,
            margin_m,
            reaction_time_s,
            lidar_offset_x: 0.0,
            require_scan: true,
            turn_when_blocked: true,
            slow_to_free_distance: true,
        }
    }

    /// Checks the configuration.
    pub fn validate(&self) -> Result<(), SafetyConfigError> {
        for (name, value) in [
            ("dt", self.dt),
            ("v_max", self.v_max),
            ("w_max", self.w_max),
            ("a_max", self.a_max),
            ("alpha_max", self.alpha_max),
            ("footprint_radius_m", self.footprint_radius_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(SafetyConfigError::NotPositive { name, value });
            }
        }
        for (name, value) in [("margin_m", self.margin_m), ("reaction_time_s", self.reaction_time_s)] {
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

    /// Radius of the swept disc: footprint plus margin, m.
    pub fn field_radius(&self) -> f32 {
        self.footprint_radius_m + self.margin_m
    }

    /// Distance the robot covers from speed `v` until it stands, m: `reaction_time_s` at `v`,
    /// then braking at `a_max`.
    pub fn stopping_distance(&self, v: f32) -> f32 {
        let v = v.max(0.0);
        v * self.reaction_time_s + v * v / (2.0 * self.a_max)
    }

    /// The fastest forward speed whose stopping distance fits in `free` metres (the positive root
    /// of `stopping_distance(v) = free`); 0 when `free` is not positive (or NaN).
    pub fn speed_for_free_distance(&self, free: f32) -> f32 {
        if free.is_nan() || free <= 0.0 {
            return 0.0;
        }
        if free.is_infinite() {
            return f32::INFINITY;
        }
        let t = self.reaction_time_s;
        (self.a_max * (-t + (t * t + 2.0 * free / self.a_max).sqrt())).max(0.0)
    }

    /// Farthest a return can matter to the field, from the robot centre, m.
    fn reach(&self) -> f32 {
        self.field_radius() + self.stopping_distance(self.v_max) + self.a_max * self.dt * self.dt
    }

    /// The returns of `scan` that can matter to the field, as points in the robot's frame (robot
    /// centre, +x forward), written into `points`; returns how many, and how many beams were
    /// no-returns (non-finite range or angle, or below `range_min`).
    pub fn field_points(&self, scan: &ScanInput, points: &mut [[f32; 2]]) -> (usize, u64) {
        let reach = self.reach();
        let mut n = 0;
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
            let p = [self.lidar_offset_x + r * a.cos(), r * a.sin()];
            if p[0].hypot(p[1]) <= reach && n < points.len() {
                points[n] = p;
                n += 1;
            }
        }
        (n, invalid)
    }

    /// The free distance along the arc of `(v, w)`: the arc length the field's disc travels
    /// from the robot's pose before it first touches one of `points` (infinite when none is on
    /// the way; 0 when one already lies within the disc ahead of the centre). `v <= 0` moves the
    /// footprint nowhere the forward field covers: infinite.
    pub fn free_distance(&self, points: &[[f32; 2]], v: f32, w: f32) -> f32 {
        if !(v > 0.0 && w.is_finite()) {
            return f32::INFINITY;
        }
        let radius = f64::from(self.field_radius());
        let kappa = f64::from(w) / f64::from(v);
        let mut free = f64::INFINITY;
        for &[px, py] in points {
            let (px, py) = (f64::from(px), f64::from(py));
            free = free.min(arc_contact(px, py, kappa, radius));
        }
        free as f32
    }
}

/// Arc length along the path of curvature `kappa` (from the origin, heading +x; positive turns
/// left) at which a disc of `radius` centred on the path first touches the point `(px, py)`;
/// infinite when it never does (or the point lies behind and within the disc already).
fn arc_contact(px: f64, py: f64, kappa: f64, radius: f64) -> f64 {
    let r2 = radius * radius;
    if px * px + py * py < r2 {
        // Already within the margin: moving is allowed only away from it (it lies behind).
        return if px > 0.0 { 0.0 } else { f64::INFINITY };
    }
    if kappa.abs() < STRAIGHT_CURVATURE {
        if py.abs() >= radius {
            return f64::INFINITY;
        }
        let x = px - (r2 - py * py).sqrt();
        return if x >= 0.0 { x } else { f64::INFINITY };
    }
    // Mirror a right turn into a left one; the path is then the circle of radius `rho` about
    // (0, rho), run counter-clockwise from the angle -pi/2.
    let rho = 1.0 / kappa.abs();
    let py = if kappa > 0.0 { py } else { -py };
    let (qx, qy) = (px, py - rho);
    let d = qx.hypot(qy);
    if (d - rho).abs() >= radius || d == 0.0 {
        return f64::INFINITY;
    }
    let tau = core::f64::consts::TAU;
    let ahead = (qy.atan2(qx) + core::f64::consts::FRAC_PI_2).rem_euclid(tau);
    let half = ((rho * rho + d * d - r2) / (2.0 * rho * d)).clamp(-1.0, 1.0).acos();
    // The point is outside the disc now, so the window of contact `ahead +- half` excludes 0.
    let first = ahead - half;
    if first >= 0.0 {
        rho * first
    } else {
        f64::INFINITY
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

/// The protective field of one scan: the returns that can matter, in the robot's frame, held in
/// a buffer sized at construction, so that the governor and the policy's shield can ask about
/// many arcs for one reading of the scan.
#[derive(Debug, Clone)]
pub struct ProtectiveField {
    cfg: SafetyConfig,
    points: Box<[[f32; 2]; MAX_BEAMS]>,
    len: usize,
}

impl ProtectiveField {
    /// An empty field for `cfg`.
    pub fn new(cfg: SafetyConfig) -> Self {
        Self { cfg, points: Box::new([[0.0; 2]; MAX_BEAMS]), len: 0 }
    }

    /// Reads `scan`'s returns; returns how many beams were no-returns.
    pub fn load(&mut self, scan: &ScanInput) -> u64 {
        let (n, invalid) = self.cfg.field_points(scan, &mut self.points[..]);
        self.len = n;
        invalid
    }

    /// The free distance along the arc of `(v, w)` ([`SafetyConfig::free_distance`]).
    pub fn free(&self, v: f32, w: f32) -> f32 {
        self.cfg.free_distance(&self.points[..self.len], v, w)
    }

    /// Whether the field leaves no forward speed for `(v, w)` with `v > 0`: the governor would
    /// stop its forward motion.
    pub fn blocks(&self, v: f32, w: f32) -> bool {
        v > 0.0 && self.cfg.speed_for_free_distance(self.free(v, w)) <= 0.0
    }
}

/// The safety governor stage.
#[derive(Debug, Clone)]
pub struct SafetyGovernor {
    cfg: SafetyConfig,
    last: SafeCommand,
    counters: SafetyCounters,
    field: ProtectiveField,
}

impl SafetyGovernor {
    /// Builds the governor, at rest.
    pub fn new(cfg: SafetyConfig) -> Result<Self, SafetyConfigError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            last: SafeCommand::default(),
            counters: SafetyCounters::default(),
            field: ProtectiveField::new(cfg),
        })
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

    /// The field of the scan processed last.
    pub fn field(&self) -> &ProtectiveField {
        &self.field
    }

    /// One cycle: the command of this cycle (`None`: none arrived, which stops) and the latest scan.
    pub fn process(&mut self, cmd: Option<VelocityCommand>, scan: Option<&ScanInput>) -> SafeCommand {
        let c = self.cfg;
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
        match scan {
            Some(s) => self.counters.invalid_beams += self.field.load(s),
            None if c.require_scan => {
                flags |= FLAG_NO_SCAN;
                self.counters.no_scan += 1;
                (v, w) = (0.0, 0.0);
            }
            None => {}
        }

        // The acceleration bound first, so that the field checks the arc actually driven.
        let (dv, dw) = (c.a_max * c.dt, c.alpha_max * c.dt);
        let (last_v, last_w) = (self.last.v, self.last.w);
        let ramp_v = |x: f32| x.clamp(last_v - dv, last_v + dv).clamp(c.v_min, c.v_max);
        let ramp_w = |x: f32| x.clamp(last_w - dw, last_w + dw).clamp(-c.w_max, c.w_max);
        let (mut lv, mut lw) = (ramp_v(v), ramp_w(w));
        if lv != v || lw != w {
            flags |= FLAG_ACCEL_LIMITED;
            self.counters.accel_limited += 1;
        }

        if scan.is_some() && lv > 0.0 {
            // Slow until the stopping distance fits the free distance along the arc the output
            // drives. The yaw rate is kept (a policy turning away from someone keeps turning), so
            // a slower output bends the arc: each pass checks the new one, and what three passes
            // do not settle brakes at a_max below.
            let floor = (last_v - dv).max(0.0);
            let mut limited = false;
            for _ in 0..3 {
                let allowed = c.speed_for_free_distance(self.field.free(lv, lw));
                if lv <= allowed {
                    break;
                }
                limited = true;
                let target = if c.slow_to_free_distance { allowed } else { 0.0 };
                lv = target.max(floor);
                if lv <= 0.0 {
                    break;
                }
            }
            if limited {
                let allowed =
                    if lv > 0.0 { c.speed_for_free_distance(self.field.free(lv, lw)) } else { f32::INFINITY };
                // Something is inside the stopping distance already: brake at a_max.
                let braking = lv > allowed;
                if braking {
                    // Along the previous output's path: its free distance, less what the robot
                    // drove since, still holds the stopping distance of braking from it.
                    lw = if last_v > 0.0 { ramp_w(last_w * floor / last_v) } else { lw };
                    lv = floor;
                }
                if lv <= 0.0 || braking || !c.slow_to_free_distance {
                    flags |= FLAG_OBSTACLE;
                    self.counters.obstacle_stops += 1;
                } else {
                    flags |= FLAG_SLOWED;
                    self.counters.obstacle_slowdowns += 1;
                }
                if lv <= 0.0 && !c.turn_when_blocked {
                    lw = ramp_w(0.0);
                }
            }
        }
        self.last = SafeCommand { v: lv, w: lw, flags };
        self.last
    }
}
