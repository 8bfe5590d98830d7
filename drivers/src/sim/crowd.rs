//! Simulated humans: recorded tracks, interpolated to 10 Hz, with ORCA avoidance of the robot.
//!
//! # Recordings and tracks
//!
//! A [`CrowdRecording`] is plain data (no dependency on `sang-tools`): frames of people with their
//! ground-truth grouping, e.g. SALSA's annotations every 3 s, a frames JSON-lines file converted by
//! the tools, or a single synthetic scene ([`CrowdRecording::from_scene`], a standing crowd).
//! [`CrowdTracks`] checks it and turns it into one track per person id (at most `MAX_PEOPLE`
//! distinct ids). At time `t` between key frames `k` and `k + 1` a person is present when present in
//! both; position is interpolated linearly, body orientation along the shorter arc, and the group
//! label is key frame `k`'s. Before the first key frame the first holds, after the last the last.
//!
//! # Behaviour ([`Crowd`])
//!
//! A human stands exactly on its track (`OnTrack`) until the robot's centre comes within
//! `avoid_radius_m` = 0.65 m of its own (thesis section 6.2). It then avoids (`Avoiding`): its
//! preferred velocity points at the track's current position (capped at `max_speed_mps`), biased a
//! little to pass the robot on its right so that head-on meetings do not deadlock, and ORCA
//! ([`super::orca`]: `dodgy_2d`'s, without allocation; time horizon `time_horizon_s`) turns that
//! into a collision-free velocity with respect to the robot (which takes no responsibility: people cannot count on a robot yielding) and
//! to other humans within `neighbour_radius_m` (on-track humans take none either; two avoiding
//! humans share it); the robot's radius is grown by `orca_margin_m` = 0.05 m so bodies do not
//! graze. A step that would still end that close to the robot (ORCA does not see the hall's walls,
//! and squeezed it relaxes the robot's constraint) is cut back: people never walk into the robot,
//! though a robot may drive into them. It keeps avoiding while the robot is within `release_radius_m`; afterwards it
//! walks back (`Returning`) at up to `return_speed_mps` faster than the track itself moves and
//! snaps onto the track when within one step of it. Humans never leave the hall.
//!
//! Agents closer than 1e-4 m are not handed to ORCA (dodgy_2d picks a thread-random direction for
//! two coincident agents; the port takes +x); the robot and a human that close have collided and
//! the episode is over anyway.

use std::sync::Arc;

use dodgy_2d::Vec2;
use sang_perception::scene::wrap_angle;
use sang_perception::{Frame, Grouping, Person, MAX_PEOPLE};

use super::orca::{Orca, OrcaAgent, MAX_LINES};
use super::world::{Bbox, World};
use super::{SimError, DT_S, HUMAN_RADIUS_M};
use crate::synthetic::SyntheticScene;

/// One recorded instant: people and who stands with whom.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordedFrame {
    /// Seconds; strictly increasing along a recording.
    pub t: f64,
    pub people: Frame,
    /// Ground truth over `people.people()` indices (people alone are groups of one).
    pub grouping: Grouping,
}

/// A crowd to replay, as plain data.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CrowdRecording {
    /// What it came from, for reports.
    pub name: String,
    pub frames: Vec<RecordedFrame>,
}

impl CrowdRecording {
    /// A standing crowd: one synthetic scene held for the whole episode.
    pub fn from_scene(scene: &SyntheticScene) -> Self {
        Self {
            name: "synthetic".into(),
            frames: vec![RecordedFrame { t: 0.0, people: scene.frame, grouping: scene.grouping }],
        }
    }

    /// Seconds from the first to the last frame.
    pub fn duration_s(&self) -> f64 {
        match (self.frames.first(), self.frames.last()) {
            (Some(a), Some(b)) => b.t - a.t,
            _ => 0.0,
        }
    }

    /// The frames whose time lies in `[t0, t1)`, e.g. the first or second half of SALSA-CPP.
    pub fn slice_time(&self, t0: f64, t1: f64) -> Self {
        let frames = self.frames.iter().filter(|f| f.t >= t0 && f.t < t1).copied().collect();
        Self { name: format!("{}[{t0}..{t1})", self.name), frames }
    }

    /// The recording's mirror image: every position and orientation reflected across the line
    /// `x = 0` (`flip_x`) and/or `y = 0` (`flip_y`); both is the half turn. Groups, times and ids
    /// are kept, so an F-formation stays one. The hall is built around the crowd
    /// ([`World::around`]), so where the mirror line lies does not matter. Training uses the
    /// images as more arrangements of the same people (`sang train policy --mirror-crowd`).
    pub fn mirrored(&self, flip_x: bool, flip_y: bool) -> Self {
        if !(flip_x || flip_y) {
            // Exactly the recording: the reflection below would round some headings by an ulp.
            return self.clone();
        }
        let (sx, sy) = (if flip_x { -1.0f32 } else { 1.0 }, if flip_y { -1.0f32 } else { 1.0 });
        // A heading (cos, sin) reflects to (sx cos, sy sin).
        let turn = |a: f32| wrap_angle((sy * a.sin()).atan2(sx * a.cos()));
        let mut frames = self.frames.clone();
        for f in &mut frames {
            let src = f.people;
            f.people.clear();
            for p in src.people() {
                let q = Person {
                    x: sx * p.x,
                    y: sy * p.y,
                    theta: turn(p.theta),
                    theta_head: turn(p.theta_head),
                    ..*p
                };
                // Same count as the source frame, so the capacity holds.
                let _ = f.people.push(q);
            }
        }
        let tag = match (flip_x, flip_y) {
            (true, false) => " mirrored in x",
            (false, true) => " mirrored in y",
            _ => " turned half way",
        };
        Self { name: format!("{}{tag}", self.name), frames }
    }
}

/// One key frame over track slots.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Key {
    t: f64,
    /// Bit `s` set when track `s` is in this frame.
    present: u64,
    x: [f32; MAX_PEOPLE],
    y: [f32; MAX_PEOPLE],
    theta: [f32; MAX_PEOPLE],
    /// Canonical group label in this frame.
    label: [u8; MAX_PEOPLE],
}

impl Key {
    const EMPTY: Key = Key {
        t: 0.0,
        present: 0,
        x: [0.0; MAX_PEOPLE],
        y: [0.0; MAX_PEOPLE],
        theta: [0.0; MAX_PEOPLE],
        label: [0; MAX_PEOPLE],
    };
}

/// Where every track is at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackSample {
    pub present: u64,
    pub x: [f32; MAX_PEOPLE],
    pub y: [f32; MAX_PEOPLE],
    pub theta: [f32; MAX_PEOPLE],
    pub label: [u8; MAX_PEOPLE],
}

impl Default for TrackSample {
    fn default() -> Self {
        Self {
            present: 0,
            x: [0.0; MAX_PEOPLE],
            y: [0.0; MAX_PEOPLE],
            theta: [0.0; MAX_PEOPLE],
            label: [0; MAX_PEOPLE],
        }
    }
}

impl TrackSample {
    pub fn is_present(&self, slot: usize) -> bool {
        slot < MAX_PEOPLE && self.present & (1u64 << slot) != 0
    }
}

/// A checked recording as one track per person, ready to sample at any time.
#[derive(Debug, Clone, PartialEq)]
pub struct CrowdTracks {
    ids: [u32; MAX_PEOPLE],
    n_tracks: usize,
    keys: Vec<Key>,
    bbox: Bbox,
}

impl CrowdTracks {
    /// Checks `rec` (times finite and increasing, coordinates finite, ids unique per frame,
    /// groupings matching their frames, at most `MAX_PEOPLE` distinct ids) and builds its tracks.
    pub fn from_recording(rec: &CrowdRecording) -> Result<Self, SimError> {
        if rec.frames.is_empty() {
            return Err(SimError::EmptyRecording);
        }
        let mut tracks = Self {
            ids: [0; MAX_PEOPLE],
            n_tracks: 0,
            keys: Vec::with_capacity(rec.frames.len()),
            bbox: [0.0; 4],
        };
        let mut prev_t = f64::NEG_INFINITY;
        for (index, f) in rec.frames.iter().enumerate() {
            if !f.t.is_finite() || f.t <= prev_t {
                return Err(SimError::FrameTime { index, t: f.t });
            }
            prev_t = f.t;
            tracks.push_key(index, f.t, &f.people, &f.grouping)?;
        }
        tracks.update_bbox();
        Ok(tracks)
    }

    /// Replaces the tracks with one standing frame, reusing the key buffer (no allocation once it
    /// has held a key). Used to draw a fresh synthetic crowd at every reset. `floor` is where the
    /// people may stand (a synthetic scene's [`SyntheticScene::floor`]): the box the hall is built
    /// around covers it as well as every position.
    pub fn set_static(&mut self, people: &Frame, grouping: &Grouping, floor: Bbox) -> Result<(), SimError> {
        self.keys.clear();
        self.n_tracks = 0;
        self.push_key(0, 0.0, people, grouping)?;
        self.update_bbox();
        if floor.iter().all(|v| v.is_finite()) && floor[0] <= floor[2] && floor[1] <= floor[3] {
            let b = &mut self.bbox;
            *b = [b[0].min(floor[0]), b[1].min(floor[1]), b[2].max(floor[2]), b[3].max(floor[3])];
        }
        Ok(())
    }

    fn push_key(
        &mut self,
        index: usize,
        t: f64,
        people: &Frame,
        grouping: &Grouping,
    ) -> Result<(), SimError> {
        if people.overflowed() {
            return Err(SimError::FrameOverflow { index, capacity: MAX_PEOPLE });
        }
        if grouping.len() != people.len() {
            return Err(SimError::GroupingMismatch { index, grouping: grouping.len(), people: people.len() });
        }
        let mut key = Key { t, ..Key::EMPTY };
        for (i, p) in people.people().iter().enumerate() {
            if !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite()) {
                return Err(SimError::NonFinite { index, id: p.id });
            }
            let slot = match self.ids[..self.n_tracks].iter().position(|&id| id == p.id) {
                Some(s) => s,
                None => {
                    if self.n_tracks >= MAX_PEOPLE {
                        return Err(SimError::TooManyTracks { capacity: MAX_PEOPLE });
                    }
                    self.ids[self.n_tracks] = p.id;
                    self.n_tracks += 1;
                    self.n_tracks - 1
                }
            };
            let bit = 1u64 << slot;
            if key.present & bit != 0 {
                return Err(SimError::DuplicateId { index, id: p.id });
            }
            key.present |= bit;
            key.x[slot] = p.x;
            key.y[slot] = p.y;
            key.theta[slot] = wrap_angle(p.theta);
            key.label[slot] = grouping.labels()[i];
        }
        self.keys.push(key);
        Ok(())
    }

    fn update_bbox(&mut self) {
        let mut b = [f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY];
        for k in &self.keys {
            for s in 0..self.n_tracks {
                if k.present & (1u64 << s) != 0 {
                    b[0] = b[0].min(k.x[s]);
                    b[1] = b[1].min(k.y[s]);
                    b[2] = b[2].max(k.x[s]);
                    b[3] = b[3].max(k.y[s]);
                }
            }
        }
        if !b[0].is_finite() {
            b = [0.0; 4];
        }
        self.bbox = b;
    }

    /// Number of distinct people.
    pub fn track_count(&self) -> usize {
        self.n_tracks
    }

    /// Person id of track `slot`.
    pub fn id(&self, slot: usize) -> u32 {
        self.ids.get(slot).copied().unwrap_or(0)
    }

    /// Bounding box of every recorded position, `(x_min, y_min, x_max, y_max)`.
    pub fn bbox(&self) -> Bbox {
        self.bbox
    }

    pub fn start_time(&self) -> f64 {
        self.keys.first().map_or(0.0, |k| k.t)
    }

    pub fn end_time(&self) -> f64 {
        self.keys.last().map_or(0.0, |k| k.t)
    }

    /// Tracks at time `t` (no allocation).
    pub fn sample_at(&self, t: f64, out: &mut TrackSample) {
        let n = self.keys.len();
        if n == 0 {
            out.present = 0;
            return;
        }
        // Index of the last key at or before `t`.
        let after = self.keys.partition_point(|k| k.t <= t);
        if after == 0 || after >= n || !t.is_finite() {
            let k = if after == 0 || t.is_nan() { &self.keys[0] } else { &self.keys[n - 1] };
            out.present = k.present;
            out.x = k.x;
            out.y = k.y;
            out.theta = k.theta;
            out.label = k.label;
            return;
        }
        let (a, b) = (&self.keys[after - 1], &self.keys[after]);
        let alpha = ((t - a.t) / (b.t - a.t)) as f32;
        out.present = if alpha == 0.0 { a.present } else { a.present & b.present };
        out.label = a.label;
        for s in 0..self.n_tracks {
            if out.present & (1u64 << s) == 0 {
                continue;
            }
            out.x[s] = a.x[s] + alpha * (b.x[s] - a.x[s]);
            out.y[s] = a.y[s] + alpha * (b.y[s] - a.y[s]);
            out.theta[s] = wrap_angle(a.theta[s] + alpha * wrap_angle(b.theta[s] - a.theta[s]));
        }
    }
}

/// What a simulated human is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HumanMode {
    /// Exactly on its recorded track.
    #[default]
    OnTrack,
    /// ORCA is steering it around the robot.
    Avoiding,
    /// Walking back to its track.
    Returning,
}

/// One simulated human.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Human {
    pub x: f32,
    pub y: f32,
    pub theta: f32,
    pub vx: f32,
    pub vy: f32,
    pub mode: HumanMode,
}

/// Behaviour parameters (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrowdParams {
    pub avoid_radius_m: f32,
    pub release_radius_m: f32,
    pub max_speed_mps: f32,
    pub return_speed_mps: f32,
    pub time_horizon_s: f32,
    pub neighbour_radius_m: f32,
    /// Lateral bias towards passing the robot on its right, m/s.
    pub pass_right_bias_mps: f32,
    /// Added to the robot's radius in ORCA, so that avoiding humans keep a little air between
    /// bodies instead of grazing them (ORCA keeps exactly the radii it is given), metres.
    pub orca_margin_m: f32,
}

impl Default for CrowdParams {
    fn default() -> Self {
        Self {
            avoid_radius_m: 0.65,
            release_radius_m: 1.0,
            max_speed_mps: 1.5,
            return_speed_mps: 0.5,
            time_horizon_s: 1.5,
            neighbour_radius_m: 2.0,
            pass_right_bias_mps: 0.2,
            orca_margin_m: 0.05,
        }
    }
}

impl CrowdParams {
    pub fn validate(&self) -> Result<(), SimError> {
        let vals = [
            self.avoid_radius_m,
            self.release_radius_m,
            self.max_speed_mps,
            self.return_speed_mps,
            self.time_horizon_s,
            self.neighbour_radius_m,
            self.pass_right_bias_mps,
            self.orca_margin_m,
        ];
        if vals.iter().any(|v| !v.is_finite() || *v < 0.0) || self.time_horizon_s <= 0.0 {
            return Err(SimError::Config(format!("crowd parameters must be finite and >= 0: {self:?}")));
        }
        if self.release_radius_m < self.avoid_radius_m {
            return Err(SimError::Config("release_radius_m must be >= avoid_radius_m".into()));
        }
        Ok(())
    }
}

/// The robot as the crowd sees it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotAgent {
    pub x: f32,
    pub y: f32,
    pub vx: f32,
    pub vy: f32,
    pub radius: f32,
}

impl RobotAgent {
    /// The robot's radius as ORCA is given it: grown by `orca_margin_m` so bodies do not graze.
    fn orca_radius(&self, p: &CrowdParams) -> f32 {
        self.radius + p.orca_margin_m
    }
}

/// The simulated humans of one environment.
#[derive(Debug, Clone)]
pub struct Crowd {
    tracks: Arc<CrowdTracks>,
    params: CrowdParams,
    humans: [Human; MAX_PEOPLE],
    active: u64,
    target: TrackSample,
    t: f64,
    people: Frame,
    grouping: Grouping,
    slot_of: [u8; MAX_PEOPLE],
    neighbours: [OrcaAgent; MAX_LINES],
    orca: Orca,
    orca_calls: u64,
}

impl Crowd {
    pub fn new(tracks: Arc<CrowdTracks>, params: CrowdParams) -> Result<Self, SimError> {
        params.validate()?;
        let mut c = Self {
            tracks,
            params,
            humans: [Human::default(); MAX_PEOPLE],
            active: 0,
            target: TrackSample::default(),
            t: 0.0,
            people: Frame::new(0.0),
            grouping: Grouping::default(),
            slot_of: [0; MAX_PEOPLE],
            neighbours: [OrcaAgent::default(); MAX_LINES],
            orca: Orca::default(),
            orca_calls: 0,
        };
        let t0 = c.tracks.start_time();
        c.reset(t0);
        Ok(c)
    }

    pub fn tracks(&self) -> &CrowdTracks {
        &self.tracks
    }

    /// Mutable tracks (copy-on-write: clones only when shared with another crowd).
    pub fn tracks_mut(&mut self) -> &mut CrowdTracks {
        Arc::make_mut(&mut self.tracks)
    }

    pub fn params(&self) -> &CrowdParams {
        &self.params
    }

    /// Everyone on track at time `t`.
    pub fn reset(&mut self, t: f64) {
        self.t = t;
        self.tracks.sample_at(t, &mut self.target);
        let mut before = TrackSample::default();
        self.tracks.sample_at(t - f64::from(DT_S), &mut before);
        self.active = self.target.present;
        for s in 0..self.tracks.track_count() {
            let h = &mut self.humans[s];
            *h = Human {
                x: self.target.x[s],
                y: self.target.y[s],
                theta: self.target.theta[s],
                ..Human::default()
            };
            if before.is_present(s) && self.target.is_present(s) {
                h.vx = (self.target.x[s] - before.x[s]) / DT_S;
                h.vy = (self.target.y[s] - before.y[s]) / DT_S;
            }
        }
        self.orca_calls = 0;
        self.refresh_frame();
    }

    /// Advances to time `t` (one step later), reacting to the robot where it now is.
    pub fn step(&mut self, t: f64, robot: &RobotAgent, world: &World) {
        let prev = self.target;
        self.tracks.sample_at(t, &mut self.target);
        self.t = t;
        let snapshot = self.humans;
        let was_active = self.active;
        self.active = self.target.present;
        let p = self.params;
        // The centre distance ORCA keeps from the robot, which no step may end inside.
        let keep = robot.orca_radius(&p) + HUMAN_RADIUS_M;
        for s in 0..self.tracks.track_count() {
            let bit = 1u64 << s;
            if self.active & bit == 0 {
                continue;
            }
            let (tx, ty) = (self.target.x[s], self.target.y[s]);
            let (tvx, tvy) = if prev.present & bit != 0 {
                ((tx - prev.x[s]) / DT_S, (ty - prev.y[s]) / DT_S)
            } else {
                (0.0, 0.0)
            };
            let mut h = snapshot[s];
            h.theta = self.target.theta[s];
            if was_active & bit == 0 {
                h = Human { x: tx, y: ty, theta: h.theta, vx: tvx, vy: tvy, mode: HumanMode::OnTrack };
                self.humans[s] = h;
                continue;
            }
            let (rdx, rdy) = (robot.x - h.x, robot.y - h.y);
            let d_robot = (rdx * rdx + rdy * rdy).sqrt();
            let avoiding =
                d_robot < p.avoid_radius_m || (h.mode != HumanMode::OnTrack && d_robot < p.release_radius_m);
            if avoiding {
                let (vx, vy) = self.avoid(s, &h, &snapshot, robot, (tx, ty), d_robot);
                let to = world.clamp_inside(h.x + vx * DT_S, h.y + vy * DT_S, HUMAN_RADIUS_M);
                let (nx, ny) = keep_off_robot((h.x, h.y), to, robot, keep, world);
                h.vx = (nx - h.x) / DT_S;
                h.vy = (ny - h.y) / DT_S;
                h.x = nx;
                h.y = ny;
                h.mode = HumanMode::Avoiding;
            } else if h.mode != HumanMode::OnTrack {
                let (ox, oy) = (tx - h.x, ty - h.y);
                let off = (ox * ox + oy * oy).sqrt();
                let reach = (p.return_speed_mps + (tvx * tvx + tvy * tvy).sqrt()) * DT_S;
                if off <= reach || !off.is_finite() {
                    h.vx = ox / DT_S;
                    h.vy = oy / DT_S;
                    h.x = tx;
                    h.y = ty;
                    h.mode = HumanMode::OnTrack;
                } else {
                    let k = reach / off;
                    h.vx = ox * k / DT_S;
                    h.vy = oy * k / DT_S;
                    h.x += ox * k;
                    h.y += oy * k;
                    h.mode = HumanMode::Returning;
                }
            } else {
                h = Human { x: tx, y: ty, theta: h.theta, vx: tvx, vy: tvy, mode: HumanMode::OnTrack };
            }
            self.humans[s] = h;
        }
        self.refresh_frame();
    }

    /// ORCA velocity for human `s`.
    fn avoid(
        &mut self,
        s: usize,
        h: &Human,
        snapshot: &[Human; MAX_PEOPLE],
        robot: &RobotAgent,
        target: (f32, f32),
        d_robot: f32,
    ) -> (f32, f32) {
        let p = self.params;
        let mut pref = Vec2::new((target.0 - h.x) / DT_S, (target.1 - h.y) / DT_S);
        if d_robot > 1e-4 {
            // Right-hand perpendicular of the direction to the robot.
            let to_robot = Vec2::new(robot.x - h.x, robot.y - h.y) / d_robot;
            pref += Vec2::new(to_robot.y, -to_robot.x) * p.pass_right_bias_mps;
        }
        let speed = pref.length();
        if speed > p.max_speed_mps {
            pref *= p.max_speed_mps / speed;
        }
        let mut n = 0;
        if d_robot > 1e-4 {
            // The robot twice: moving on at its velocity (so people anticipate it), and at rest where
            // it now is. The robot has already made this step's move and the collision check comes
            // before its next, so within this step it stands still; ORCA on the moving robot alone
            // let people walking back to their place step into a robot that was driving away from
            // them (most of the people collisions in evaluation came from behind the robot).
            for velocity in [Vec2::new(robot.vx, robot.vy), Vec2::ZERO] {
                self.neighbours[n] = OrcaAgent {
                    position: Vec2::new(robot.x, robot.y),
                    velocity,
                    radius: robot.orca_radius(&p),
                    avoidance_responsibility: 0.0,
                };
                n += 1;
            }
        }
        let r2 = p.neighbour_radius_m * p.neighbour_radius_m;
        for (j, o) in snapshot.iter().enumerate().take(self.tracks.track_count()) {
            if j == s || self.active & (1u64 << j) == 0 || n == MAX_LINES {
                continue;
            }
            let d2 = (o.x - h.x) * (o.x - h.x) + (o.y - h.y) * (o.y - h.y);
            if d2 > r2 || d2 < 1e-8 {
                continue;
            }
            let responsibility = if o.mode == HumanMode::Avoiding { 1.0 } else { 0.0 };
            self.neighbours[n] = OrcaAgent {
                position: Vec2::new(o.x, o.y),
                velocity: Vec2::new(o.vx, o.vy),
                radius: HUMAN_RADIUS_M,
                avoidance_responsibility: responsibility,
            };
            n += 1;
        }
        let me = OrcaAgent {
            position: Vec2::new(h.x, h.y),
            velocity: Vec2::new(h.vx, h.vy),
            radius: HUMAN_RADIUS_M,
            avoidance_responsibility: 1.0,
        };
        self.orca_calls += 1;
        let v = self.orca.avoiding_velocity(
            &me,
            &self.neighbours[..n],
            pref,
            p.max_speed_mps,
            DT_S,
            p.time_horizon_s,
        );
        if v.x.is_finite() && v.y.is_finite() {
            (v.x, v.y)
        } else {
            (0.0, 0.0)
        }
    }

    fn refresh_frame(&mut self) {
        self.people.clear();
        self.people.t = self.t;
        let mut labels = [0usize; MAX_PEOPLE];
        let mut n = 0;
        for s in 0..self.tracks.track_count() {
            if self.active & (1u64 << s) == 0 {
                continue;
            }
            let h = &self.humans[s];
            if self.people.push(Person::new(self.tracks.id(s), h.x, h.y, h.theta)).is_err() {
                break;
            }
            labels[n] = usize::from(self.target.label[s]);
            self.slot_of[n] = s as u8;
            n += 1;
        }
        // Cannot fail: n <= MAX_PEOPLE.
        let _ = self.grouping.set_from_labels(&labels[..n]);
    }

    /// The humans now, as a frame (ids from the recording).
    pub fn people(&self) -> &Frame {
        &self.people
    }

    /// Their ground-truth grouping (over `people()` indices).
    pub fn grouping(&self) -> &Grouping {
        &self.grouping
    }

    /// Track slot of `people()[i]`.
    pub fn slot_of(&self, i: usize) -> usize {
        usize::from(self.slot_of.get(i).copied().unwrap_or(0))
    }

    /// Human of track `slot` (meaningful when present).
    pub fn human(&self, slot: usize) -> Option<&Human> {
        if self.active & (1u64 << slot.min(63)) != 0 && slot < MAX_PEOPLE {
            self.humans.get(slot)
        } else {
            None
        }
    }

    /// Where track `slot` says the human should be now.
    pub fn track_target(&self) -> &TrackSample {
        &self.target
    }

    pub fn time(&self) -> f64 {
        self.t
    }

    /// ORCA evaluations since the last reset.
    pub fn orca_calls(&self) -> u64 {
        self.orca_calls
    }
}

/// Where a person stepping from `from` towards `to` ends, never closer to the robot's centre than
/// `keep` (ORCA's distance) or than where it began, whichever is less.
///
/// ORCA does not know the hall's walls: the step it picks may go round the robot on a wall's side,
/// and clamping that step inside the hall leaves the part that walks into the robot (CPP episode
/// 423 of evaluation seed 1: a person pressed to the wall walked back to its place into the robot
/// that had stopped, 0.495 m). Squeezed against people standing still (who take no avoidance
/// responsibility), ORCA's fallback may relax the robot's constraint too. A real person stops
/// rather than walk into a machine: the step is cut back onto that circle round the robot, or not
/// made where the circle lies outside the hall. A robot that drives into a person still collides.
fn keep_off_robot(
    from: (f32, f32),
    to: (f32, f32),
    robot: &RobotAgent,
    keep: f32,
    world: &World,
) -> (f32, f32) {
    let d = |(x, y): (f32, f32)| (x - robot.x).hypot(y - robot.y);
    let floor = keep.min(d(from));
    let d_to = d(to);
    if d_to >= floor {
        return to;
    }
    if d_to > 1e-4 {
        let k = floor / d_to;
        let onto = world.clamp_inside(
            robot.x + (to.0 - robot.x) * k,
            robot.y + (to.1 - robot.y) * k,
            HUMAN_RADIUS_M,
        );
        // Rounding may leave `onto` a hair inside the circle; only a clear miss (a wall) keeps `from`.
        if d(onto) >= floor * (1.0 - 1e-5) {
            return onto;
        }
    }
    from
}
