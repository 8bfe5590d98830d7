//! Teleoperation: a person drives the simulated robot from the keyboard, one command per 100 ms
//! tick, and the episode is recorded like a policy's (an [`EpisodeLog`]) so that human baselines
//! are scored with the same metrics (`sang eval nav --episodes-from`).
//!
//! # Keys
//!
//! The keys move a velocity set-point, which the robot keeps until the next key:
//!
//! | key | effect |
//! | --- | --- |
//! | `w`, up arrow | forward speed + [`V_STEP`] (to the robot's `v_max`) |
//! | `s`, down arrow | forward speed - [`V_STEP`] (to `v_min`: the SANG robot reverses, Do et al.'s does not) |
//! | `a`, left arrow | turn rate + a quarter of `w_max` (counter-clockwise) |
//! | `d`, right arrow | turn rate - a quarter of `w_max` |
//! | space, `x` | stop: speed and turn rate 0 |
//! | `q`, Esc, Ctrl-C | quit (the episode so far is kept, unscored) |
//!
//! The set-point is clamped to the robot's limits ([`RobotLimits::clamp`]), so a person has the
//! same speed and turn-rate range as the policy, with finer steps than its 14 actions.
//!
//! # Input sources
//!
//! [`KeySource`] abstracts where keys come from: [`TerminalKeys`] reads the terminal in raw mode
//! (crossterm) and paces ticks at 10 Hz wall clock; [`ScriptedKeys`] reads a key file, one tick
//! per line, so the same loop runs without a terminal (tests, CI, reproducible demos). A key file
//! line is one key name (`w`, `up`, `space`, `q`, ... as above), `.` or `-` for a tick with no
//! key, optionally followed by `*N` to repeat it for N ticks; `#` starts a comment. The end of the
//! file quits.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use sang_drivers::sim::Env;
use sang_perception::group_space::{for_each_group, in_ospace};
use sang_planner::robot::{RobotLimits, Velocity};

use crate::eval::episode_log::{EpisodeHeader, EpisodeLog};
use crate::eval::nav::{drive_episode, Command, EpisodeRecord};

/// Forward speed change per key press, m/s.
pub const V_STEP: f32 = 0.25;
/// Turn-rate change per key press, as a fraction of the robot's `w_max`.
pub const W_STEP_FRACTION: f32 = 0.25;
/// One tick.
pub const TICK: Duration = Duration::from_millis(100);

/// A key's meaning.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    Faster,
    Slower,
    Left,
    Right,
    Stop,
    Quit,
}

impl Key {
    /// A key file's key name; `Ok(None)` for "no key" (`.` or `-`).
    pub fn parse(name: &str) -> anyhow::Result<Option<Key>> {
        Ok(Some(match name.to_ascii_lowercase().as_str() {
            "." | "-" => return Ok(None),
            "w" | "up" => Key::Faster,
            "s" | "down" => Key::Slower,
            "a" | "left" => Key::Left,
            "d" | "right" => Key::Right,
            "space" | "x" | "stop" => Key::Stop,
            "q" | "quit" | "esc" => Key::Quit,
            other => bail!("unknown key {other:?} (w a s d, up down left right, space x, q, or . for none)"),
        }))
    }
}

/// The velocity set-point the keys move.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SetPoint {
    pub v: f32,
    pub w: f32,
}

impl SetPoint {
    /// Applies `key` within `limits`.
    pub fn apply(&mut self, key: Key, limits: &RobotLimits) {
        let dw = W_STEP_FRACTION * limits.w_max;
        match key {
            Key::Faster => self.v += V_STEP,
            Key::Slower => self.v -= V_STEP,
            Key::Left => self.w += dw,
            Key::Right => self.w -= dw,
            Key::Stop => *self = SetPoint::default(),
            Key::Quit => {}
        }
        let c = limits.clamp(self.v, self.w);
        self.v = c.v;
        self.w = c.w;
    }
}

/// What happened during one tick.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Tick {
    /// These keys were pressed (possibly none).
    Keys(Vec<Key>),
    /// Stop driving (quit key, end of a key file).
    Quit,
}

/// Where a tick's keys come from.
pub trait KeySource {
    /// Blocks until tick `k` is due and returns the keys pressed since the previous tick.
    fn tick(&mut self) -> anyhow::Result<Tick>;
    /// Shows a one-line status (the terminal's bottom line; scripted sources ignore it).
    fn status(&mut self, _line: &str) {}
}

/// A key file (see the module documentation), one tick per line; optionally paced at 10 Hz.
#[derive(Debug, Clone)]
pub struct ScriptedKeys {
    ticks: Vec<Option<Key>>,
    next: usize,
    pace: Option<Instant>,
}

impl ScriptedKeys {
    pub fn parse(text: &str, realtime: bool) -> anyhow::Result<Self> {
        let mut ticks = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let (name, n) = match line.split_once('*') {
                Some((k, n)) => (
                    k.trim(),
                    n.trim().parse::<usize>().with_context(|| format!("line {}: bad repeat {n:?}", i + 1))?,
                ),
                None => (line, 1),
            };
            let key = Key::parse(name).with_context(|| format!("line {}", i + 1))?;
            anyhow::ensure!(n <= 100_000, "line {}: repeat {n} is more than 100000 ticks", i + 1);
            ticks.extend(std::iter::repeat_n(key, n));
        }
        Ok(Self { ticks, next: 0, pace: realtime.then(Instant::now) })
    }

    pub fn from_file(path: &Path, realtime: bool) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading key file {}", path.display()))?;
        Self::parse(&text, realtime).with_context(|| format!("key file {}", path.display()))
    }

    /// Ticks in the file.
    pub fn len(&self) -> usize {
        self.ticks.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
    }
}

impl KeySource for ScriptedKeys {
    fn tick(&mut self) -> anyhow::Result<Tick> {
        if let Some(start) = &mut self.pace {
            let due = *start + TICK * u32::try_from(self.next + 1).unwrap_or(u32::MAX);
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
        }
        let Some(key) = self.ticks.get(self.next).copied() else { return Ok(Tick::Quit) };
        self.next += 1;
        Ok(match key {
            Some(Key::Quit) => Tick::Quit,
            Some(k) => Tick::Keys(vec![k]),
            None => Tick::Keys(Vec::new()),
        })
    }
}

/// The terminal in raw mode (restored on drop), ticks at 10 Hz wall clock.
#[derive(Debug)]
pub struct TerminalKeys {
    due: Instant,
}

impl TerminalKeys {
    /// Puts the terminal in raw mode; fails without one (use a key file there).
    pub fn open() -> anyhow::Result<Self> {
        use std::io::IsTerminal;
        anyhow::ensure!(
            std::io::stdin().is_terminal(),
            "sang teleop needs a terminal to read keys from (or --keys FILE)"
        );
        crossterm::terminal::enable_raw_mode().context("putting the terminal in raw mode")?;
        Ok(Self { due: Instant::now() })
    }
}

impl Drop for TerminalKeys {
    fn drop(&mut self) {
        let _ = crossterm::terminal::disable_raw_mode();
        eprintln!();
    }
}

impl KeySource for TerminalKeys {
    fn tick(&mut self) -> anyhow::Result<Tick> {
        use crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
        self.due += TICK;
        let mut keys = Vec::new();
        loop {
            let left = self.due.saturating_duration_since(Instant::now());
            if !event::poll(left).context("reading the terminal")? {
                break;
            }
            let Event::Key(k) = event::read().context("reading the terminal")? else { continue };
            if k.kind == KeyEventKind::Release {
                continue;
            }
            let key = match k.code {
                KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => Key::Quit,
                KeyCode::Up => Key::Faster,
                KeyCode::Down => Key::Slower,
                KeyCode::Left => Key::Left,
                KeyCode::Right => Key::Right,
                KeyCode::Esc => Key::Quit,
                KeyCode::Char(' ') => Key::Stop,
                KeyCode::Char(c) => match Key::parse(&c.to_string()) {
                    Ok(Some(k)) => k,
                    _ => continue,
                },
                _ => continue,
            };
            if key == Key::Quit {
                return Ok(Tick::Quit);
            }
            keys.push(key);
        }
        // Fell behind (a slow terminal): start the next tick from now rather than bursting.
        self.due = self.due.max(Instant::now());
        Ok(Tick::Keys(keys))
    }

    fn status(&mut self, line: &str) {
        let mut err = std::io::stderr();
        let _ = write!(err, "\r\x1b[2K{line}");
        let _ = err.flush();
    }
}

/// One teleoperated episode, already reset in `env`: returns its record (`None` when the person
/// quit before the end) and its log.
pub fn drive(
    env: &mut Env,
    obs: &mut [f32],
    keys: &mut dyn KeySource,
    header: EpisodeHeader,
) -> anyhow::Result<(Option<EpisodeRecord>, EpisodeLog, bool)> {
    let limits = *env.limits();
    let mut sp = SetPoint::default();
    let mut breaches = 0u32;
    let mut quit = false;
    let mut log = EpisodeLog::new(header);
    let rec = drive_episode(
        env,
        obs,
        |env: &Env, _obs: &[f32]| {
            let r = env.robot();
            if env.info().step > 0 {
                let mut breach = false;
                for_each_group(env.people().people(), env.grouping(), |m| breach |= in_ospace([r.x, r.y], m));
                breaches += u32::from(breach);
            }
            let nearest = env.info().min_human_distance;
            keys.status(&format!(
                "t {:5.1} s  v {:+.2} m/s  w {:+.2} rad/s  goal {:5.2} m  nearest person {} m  o-space breaches {breaches}  \
                 [w/s speed, a/d turn, space stop, q quit]",
                f64::from(env.info().step) * 0.1,
                sp.v,
                sp.w,
                env.info().goal_distance,
                if nearest.is_finite() { format!("{nearest:4.2}") } else { "-".into() },
            ));
            match keys.tick()? {
                Tick::Quit => {
                    quit = true;
                    Ok(None)
                }
                Tick::Keys(ks) => {
                    for k in ks {
                        sp.apply(k, &limits);
                    }
                    Ok(Some(Command::Velocity(Velocity { v: sp.v, w: sp.w })))
                }
            }
        },
        Some(&mut log),
    )?;
    let finished = log.outcome().is_some();
    Ok((finished.then_some(rec), log, quit))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_files_repeat_and_quit_at_the_end() {
        let mut s = ScriptedKeys::parse("# drive\nw*2\n.\nleft # turn\n", false).unwrap();
        assert_eq!(s.len(), 4);
        assert_eq!(s.tick().unwrap(), Tick::Keys(vec![Key::Faster]));
        assert_eq!(s.tick().unwrap(), Tick::Keys(vec![Key::Faster]));
        assert_eq!(s.tick().unwrap(), Tick::Keys(vec![]));
        assert_eq!(s.tick().unwrap(), Tick::Keys(vec![Key::Left]));
        assert_eq!(s.tick().unwrap(), Tick::Quit);
        assert!(ScriptedKeys::parse("jump\n", false).is_err());
        assert!(ScriptedKeys::parse("w*many\n", false).is_err());
    }

    #[test]
    fn the_set_point_stays_within_the_robot_limits() {
        let l = RobotLimits::SANG;
        let mut sp = SetPoint::default();
        for _ in 0..10 {
            sp.apply(Key::Faster, &l);
            sp.apply(Key::Left, &l);
        }
        assert_eq!(sp, SetPoint { v: l.v_max, w: l.w_max });
        for _ in 0..20 {
            sp.apply(Key::Slower, &l);
        }
        assert_eq!(sp.v, l.v_min);
        sp.apply(Key::Stop, &l);
        assert_eq!(sp, SetPoint::default());
        let mut d = SetPoint::default();
        d.apply(Key::Slower, &RobotLimits::DO2019);
        assert_eq!(d.v, 0.0, "Do et al.'s robot does not reverse");
    }
}
