//! Recorded tracks: validation, 10 Hz interpolation; ORCA humans: avoidance and return.

use core::f32::consts::PI;
use std::sync::Arc;

use sang_drivers::sim::crowd::RobotAgent;
use sang_drivers::sim::{
    Crowd, CrowdParams, CrowdRecording, CrowdTracks, HumanMode, RecordedFrame, SimError, TrackSample, World,
};
use sang_perception::{Frame, Grouping, Person};
use sang_planner::observation::HUMAN_RADIUS_M;

fn frame(t: f64, people: &[Person], labels: &[usize]) -> RecordedFrame {
    RecordedFrame {
        t,
        people: Frame::from_people(t, people).unwrap(),
        grouping: Grouping::from_labels(labels).unwrap(),
    }
}

/// SALSA-like: annotations every 3 s; person 7 walks, 8 and 9 stand and talk, 10 appears late.
fn salsa_like() -> CrowdRecording {
    CrowdRecording {
        name: "test".into(),
        frames: vec![
            frame(
                0.0,
                &[Person::new(7, 0.0, 0.0, 0.0), Person::new(8, 5.0, 5.0, 0.0), Person::new(9, 6.0, 5.0, PI)],
                &[0, 1, 1],
            ),
            frame(
                3.0,
                &[
                    Person::new(9, 6.0, 5.0, PI),
                    Person::new(7, 3.0, 1.5, 3.0),
                    Person::new(8, 5.0, 5.0, 0.0),
                    Person::new(10, 1.0, 1.0, 0.0),
                ],
                &[0, 1, 0, 2],
            ),
            frame(6.0, &[Person::new(7, 3.0, 1.5, -3.0), Person::new(10, 1.0, 1.0, 0.0)], &[0, 1]),
        ],
    }
}

#[test]
fn tracks_interpolate_the_3_s_annotations_to_10_hz() {
    let tracks = CrowdTracks::from_recording(&salsa_like()).unwrap();
    assert_eq!(tracks.track_count(), 4);
    assert_eq!((tracks.id(0), tracks.id(1), tracks.id(2), tracks.id(3)), (7, 8, 9, 10));
    assert_eq!(tracks.bbox(), [0.0, 0.0, 6.0, 5.0]);
    let mut s = TrackSample::default();
    // Every 10 Hz instant of the first interval: linear in position.
    for k in 0..30 {
        let t = k as f64 * 0.1;
        tracks.sample_at(t, &mut s);
        let a = (t / 3.0) as f32;
        assert!((s.x[0] - 3.0 * a).abs() < 1e-5 && (s.y[0] - 1.5 * a).abs() < 1e-5, "t {t}");
        assert!(s.is_present(0) && s.is_present(1) && s.is_present(2));
        // Person 10 only exists from t = 3 on.
        assert!(!s.is_present(3));
        // Group labels from the earlier key frame: 8 and 9 together.
        assert_eq!(s.label[1], s.label[2]);
        assert_ne!(s.label[0], s.label[1]);
    }
    // Orientation: 0 -> 3 rad along the shorter arc; 3 -> -3 rad crosses pi (not through 0).
    tracks.sample_at(1.5, &mut s);
    assert!((s.theta[0] - 1.5).abs() < 1e-5);
    tracks.sample_at(4.5, &mut s);
    assert!(s.theta[0].abs() > 3.0, "went the long way round: {}", s.theta[0]);
    // Between 3 s and 6 s persons 8 and 9 are gone (absent at 6 s), 10 is present.
    assert!(!s.is_present(1) && !s.is_present(2) && s.is_present(3));
    // Exactly on a key frame: that frame; before the first / after the last: held.
    tracks.sample_at(3.0, &mut s);
    assert!(s.is_present(1) && s.is_present(3) && (s.x[0] - 3.0).abs() < 1e-6);
    tracks.sample_at(-5.0, &mut s);
    assert_eq!((s.x[0], s.y[0]), (0.0, 0.0));
    tracks.sample_at(100.0, &mut s);
    assert_eq!((s.x[0], s.y[0]), (3.0, 1.5));
    tracks.sample_at(f64::NAN, &mut s);
    assert_eq!((s.x[0], s.y[0]), (0.0, 0.0));
}

#[test]
fn bad_recordings_get_typed_errors() {
    assert_eq!(CrowdTracks::from_recording(&CrowdRecording::default()), Err(SimError::EmptyRecording));
    let mut rec = salsa_like();
    rec.frames[1].t = 0.0;
    assert!(matches!(CrowdTracks::from_recording(&rec), Err(SimError::FrameTime { index: 1, .. })));
    let mut rec = salsa_like();
    rec.frames[2] = frame(6.0, &[Person::new(7, f32::NAN, 0.0, 0.0)], &[0]);
    assert_eq!(CrowdTracks::from_recording(&rec), Err(SimError::NonFinite { index: 2, id: 7 }));
    let mut rec = salsa_like();
    rec.frames[0] = frame(0.0, &[Person::new(7, 0.0, 0.0, 0.0), Person::new(7, 1.0, 0.0, 0.0)], &[0, 1]);
    assert_eq!(CrowdTracks::from_recording(&rec), Err(SimError::DuplicateId { index: 0, id: 7 }));
    let mut rec = salsa_like();
    rec.frames[0].grouping = Grouping::singletons(2).unwrap();
    assert!(matches!(CrowdTracks::from_recording(&rec), Err(SimError::GroupingMismatch { index: 0, .. })));
    let many: Vec<RecordedFrame> =
        (0..70).map(|k| frame(k as f64, &[Person::new(k as u32, 0.0, 0.0, 0.0)], &[0])).collect();
    assert!(matches!(
        CrowdTracks::from_recording(&CrowdRecording { name: "x".into(), frames: many }),
        Err(SimError::TooManyTracks { .. })
    ));
}

fn crossing_recording(y: f32) -> CrowdRecording {
    // One person walking from (-3, y) to (3, y) at 1 m/s, then standing.
    CrowdRecording {
        name: "cross".into(),
        frames: vec![
            frame(0.0, &[Person::new(1, -3.0, y, 0.0)], &[0]),
            frame(6.0, &[Person::new(1, 3.0, y, 0.0)], &[0]),
            frame(20.0, &[Person::new(1, 3.0, y, 0.0)], &[0]),
        ],
    }
}

#[test]
fn humans_avoid_a_stationary_robot_on_their_track_and_return_to_it() {
    for y in [0.0f32, 0.1, -0.2] {
        let tracks = Arc::new(CrowdTracks::from_recording(&crossing_recording(y)).unwrap());
        let mut crowd = Crowd::new(tracks, CrowdParams::default()).unwrap();
        let world = World::new(-10.0, -10.0, 10.0, 10.0, [0.0; 4]);
        let robot = RobotAgent { x: 0.0, y: 0.0, vx: 0.0, vy: 0.0, radius: 0.25 };
        let mut min_d = f32::INFINITY;
        let mut max_dev = 0.0f32;
        let mut avoided = false;
        for k in 1..=200 {
            crowd.step(k as f64 * 0.1, &robot, &world);
            let h = *crowd.human(0).unwrap();
            let target = crowd.track_target();
            let d = (h.x * h.x + h.y * h.y).sqrt();
            min_d = min_d.min(d);
            max_dev = max_dev.max(((h.x - target.x[0]).powi(2) + (h.y - target.y[0]).powi(2)).sqrt());
            avoided |= h.mode == HumanMode::Avoiding;
            assert!(d > 0.25 + HUMAN_RADIUS_M + 0.02, "y {y} step {k}: too close, distance {d}");
        }
        assert!(avoided, "y {y}: never avoided");
        assert!(max_dev > 0.05, "y {y}: never left its track ({max_dev})");
        // Back on its track and standing at its end exactly.
        let h = *crowd.human(0).unwrap();
        assert_eq!(h.mode, HumanMode::OnTrack, "y {y}");
        assert_eq!((h.x, h.y), (3.0, y), "y {y}");
        assert!(crowd.orca_calls() > 0);
        assert_eq!(crowd.people().people()[0].id, 1);
        println!("track y {y}: min distance {min_d:.3} m, max deviation {max_dev:.3} m");
    }
}

#[test]
fn humans_far_from_the_robot_follow_their_tracks_exactly() {
    let tracks = Arc::new(CrowdTracks::from_recording(&salsa_like()).unwrap());
    let mut crowd = Crowd::new(tracks.clone(), CrowdParams::default()).unwrap();
    let world = World::new(-10.0, -10.0, 20.0, 20.0, [0.0; 4]);
    let robot = RobotAgent { x: -8.0, y: -8.0, vx: 0.0, vy: 0.0, radius: 0.25 };
    let mut s = TrackSample::default();
    for k in 1..60 {
        let t = k as f64 * 0.1;
        crowd.step(t, &robot, &world);
        tracks.sample_at(t, &mut s);
        for (i, p) in crowd.people().people().iter().enumerate() {
            let slot = crowd.slot_of(i);
            assert_eq!((p.x, p.y), (s.x[slot], s.y[slot]));
        }
        assert_eq!(crowd.people().len(), s.present.count_ones() as usize);
    }
    assert_eq!(crowd.orca_calls(), 0);
}

/// People do not walk into the robot. A scripted driver heads for the goal at full speed through
/// synthetic crowds; every collision it has must be the robot's doing, never a person stepping
/// into the robot from beside or behind. (Before the robot was given to ORCA at rest as well as
/// moving, most collisions in evaluation were people walking back to their place into a robot
/// that had just passed them.)
#[test]
fn people_never_walk_into_the_robot_from_beside_or_behind() {
    use sang_drivers::sim::{CrowdSource, DoneReason, Env, EnvConfig, WorldConfig};
    use sang_planner::observation::OBS_LEN;
    use sang_planner::robot::PolicyKind;
    let cfg = EnvConfig::new(PolicyKind::Sang, WorldConfig::cpp());
    let mut env = Env::new(cfg, CrowdSource::synthetic(3)).unwrap();
    let mut obs = vec![0.0f32; OBS_LEN];
    let (mut collisions, mut walked_in) = (0, Vec::new());
    for seed in 0..300u64 {
        env.reset(seed, &mut obs).unwrap();
        while env.done().is_none() {
            // Full speed, turning towards the goal (actions 0..5: right hard .. left hard).
            let r = *env.robot();
            let g = env.goal();
            let b = (g[1] - r.y).atan2(g[0] - r.x) - r.theta;
            let b = b.sin().atan2(b.cos());
            let action = ((b / 0.35).round().clamp(-2.0, 2.0) + 2.0) as usize;
            let out = env.step(action, &mut obs).unwrap();
            if out.done == Some(DoneReason::HumanCollision) {
                collisions += 1;
                let r = env.robot();
                let c = env.crowd();
                for h in (0..c.tracks().track_count()).filter_map(|s| c.human(s)) {
                    let d = (h.x - r.x).hypot(h.y - r.y);
                    let bearing = (h.y - r.y).atan2(h.x - r.x) - r.theta;
                    let bearing = bearing.sin().atan2(bearing.cos()).abs().to_degrees();
                    let towards = -(h.vx * (h.x - r.x) + h.vy * (h.y - r.y)) / d;
                    if d < 0.5 && bearing > 90.0 && towards > 0.2 {
                        walked_in.push((seed, d, bearing, towards));
                    }
                }
            }
        }
    }
    println!("{collisions} collisions in 300 episodes, people walking in: {walked_in:?}");
    assert!(collisions > 10, "the scripted driver should still run into people ({collisions})");
    assert!(walked_in.is_empty(), "people walked into the robot from behind: {walked_in:?}");
}

/// Nobody walks into a robot standing still, even pressed between it and a wall (ORCA does not see
/// walls; the hall clamps its step) or squeezed by people who stand still (ORCA's fallback relaxes
/// the robot's constraint too). Each case: a robot at rest, one person within its avoidance radius
/// whose track runs straight through the robot, people standing close behind that person, and
/// (in half the cases where the person is on the robot's lower side) the hall's wall touching it.
#[test]
fn people_squeezed_against_a_standing_robot_do_not_step_into_it() {
    use proptest::prelude::*;
    use proptest::test_runner::{Config, TestRunner};
    // The walker and at most five standing people.
    const MAX_SLOTS: usize = 6;
    let robot = RobotAgent { x: 0.0, y: 0.0, vx: 0.0, vy: 0.0, radius: 0.25 };
    let keep = robot.radius + CrowdParams::default().orca_margin_m + HUMAN_RADIUS_M;
    let ring = prop::collection::vec((-1.2f32..1.2, 0.5f32..0.62), 0..6);
    let case = (0.0f32..std::f32::consts::TAU, 0.52f32..0.64, ring, any::<bool>());
    let mut runner = TestRunner::new(Config { cases: 400, failure_persistence: None, ..Config::default() });
    runner
        .run(&case, |(bearing, start, ring, wall)| {
            let (c, s) = (bearing.cos(), bearing.sin());
            let walker = [Person::new(0, start * c, start * s, 0.0), Person::new(0, -2.0 * c, -2.0 * s, 0.0)];
            // The wall below the walker, touching it (if it clears the robot's disc).
            let floor_y = walker[0].y - HUMAN_RADIUS_M;
            let y_min = if wall && floor_y < -robot.radius { floor_y } else { -10.0 };
            let world = World::new(-10.0, y_min, 10.0, 10.0, [0.0; 4]);
            // Standing people on the walker's far side from the robot, `gap` from it.
            let mut standing = Vec::new();
            for (k, (da, gap)) in ring.iter().enumerate() {
                let a = bearing + da;
                let p =
                    Person::new(1 + k as u32, walker[0].x + gap * a.cos(), walker[0].y + gap * a.sin(), 0.0);
                let apart = standing.iter().all(|q: &Person| (q.x - p.x).hypot(q.y - p.y) > 0.5);
                if apart && p.x.hypot(p.y) > 0.6 && p.y - HUMAN_RADIUS_M >= y_min {
                    standing.push(p);
                }
            }
            let at = |t: f64, w: Person| {
                let mut people = vec![w];
                people.extend(&standing);
                let labels: Vec<usize> = (0..people.len()).collect();
                frame(t, &people, &labels)
            };
            let rec = CrowdRecording {
                name: "squeeze".into(),
                frames: vec![at(0.0, walker[0]), at(2.0, walker[1])],
            };
            let tracks = Arc::new(CrowdTracks::from_recording(&rec).unwrap());
            let mut crowd = Crowd::new(tracks, CrowdParams::default()).unwrap();
            crowd.reset(0.0);
            let mut floor = [f32::INFINITY; MAX_SLOTS];
            for (slot, f) in floor.iter_mut().enumerate().take(crowd.tracks().track_count()) {
                let h = crowd.human(slot).unwrap();
                *f = keep.min(h.x.hypot(h.y));
            }
            for k in 1..=40 {
                crowd.step(k as f64 * 0.1, &robot, &world);
                for (slot, f) in floor.iter().enumerate().take(crowd.tracks().track_count()) {
                    let h = crowd.human(slot).unwrap();
                    let d = h.x.hypot(h.y);
                    prop_assert!(d >= f - 1e-3, "step {}: person {} at {:.4} m, kept {:.4} m", k, slot, d, f);
                }
            }
            Ok(())
        })
        .unwrap();
}
