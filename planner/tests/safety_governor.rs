//! The safety governor: non-finite rejection, limits, acceleration bound, the protective field along
//! the commanded arc (checked against a brute-force sweep), and proptests: over random command
//! sequences (NaN, inf, huge values) the output always stays finite, within limits and within the
//! acceleration bound; over random scans its stopping distance never exceeds the free distance
//! along its own arc unless it brakes at a_max; driving a static world of discs by its outputs,
//! the robot never touches one.

use proptest::prelude::*;
use sang_planner::safety::{
    RobotSafetySpec, SafeCommand, SafetyConfig, SafetyConfigError, SafetyGovernor, ScanInput, ScanTooLong,
    VelocityCommand, FLAG_ACCEL_LIMITED, FLAG_CLAMPED, FLAG_NON_FINITE, FLAG_NO_COMMAND, FLAG_NO_SCAN,
    FLAG_OBSTACLE, FLAG_SLOWED,
};
use sang_runtime::message::MAX_BEAMS;

const EPS: f32 = 1e-5;

fn cmd(v: f32, w: f32) -> Option<VelocityCommand> {
    Some(VelocityCommand { v, w })
}

/// A 270° scan at 0.25° (1081 beams) with everything at `far` except beams near `angle` at `r`.
fn scan_with(far: f32, obstacle: Option<(f32, f32)>) -> ScanInput {
    let inc = 0.25f32.to_radians();
    let amin = -135f32.to_radians();
    let mut ranges = [far; MAX_BEAMS];
    if let Some((angle, r)) = obstacle {
        for (i, x) in ranges.iter_mut().enumerate() {
            if (amin + i as f32 * inc - angle).abs() < 0.01 {
                *x = r;
            }
        }
    }
    ScanInput::from_ranges(&ranges, amin, inc, 0.05).unwrap()
}

fn run_to(g: &mut SafetyGovernor, c: Option<VelocityCommand>, scan: &ScanInput, n: usize) -> SafeCommand {
    let mut out = SafeCommand::default();
    for _ in 0..n {
        out = g.process(c, Some(scan));
    }
    out
}

#[test]
fn config_is_validated() {
    assert!(SafetyGovernor::new(SafetyConfig::default()).is_ok());
    let bad = SafetyConfig { a_max: 0.0, ..SafetyConfig::default() };
    assert_eq!(
        SafetyGovernor::new(bad).unwrap_err(),
        SafetyConfigError::NotPositive { name: "a_max", value: 0.0 }
    );
    let bad = SafetyConfig { v_min: 0.1, ..SafetyConfig::default() };
    assert_eq!(SafetyGovernor::new(bad).unwrap_err(), SafetyConfigError::VMin(0.1));
    let bad = SafetyConfig { margin_m: f32::NAN, ..SafetyConfig::default() };
    assert!(SafetyGovernor::new(bad).is_err());
    assert_eq!(ScanInput::from_ranges(&[1.0; MAX_BEAMS + 1], 0.0, 0.1, 0.0), Err(ScanTooLong(MAX_BEAMS + 1)));
}

#[test]
fn non_finite_commands_become_zero_and_are_counted() {
    let mut g = SafetyGovernor::new(SafetyConfig::default()).unwrap();
    let clear = scan_with(30.0, None);
    run_to(&mut g, cmd(0.5, 0.5), &clear, 20);
    assert!((g.last().v - 0.5).abs() < EPS);
    let out = g.process(cmd(f32::NAN, 0.1), Some(&clear));
    assert_ne!(out.flags & FLAG_NON_FINITE, 0);
    // Zero target, reached at the acceleration bound.
    let cfg = SafetyConfig::default();
    assert!((out.v - (0.5 - cfg.a_max * cfg.dt)).abs() < EPS, "{out:?}");
    let out = run_to(&mut g, cmd(0.1, f32::NEG_INFINITY), &clear, 10);
    assert_eq!((out.v, out.w), (0.0, 0.0));
    assert_eq!(g.counters().non_finite, 11);
}

#[test]
fn limits_clamp_and_acceleration_ramps() {
    let cfg = SafetyConfig::default();
    let mut g = SafetyGovernor::new(cfg).unwrap();
    let clear = scan_with(30.0, None);
    let out = g.process(cmd(5.0, -9.0), Some(&clear));
    assert_ne!(out.flags & FLAG_CLAMPED, 0);
    assert_ne!(out.flags & FLAG_ACCEL_LIMITED, 0);
    assert!((out.v - cfg.a_max * cfg.dt).abs() < EPS);
    assert!((out.w + cfg.alpha_max * cfg.dt).abs() < EPS);
    let out = run_to(&mut g, cmd(5.0, -9.0), &clear, 30);
    assert_eq!((out.v, out.w), (cfg.v_max, -cfg.w_max));
    let out = run_to(&mut g, cmd(-5.0, 0.0), &clear, 30);
    assert_eq!(out.v, cfg.v_min);
}

#[test]
fn missing_command_or_scan_stops() {
    let mut g = SafetyGovernor::new(SafetyConfig::default()).unwrap();
    let clear = scan_with(30.0, None);
    run_to(&mut g, cmd(0.5, 0.0), &clear, 10);
    let out = g.process(None, Some(&clear));
    assert_ne!(out.flags & FLAG_NO_COMMAND, 0);
    assert!(out.v < 0.5);
    let out = g.process(cmd(0.5, 0.0), None);
    assert_ne!(out.flags & FLAG_NO_SCAN, 0);
    let mut g = SafetyGovernor::new(SafetyConfig { require_scan: false, ..SafetyConfig::default() }).unwrap();
    let out = g.process(cmd(0.05, 0.0), None);
    assert_eq!(out.flags, 0);
}

#[test]
fn the_field_is_derived_from_the_robot() {
    let cfg = SafetyConfig::for_robot(&RobotSafetySpec::SIMULATED);
    // One 10 Hz period of reaction, braking at 1.5 m/s^2.
    assert!((cfg.reaction_time_s - 0.1).abs() < EPS && (cfg.a_max - 1.5).abs() < EPS);
    assert!((cfg.stopping_distance(1.0) - (0.1 + 1.0 / 3.0)).abs() < EPS);
    // 3 x 0.01 m of range noise plus half a 0.25-degree gap at 0.71 m, up to the centimetre.
    assert!((cfg.margin_m - 0.04).abs() < EPS, "{}", cfg.margin_m);
    assert!((cfg.field_radius() - 0.29).abs() < EPS);
    assert_eq!((cfg.v_min, cfg.turn_when_blocked), (0.0, true));
    // Noisier ranges or a slower brake need more room.
    let noisy =
        SafetyConfig::for_robot(&RobotSafetySpec { range_sigma_m: 0.03, ..RobotSafetySpec::SIMULATED });
    assert!(noisy.margin_m > cfg.margin_m + 0.05);
    let slow =
        SafetyConfig::for_robot(&RobotSafetySpec { brake_decel_mps2: 0.5, ..RobotSafetySpec::SIMULATED });
    assert!(slow.stopping_distance(1.0) > cfg.stopping_distance(1.0) + 0.5);
}

#[test]
fn speed_for_free_distance_inverts_the_stopping_distance() {
    let cfg = SafetyConfig::default();
    for v in [0.05f32, 0.3, 0.8, 1.0] {
        assert!((cfg.speed_for_free_distance(cfg.stopping_distance(v)) - v).abs() < 1e-4, "v = {v}");
    }
    assert_eq!(cfg.speed_for_free_distance(0.0), 0.0);
    assert_eq!(cfg.speed_for_free_distance(-0.1), 0.0);
    assert_eq!(cfg.speed_for_free_distance(f32::NAN), 0.0);
}

/// Where the disc of `radius` moving along the arc of curvature `kappa` first touches `p`, found
/// by stepping 0.5 mm at a time (the independent reference for the closed form).
fn brute_contact(p: [f32; 2], kappa: f64, radius: f64, max_s: f64) -> f64 {
    let (px, py) = (f64::from(p[0]), f64::from(p[1]));
    let mut s = 0.0;
    while s <= max_s {
        let (x, y) = if kappa.abs() < 1e-9 {
            (s, 0.0)
        } else {
            ((kappa * s).sin() / kappa, (1.0 - (kappa * s).cos()) / kappa)
        };
        if (px - x).hypot(py - y) <= radius {
            return s;
        }
        s += 5e-4;
    }
    f64::INFINITY
}

#[test]
fn free_distance_follows_the_arc() {
    let cfg = SafetyConfig::default();
    let r = cfg.field_radius();
    // Straight: a point dead ahead, one off-centre, one just beside the swept band.
    assert!((cfg.free_distance(&[[1.0, 0.0]], 0.5, 0.0) - (1.0 - r)).abs() < 1e-5);
    let off = cfg.free_distance(&[[1.0, 0.2]], 0.5, 0.0);
    assert!((off - (1.0 - (r * r - 0.04).sqrt())).abs() < 1e-5, "{off}");
    assert!(cfg.free_distance(&[[1.0, r + 0.01]], 0.5, 0.0).is_infinite());
    // A point on a 1 m left turn's path 90 degrees round, and the same point seen turning right.
    let on_arc = cfg.free_distance(&[[1.0, 1.0]], 0.5, 0.5);
    let half = ((2.0 - r * r) / 2.0).acos();
    assert!((on_arc - (std::f32::consts::FRAC_PI_2 - half)).abs() < 1e-4, "{on_arc}");
    assert!(cfg.free_distance(&[[1.0, 1.0]], 0.5, -0.5).is_infinite());
    // Turning left away from someone straight ahead clears them; driving on does not.
    let ahead = [[0.7f32, 0.0]];
    assert!(cfg.free_distance(&ahead, 0.3, 1.0).is_infinite());
    assert!(cfg.free_distance(&ahead, 0.3, 0.0) < 0.5);
    // Within the margin already: forward into it is blocked, moving off a point behind is not.
    assert_eq!(cfg.free_distance(&[[0.2, 0.1]], 0.5, 0.0), 0.0);
    assert!(cfg.free_distance(&[[-0.1, 0.2]], 0.5, 0.0).is_infinite());
    // Turning on the spot or standing moves the footprint nowhere.
    assert!(cfg.free_distance(&[[0.2, 0.0]], 0.0, 1.0).is_infinite());
}

/// Driving at a wall `start` metres ahead at full speed request: the robot slows as the free distance
/// shrinks, never drives into the margin, and ends stopped with the obstacle flag.
#[test]
fn approaching_an_obstacle_slows_then_stops_short_of_it() {
    let cfg = SafetyConfig::default();
    let mut g = SafetyGovernor::new(cfg).unwrap();
    let clear = scan_with(30.0, None);
    run_to(&mut g, cmd(1.0, 0.0), &clear, 20);
    let start = 2.5f32;
    let mut travelled = 0.0f32;
    let mut slowed = 0;
    let mut out = g.last();
    for _ in 0..100 {
        let free = start - travelled - cfg.field_radius();
        out = g.process(cmd(1.0, 0.0), Some(&scan_with(30.0, Some((0.0, start - travelled)))));
        if out.flags & FLAG_SLOWED != 0 {
            slowed += 1;
            assert!(cfg.stopping_distance(out.v) <= free + 1e-3, "v {} with {free} m free", out.v);
        }
        travelled += out.v * cfg.dt;
    }
    assert!(slowed > 5, "the robot slowed over several cycles: {slowed}");
    assert_eq!(out.v, 0.0);
    assert_ne!(out.flags & FLAG_OBSTACLE, 0);
    let gap = start - travelled;
    assert!(gap >= cfg.field_radius() - 1e-3, "drove into the margin: {gap} m left");
    assert!(gap <= cfg.field_radius() + 0.05, "stopped {gap} m short, well before the margin");
}

#[test]
fn obstacle_within_the_stopping_distance_brakes_at_a_max() {
    let cfg = SafetyConfig::default();
    let mut g = SafetyGovernor::new(cfg).unwrap();
    run_to(&mut g, cmd(1.0, 0.0), &scan_with(30.0, None), 20);
    assert_eq!(g.last().v, 1.0);
    // Someone steps in 0.55 m ahead: the stopping distance from 1 m/s is 0.43 m, the free one 0.26 m.
    let blocked = scan_with(30.0, Some((0.0, 0.55)));
    let out = g.process(cmd(1.0, 0.0), Some(&blocked));
    assert_ne!(out.flags & FLAG_OBSTACLE, 0);
    assert!((out.v - (1.0 - cfg.a_max * cfg.dt)).abs() < EPS, "{out:?}");
    // Asked to drive on, it comes to a stop short of the return, and then stays.
    let mut travelled = 0.0;
    let mut v = out.v;
    for _ in 0..20 {
        travelled += v * cfg.dt;
        v = g.process(cmd(1.0, 0.0), Some(&scan_with(30.0, Some((0.0, 0.55 - travelled))))).v;
    }
    assert_eq!(v, 0.0);
    assert!(0.55 - travelled >= cfg.footprint_radius_m, "touched it: {} m left", 0.55 - travelled);
    assert!(g.counters().obstacle_stops >= 10);
}

#[test]
fn a_robot_blocked_ahead_turns_on_the_spot_only_when_allowed() {
    for turn in [true, false] {
        let cfg = SafetyConfig { turn_when_blocked: turn, ..SafetyConfig::default() };
        let mut g = SafetyGovernor::new(cfg).unwrap();
        let blocked = scan_with(30.0, Some((0.0, 0.28)));
        let out = run_to(&mut g, cmd(1.0, 0.0), &blocked, 20);
        assert_ne!(out.flags & FLAG_OBSTACLE, 0);
        assert_eq!(out.v, 0.0, "no forward motion into the obstacle");
        let out = run_to(&mut g, cmd(0.0, 1.0), &blocked, 20);
        assert!((out.w - 1.0).abs() < EPS, "a plain turn on the spot always passes: {out:?}");
        let out = run_to(&mut g, cmd(1.0, 1.0), &blocked, 20);
        // Asked to arc left at 1 m/s: the obstacle is on the arc's start, no forward speed.
        assert_eq!(out.v, 0.0);
        assert_eq!(out.w != 0.0, turn, "{out:?}");
    }
}

#[test]
fn no_return_beams_are_ignored_and_counted() {
    let mut g = SafetyGovernor::new(SafetyConfig::default()).unwrap();
    let mut ranges = [f32::NAN; 100];
    ranges[10] = f32::INFINITY;
    ranges[20] = 0.0;
    ranges[30] = 0.01; // below range_min
    let s = ScanInput::from_ranges(&ranges, -0.5, 0.01, 0.05).unwrap();
    let out = g.process(cmd(0.3, 0.0), Some(&s));
    assert_eq!(out.flags & FLAG_OBSTACLE, 0);
    assert_eq!(g.counters().invalid_beams, 100);
}

/// A 240-degree scan at 0.25 degrees of a world of discs, seen from `pose` (x, y, heading).
fn scan_of(discs: &[([f32; 2], f32)], pose: [f32; 3]) -> ScanInput {
    let inc = 0.25f32.to_radians();
    let amin = -120f32.to_radians();
    let n = 961;
    let mut ranges = [f32::INFINITY; 961];
    for (i, out) in ranges.iter_mut().enumerate().take(n) {
        let a = pose[2] + amin + i as f32 * inc;
        let d = [a.cos(), a.sin()];
        for &(c, r) in discs {
            let (ox, oy) = (c[0] - pose[0], c[1] - pose[1]);
            let along = ox * d[0] + oy * d[1];
            let across2 = ox * ox + oy * oy - along * along;
            if along > 0.0 && across2 <= r * r {
                *out = out.min(along - (r * r - across2).sqrt());
            }
        }
    }
    ScanInput::from_ranges(&ranges, amin, inc, 0.05).unwrap()
}

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -3.0f32..3.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => Just(f32::MAX),
        1 => Just(-f32::MAX),
        1 => any::<f32>(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn output_is_always_finite_within_limits_and_acceleration_bound(
        seq in proptest::collection::vec((proptest::option::weighted(0.9, (any_f32(), any_f32())), 0u8..4, 0.0f32..3.0), 1..200),
    ) {
        let cfg = SafetyConfig::default();
        let mut g = SafetyGovernor::new(cfg).unwrap();
        let clear = scan_with(30.0, None);
        let mut prev = SafeCommand::default();
        for (c, scan_kind, r) in seq {
            let obstacle = scan_with(30.0, Some((0.0, r.max(0.06))));
            let scan = match scan_kind { 0 => None, 1 => Some(&obstacle), _ => Some(&clear) };
            let out = g.process(c.map(|(v, w)| VelocityCommand { v, w }), scan);
            prop_assert!(out.v.is_finite() && out.w.is_finite(), "{out:?}");
            prop_assert!(out.v <= cfg.v_max && out.v >= cfg.v_min, "{out:?}");
            prop_assert!(out.w.abs() <= cfg.w_max, "{out:?}");
            prop_assert!((out.v - prev.v).abs() <= cfg.a_max * cfg.dt + EPS, "{prev:?} -> {out:?}");
            prop_assert!((out.w - prev.w).abs() <= cfg.alpha_max * cfg.dt + EPS, "{prev:?} -> {out:?}");
            if scan_kind == 0 || c.is_none_or(|(v, w)| !(v.is_finite() && w.is_finite())) {
                prop_assert!(out.v.abs() <= prev.v.abs() + EPS, "a stop never speeds up");
            }
            prev = out;
        }
    }
}

fn disc_world() -> impl Strategy<Value = Vec<([f32; 2], f32)>> {
    proptest::collection::vec(((0.3f32..4.0, -2.0f32..2.0), prop_oneof![Just(0.25f32), 0.03f32..0.4]), 1..12)
        .prop_map(|v| v.into_iter().map(|((x, y), r)| ([x, y], r)).collect())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn closed_form_contact_matches_a_brute_force_sweep(
        px in -1.5f32..2.5, py in -2.0f32..2.0, v in 0.05f32..1.0, w in -1.5f32..1.5,
    ) {
        let cfg = SafetyConfig::default();
        let radius = f64::from(cfg.field_radius());
        prop_assume!(f64::from(px).hypot(f64::from(py)) > radius + 1e-3);
        let kappa = f64::from(w) / f64::from(v);
        let ours = f64::from(cfg.free_distance(&[[px, py]], v, w));
        // A left or right turn of radius rho runs round once in 2 pi rho; the sweep covers it.
        let max_s = if kappa.abs() < 1e-3 { 10.0 } else { (std::f64::consts::TAU / kappa.abs()).min(10.0) };
        let brute = brute_contact([px, py], if kappa.abs() < 1e-3 { 0.0 } else { kappa }, radius, max_s);
        if brute.is_finite() && brute < max_s - 0.01 {
            prop_assert!((ours - brute).abs() < 2e-3, "ours {ours}, brute force {brute}");
        } else {
            prop_assert!(ours > max_s - 0.02 || ours.is_infinite(), "ours {ours}, brute force none");
        }
    }

    /// The property: over random scans and commands, the output never drives at a speed
    /// whose stopping distance exceeds the free distance along its arc, unless it is braking at
    /// `a_max` from the previous output already; and driving a static world by its outputs the
    /// robot never touches anything it started clear of.
    #[test]
    fn never_faster_than_the_free_distance_allows_and_never_into_a_static_obstacle(
        world in disc_world(),
        seq in proptest::collection::vec((0.0f32..1.5, -2.0f32..2.0), 20..120),
    ) {
        let cfg = SafetyConfig::for_robot(&RobotSafetySpec::SIMULATED);
        // Start clear of the margin: drop discs that already overlap it.
        let world: Vec<_> = world.into_iter()
            .filter(|(c, r)| c[0].hypot(c[1]) > r + cfg.field_radius() + 0.01)
            .collect();
        let mut g = SafetyGovernor::new(cfg).unwrap();
        let mut pose = [0.0f32, 0.0, 0.0];
        let mut prev = SafeCommand::default();
        let mut closest = f32::INFINITY;
        for (v, w) in seq {
            let scan = scan_of(&world, pose);
            let out = g.process(cmd(v, w), Some(&scan));
            let braking = (out.v - (prev.v - cfg.a_max * cfg.dt).max(0.0)).abs() < EPS;
            if out.v > 0.0 && !braking {
                let free = g.field().free(out.v, out.w);
                prop_assert!(cfg.stopping_distance(out.v) <= free + 1e-4,
                    "{prev:?} -> {out:?}: stops in {} m, {free} m free", cfg.stopping_distance(out.v));
            }
            // The exact unicycle for one period, as the simulator moves the robot.
            let (x, y, th) = (pose[0], pose[1], pose[2]);
            pose = if out.w.abs() < 1e-6 {
                [x + out.v * cfg.dt * th.cos(), y + out.v * cfg.dt * th.sin(), th]
            } else {
                let th1 = th + out.w * cfg.dt;
                let k = out.v / out.w;
                [x + k * (th1.sin() - th.sin()), y - k * (th1.cos() - th.cos()), th1]
            };
            for (c, r) in &world {
                closest = closest.min((c[0] - pose[0]).hypot(c[1] - pose[1]) - r);
            }
            prev = out;
        }
        prop_assert!(closest >= cfg.footprint_radius_m, "the footprint touched a disc: {closest} m");
    }
}
