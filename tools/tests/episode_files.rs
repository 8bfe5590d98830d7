//! Episode files, animations and teleoperation: `sang render episode --animation` writes a GIF
//! with one frame per `--every` steps; `sang teleop --keys` drives the robot through the same loop
//! as a terminal and records an episode file that `sang eval nav --episodes-from` scores with the
//! metrics of a live evaluation.

use std::path::{Path, PathBuf};
use std::process::Command;

use sang_tools::eval::episode_log::{self, score_log};
use sang_tools::eval::nav::{run_episodes, trace_episode, Driver, NavEvalOptions};
use sang_tools::train::policy::Setting;

fn sang(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sang")).args(args).output().expect("the sang binary runs")
}

fn ok(o: &std::process::Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn last_json(stdout: &str) -> serde_json::Value {
    serde_json::from_str(stdout.lines().last().expect("output")).expect("a JSON last line")
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sang-episode-files-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Frames and logical screen size of a GIF, read with the gif decoder.
fn gif_frames(path: &Path) -> (usize, u16, u16) {
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::Indexed);
    let mut dec = opts.read_info(std::fs::File::open(path).unwrap()).unwrap();
    let (w, h) = (dec.width(), dec.height());
    let mut n = 0;
    while dec.read_next_frame().unwrap().is_some() {
        n += 1;
    }
    (n, w, h)
}

#[test]
fn the_animation_is_a_gif_with_a_frame_every_few_steps_side_by_side() {
    let dir = temp_dir("gif");
    let (gif, saved) = (dir.join("e.gif"), dir.join("e.jsonl"));
    let out = ok(&sang(&[
        "render",
        "episode",
        "--policy",
        "sang",
        "--episode",
        "1",
        "--side-by-side",
        "random",
        "--every",
        "5",
        "--width",
        "200",
        "--animation",
        s(&gif),
        "--save",
        s(&saved),
    ]));
    let bytes = std::fs::read(&gif).unwrap();
    assert_eq!(&bytes[..6], b"GIF89a", "{out}");
    let logs = episode_log::load(&saved).unwrap();
    assert_eq!(logs.len(), 2, "the episode and its side-by-side partner");
    assert_eq!(logs[0].header.seed, logs[1].header.seed, "both panels show the same evaluation episode");
    let steps = logs.iter().map(|l| l.steps.len() - 1).max().unwrap();
    let expected = steps / 5 + 1 + usize::from(steps % 5 != 0);
    let (frames, w, _) = gif_frames(&gif);
    assert!(frames > 1, "{frames} frames");
    assert_eq!(frames, expected, "a frame every 5 of {steps} steps plus the last");
    assert!(out.contains(&format!("({frames} frames)")), "{out}");
    assert_eq!(w, 400, "two 200 px panels");
    std::fs::remove_dir_all(&dir).ok();
}

/// A two-person crowd at y = 0 in the PS hall (y from -1.5 to 1.5); the robot starts at
/// (2, 1) heading +x with the goal 4.5 m straight ahead, 1 m clear of the pair.
fn teleop(dir: &Path, keys: &str, name: &str) -> (serde_json::Value, PathBuf) {
    let crowd = dir.join("crowd.jsonl");
    std::fs::write(
        &crowd,
        r#"{"t": 0.0, "people": [{"id": 1, "x": 4.0, "y": 0.0, "theta": 0.0}, {"id": 2, "x": 4.6, "y": 0.0, "theta": 3.14}], "groups": [[1, 2]]}
"#,
    )
    .unwrap();
    let key_file = dir.join(format!("{name}.keys"));
    std::fs::write(&key_file, keys).unwrap();
    let out = dir.join(format!("{name}.jsonl"));
    let stdout = ok(&sang(&[
        "teleop",
        "--keys",
        s(&key_file),
        "--crowd",
        s(&crowd),
        "--setting",
        "ps",
        "--start",
        "2.0,1.0,0",
        "--goal",
        "6.5,1.0",
        "--out",
        s(&out),
        "--json",
    ]));
    (last_json(&stdout), out)
}

#[test]
fn a_scripted_drive_reaches_the_goal_and_is_scored_like_any_episode() {
    let dir = temp_dir("teleop");
    // Four presses of w: 1 m/s after 0.4 s, then hold; 4.5 m take about 45 ticks.
    let (live, file) = teleop(&dir, "# straight to the goal\nw*4\n.*80\n", "straight");
    assert_eq!(live["episodes"], 1);
    assert_eq!(live["success_rate"], 1.0, "{live}");
    let scored = last_json(&ok(&sang(&["eval", "nav", "--episodes-from", s(&file), "--json"])));
    assert_eq!(scored["episodes"], 1);
    assert_eq!(scored["success_rate"], 1.0, "{scored}");
    assert_eq!(scored["collision_rate"], 0.0);
    let t = scored["time_to_goal_s"].as_f64().unwrap();
    assert!((4.0..5.0).contains(&t), "time to goal {t}");
    let d = scored["min_dist_humans_m"].as_f64().unwrap();
    assert!((d - 1.0).abs() < 0.01, "passes the pair 1 m away: {d}");
    for key in ["path_length_m", "smoothness", "ospace_breaches", "mean_return"] {
        assert_eq!(scored[key], live[key], "{key}: the file scores as the live run did");
    }
    let log = &episode_log::load(&file).unwrap()[0];
    assert!(log.header.driver.starts_with("teleop"));
    assert_eq!(log.outcome(), Some("goal"));
    assert!(log.steps.iter().all(|s| s.cmd[0] <= 1.0 + 1e-6), "the set-point never passed 4 x 0.25 m/s");

    // Turning left after speeding up runs into the wall at y = 1.5: scored as a collision.
    let (live, file) = teleop(&dir, "w*4\na*3\n.*80\n", "wall");
    assert_eq!(live["collision_rate"], 1.0, "{live}");
    let scored = last_json(&ok(&sang(&["eval", "nav", "--episodes-from", s(&file), "--json"])));
    assert_eq!(scored["collision_rate"], 1.0, "{scored}");
    assert_eq!(episode_log::load(&file).unwrap()[0].outcome(), Some("wall_collision"));

    // A script that ends before the episode does: kept in the file, not scored.
    let (live, file) = teleop(&dir, "w\n.*5\n", "short");
    assert_eq!(live["episodes"], 0, "{live}");
    let r = sang(&["eval", "nav", "--episodes-from", s(&file), "--json"]);
    assert!(!r.status.success(), "nothing finished to score");
    assert!(String::from_utf8_lossy(&r.stderr).contains("no finished episode"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_saved_evaluation_episode_scores_exactly_as_the_evaluation_did() {
    let opts = NavEvalOptions {
        episodes: 4,
        seed: 3,
        governed: true,
        ..NavEvalOptions::new(sang_planner::robot::PolicyKind::Sang, Setting::Ps)
    };
    let live = run_episodes(&opts, &mut Driver::Random(11)).unwrap();
    let log = trace_episode(&opts, &mut Driver::Random(11), 3, "random").unwrap();
    assert_eq!(log.header.eval, Some((3, 3)));
    assert_eq!(log.steps.len() as u32, live[3].steps + 1);
    assert!(log.steps.iter().all(|s| s.route.is_some()), "a governed episode logs its route");
    let dir = temp_dir("roundtrip");
    let path = dir.join("ep.jsonl");
    episode_log::save(&path, std::slice::from_ref(&log)).unwrap();
    let back = episode_log::load(&path).unwrap();
    assert_eq!(back, vec![log], "the file keeps every value");
    let rec = score_log(&back[0]).unwrap().unwrap();
    assert_eq!(rec, live[3]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_teleoperated_evaluation_episode_renders_beside_the_policy_on_the_same_episode() {
    let dir = temp_dir("ntt");
    let keys = dir.join("k.keys");
    std::fs::write(&keys, "w*2\n.*40\n").unwrap();
    let human = dir.join("human.jsonl");
    ok(&sang(&["teleop", "--keys", s(&keys), "--episode", "2", "--seed", "5", "--out", s(&human)]));
    let h = &episode_log::load(&human).unwrap()[0];
    assert_eq!(h.header.eval, Some((5, 2)), "teleop drove evaluation episode 2 of seed 5");
    let (gif, pair) = (dir.join("ntt.gif"), dir.join("pair.jsonl"));
    let out = ok(&sang(&[
        "render",
        "episode",
        "--from",
        s(&human),
        "--side-by-side",
        "sang",
        "--every",
        "10",
        "--width",
        "160",
        "--animation",
        s(&gif),
        "--save",
        s(&pair),
    ]));
    let logs = episode_log::load(&pair).unwrap();
    assert_eq!(logs[0], *h);
    assert_eq!(logs[1].header.eval, Some((5, 2)), "{out}");
    assert_eq!(logs[1].header.seed, h.header.seed);
    assert_eq!(logs[1].steps[0].robot, h.steps[0].robot, "same start");
    assert!(logs[1].header.driver.contains("sang-synthetic"));
    assert!(gif_frames(&gif).0 > 1);
    std::fs::remove_dir_all(&dir).ok();
}
