//! The safety governor: non-finite rejection, limits, acceleration bound, the braking corridor, and a
//! proptest over random command sequences (NaN, inf, huge values) that the output always stays finite,
//! within limits and within the acceleration bound.

use proptest::prelude::*;
use sang_planner::safety::{
    SafeCommand, SafetyConfig, SafetyConfigError, SafetyGovernor, ScanInput, ScanTooLong, VelocityCommand,
    FLAG_ACCEL_LIMITED, FLAG_CLAMPED, FLAG_NON_FINITE, FLAG_NO_COMMAND, FLAG_NO_SCAN, FLAG_OBSTACLE,
    FLAG_SLOWED, MAX_BEAMS,
};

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
    let bad = SafetyConfig { length_margin: f32::NAN, ..SafetyConfig::default() };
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
    assert!((out.v - 0.4).abs() < EPS, "{out:?}");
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
fn corridor_grows_with_speed() {
    let cfg = SafetyConfig { front_m: 0.0, reaction_time: 0.0, ..SafetyConfig::default() };
    assert!((cfg.corridor_length(0.0) - cfg.length_margin).abs() < EPS);
    assert!((cfg.corridor_length(1.0) - (1.0 / (2.0 * cfg.a_max) + cfg.length_margin)).abs() < EPS);
    assert!((cfg.corridor_width() - 0.7).abs() < EPS);
}

#[test]
fn obstacle_in_the_braking_corridor_stops_the_robot() {
    let cfg = SafetyConfig { slow_to_free_distance: false, ..SafetyConfig::default() };
    let mut g = SafetyGovernor::new(cfg).unwrap();
    let clear = scan_with(30.0, None);
    run_to(&mut g, cmd(1.0, 0.0), &clear, 20);
    assert_eq!(g.last().v, 1.0);
    // At 1 m/s the corridor is 0.3 + 0.5 + 0.1 + 0.3 = 1.2 m long, 0.7 m wide.
    assert!((cfg.corridor_length(1.0) - 1.2).abs() < EPS);
    // Outside it: 1.5 m straight ahead, or 1 m away at 45° (y = 0.71 > 0.35).
    assert_eq!(g.process(cmd(1.0, 0.0), Some(&scan_with(30.0, Some((0.0, 1.5))))).flags & FLAG_OBSTACLE, 0);
    let side = scan_with(30.0, Some((std::f32::consts::FRAC_PI_4, 1.0)));
    assert_eq!(g.process(cmd(1.0, 0.0), Some(&side)).flags & FLAG_OBSTACLE, 0);
    // Inside: 1.1 m ahead. The robot brakes at a_max down to zero and stays there.
    let blocked = scan_with(30.0, Some((0.0, 1.1)));
    let out = g.process(cmd(1.0, 0.0), Some(&blocked));
    assert_ne!(out.flags & FLAG_OBSTACLE, 0);
    assert!((out.v - 0.9).abs() < EPS);
    let mut travelled = 0.0;
    let mut v = out.v;
    for _ in 0..20 {
        travelled += v * cfg.dt;
        v = g.process(cmd(1.0, 0.3), Some(&blocked)).v;
    }
    assert_eq!(v, 0.0);
    assert_eq!(g.last().w, 0.0, "a protective stop zeroes w too");
    assert!(travelled < 1.1 - cfg.front_m, "stopped before the obstacle: {travelled}");
    assert!(g.counters().obstacle_stops >= 20);
    // Slow enough, the same obstacle is outside the shorter corridor: creeping on is allowed.
    let mut g = SafetyGovernor::new(cfg).unwrap();
    let near = scan_with(30.0, Some((0.0, 0.75)));
    let out = run_to(&mut g, cmd(0.2, 0.0), &near, 5);
    assert_eq!(out.flags & FLAG_OBSTACLE, 0, "corridor at 0.2 m/s = {}", cfg.corridor_length(0.2));
    assert!((out.v - 0.2).abs() < EPS);
}

#[test]
fn speed_for_free_distance_inverts_the_corridor_length() {
    let cfg = SafetyConfig::default();
    for v in [0.05f32, 0.3, 0.8, 1.0] {
        assert!((cfg.speed_for_free_distance(cfg.corridor_length(v)) - v).abs() < 1e-4, "v = {v}");
    }
    assert_eq!(cfg.speed_for_free_distance(cfg.corridor_length(0.0)), 0.0);
    assert_eq!(cfg.speed_for_free_distance(0.1), 0.0);
    assert_eq!(cfg.speed_for_free_distance(f32::NAN), 0.0);
}

/// Driving at a wall `start` metres ahead at full speed request: the robot slows as the free distance
/// shrinks, never drives into the corridor at rest, and ends stopped with the obstacle flag.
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
        out = g.process(cmd(1.0, 0.0), Some(&scan_with(30.0, Some((0.0, start - travelled)))));
        if out.flags & FLAG_SLOWED != 0 {
            slowed += 1;
            // Slowed, the output's own corridor still reaches no further than the free distance (up
            // to the deceleration the ramp allows in one cycle).
            assert!(out.v <= cfg.speed_for_free_distance(start - travelled) + cfg.a_max * cfg.dt + EPS);
        }
        travelled += out.v * cfg.dt;
    }
    assert!(slowed > 5, "the robot slowed over several cycles: {slowed}");
    assert_eq!(out.v, 0.0);
    assert_ne!(out.flags & FLAG_OBSTACLE, 0);
    assert!(start - travelled > cfg.front_m, "stopped {} m short of the obstacle", start - travelled);
    assert!(
        start - travelled <= cfg.corridor_length(0.0) + 0.15,
        "crept up to the corridor at rest: {} m free",
        start - travelled
    );
    // From rest with the obstacle 1 m ahead: a request for 1 m/s puts it inside the 1.2 m corridor.
    // Without slowing the robot never moves off; slowed, it drives on at what 1 m of free space allows.
    let ahead = scan_with(30.0, Some((0.0, 1.0)));
    let mut g = SafetyGovernor::new(SafetyConfig { slow_to_free_distance: false, ..cfg }).unwrap();
    assert_eq!(run_to(&mut g, cmd(1.0, 0.0), &ahead, 20).v, 0.0);
    let mut g = SafetyGovernor::new(cfg).unwrap();
    let out = run_to(&mut g, cmd(1.0, 0.0), &ahead, 20);
    // (1e-3: the obstacle beams fan over ±0.01 rad, so the nearest return is at x = r cos(a) < 1 m.)
    assert!((out.v - cfg.speed_for_free_distance(1.0)).abs() < 1e-3 && out.v > 0.5, "v = {}", out.v);
}

#[test]
fn a_round_robot_blocked_ahead_may_turn_on_the_spot() {
    let cfg = SafetyConfig { turn_when_blocked: true, ..SafetyConfig::default() };
    let mut g = SafetyGovernor::new(cfg).unwrap();
    let blocked = scan_with(30.0, Some((0.0, 0.5)));
    let out = run_to(&mut g, cmd(1.0, 1.0), &blocked, 20);
    assert_ne!(out.flags & FLAG_OBSTACLE, 0);
    assert_eq!(out.v, 0.0, "no forward motion into the obstacle");
    assert!((out.w - 1.0).abs() < EPS, "the turn is kept: {}", out.w);
    // The turn still ramps at alpha_max and is clamped to w_max.
    let mut g = SafetyGovernor::new(cfg).unwrap();
    let first = g.process(cmd(1.0, 9.0), Some(&blocked));
    assert!((first.w - cfg.alpha_max * cfg.dt).abs() < EPS);
    assert!(run_to(&mut g, cmd(1.0, 9.0), &blocked, 20).w <= cfg.w_max);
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
