//! Seeded synthetic reception crowds: people standing alone and in conversational groups
//! (Kendon's F-formations), with ground-truth groups, for tests on a fresh clone and to seed the
//! crowd simulator.
//!
//! # What a scene is
//!
//! A rectangular hall `[0, width] x [0, depth]` (metres, origin in a corner) holding `N` people, ids
//! `1..=N` in frame order, of whom some stand alone (random orientation) and the rest form groups of
//! 2 to 6 arranged as one of the [`Arrangement`]s: members stand on the p-space ring around an empty
//! o-space and face its centre. Each scene is an independent draw: scene `k` has `t = k * 0.1 s`
//! (10 Hz) but is *not* a temporally coherent continuation of scene `k - 1`.
//!
//! # Density
//!
//! The hall size follows from the number of people and a Fruin level of service drawn per scene
//! from the configuration: area per person is drawn uniformly in the level's range and
//! `width * depth = N * area_per_person` (aspect ratio 1.0 to 1.6). Levels are Fruin's walkway
//! levels (J. J. Fruin, *Pedestrian Planning and Design*, 1971; also "Designing for pedestrians: a
//! level-of-service concept", HRR 355, 1971), in ft² per pedestrian: A >= 35, B 25-35, C 15-25,
//! D 10-15, E 5-10, F < 5. The thesis targets B to D and measures RICA at 22.1 ft² (level C).
//!
//! # Placement
//!
//! Entities (groups and people alone) are placed largest first by rejection sampling with a bounded
//! number of attempts. Two entities are compatible when people of different entities are at least
//! `CLEARANCE` apart, nobody stands inside another group's p-space ring (plus a margin), and two
//! groups' rings do not overlap (in the tightest rounds, by at most a fifth). When a scene cannot be
//! placed, the generator retries with a larger hall (up to the top of the level's range), tighter
//! spacing and, in the last of these rounds, semicircles closed into circles; then with a hall
//! beyond the level (`relaxed`: about 1 scene in 20 000 with the default configuration, more with
//! many large groups at level D); and finally lays the entities on a grid, which always succeeds.
//! It never loops forever and never panics.
//!
//! # Noise and determinism
//!
//! Gaussian noise is added after placement: position (per axis), body orientation, and head
//! orientation = noisy body orientation plus its own noise, so every person has a head orientation
//! (as in SALSA). Noise may put a person a few centimetres outside the hall or closer to another
//! than the placement rules allow; [`OSpace`]s are the exact pre-noise ones. The noise draws are
//! taken whatever the standard deviations are, so the same seed gives the same layout with or
//! without noise. Scene `k` of seed `s` comes from ChaCha8 seeded with
//! `s`, stream `k`: the random stream is the same on every platform and scenes can be drawn in any
//! order. Geometry uses `f32` `sin`/`cos`/`atan2` from the platform's math library, so bit identity
//! holds for one binary (as DESIGN.md requires); another OS' libm may differ in the last bit.

use core::f32::consts::{PI, TAU};
use core::fmt;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use sang_perception::{Frame, Grouping, Person, MAX_PEOPLE};

/// Time between consecutive scenes, seconds (the loop's 10 Hz).
pub const FRAME_PERIOD_S: f64 = 0.1;
/// Smallest and largest conversational group the generator makes.
pub const GROUP_SIZE_MIN: usize = 2;
pub const GROUP_SIZE_MAX: usize = 6;
/// Most groups of two or more that fit in one frame.
pub const MAX_GROUPS: usize = MAX_PEOPLE / GROUP_SIZE_MIN;

/// One square foot in square metres.
const SQ_FT_M2: f32 = 0.092_903_04;
/// Half a body's width: people's centres stay this far inside the walls.
const BODY_RADIUS: f32 = 0.25;
/// Least distance between people of different entities, centre to centre, before and after
/// tightening (strangers keep a little more than a shoulder width).
const CLEARANCE: (f32, f32) = (0.7, 0.6);
/// How far outside a group's p-space ring anybody else must stand, before and after tightening.
const OSPACE_MARGIN: (f32, f32) = (0.35, 0.25);
/// Two groups' centres are at least this fraction of the sum of their ring radii apart, before and
/// after tightening (1 = rings disjoint; below 1 the rings may interleave a little, never the bodies).
const RING_SEPARATION: (f32, f32) = (1.0, 0.8);
/// Group geometry is scaled by 1.0 down to this factor when the hall is tight (people in denser
/// crowds stand closer), never below the per-shape floors.
const TIGHTEST_SCALE: f32 = 0.8;
/// Random positions tried per entity before a round is given up.
const ATTEMPTS: usize = 300;
/// Rounds whose hall stays within the drawn level (area per person rising to the level's top).
const LEVEL_ROUNDS: usize = 8;
/// From this round on, semicircles close into circles (more compact, as in a packed room).
const COMPACT_FROM_ROUND: usize = 5;
/// Rounds with a hall beyond the level, each 15 % larger, before the grid fallback.
const RELAXED_ROUNDS: usize = 6;
const RELAXED_GROWTH: f32 = 1.15;
/// Hall aspect ratio (width / depth) range.
const ASPECT: (f32, f32) = (1.0, 1.6);
/// Relative frequency of group sizes 2..=6: small groups dominate free-forming gatherings
/// (Coleman & James 1961; SALSA and RICA are mostly pairs and triads).
const SIZE_WEIGHTS: [f32; GROUP_SIZE_MAX + 1] = [0.0, 0.0, 0.36, 0.26, 0.18, 0.12, 0.08];

/// Fruin's walkway level of service: the crowd densities a reception ranges over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FruinLevel {
    /// 25-35 ft² (2.32-3.25 m²) per person: free circulation, minor conflicts.
    B,
    /// 15-25 ft² (1.39-2.32 m²) per person: some restriction (RICA's 22.1 ft² is here).
    C,
    /// 10-15 ft² (0.93-1.39 m²) per person: most movement restricted.
    D,
}

impl FruinLevel {
    pub const ALL: [FruinLevel; 3] = [FruinLevel::B, FruinLevel::C, FruinLevel::D];

    /// Area per person, m², as `[low, high)`.
    pub fn area_per_person_m2(self) -> (f32, f32) {
        let (lo, hi) = match self {
            FruinLevel::B => (25.0, 35.0),
            FruinLevel::C => (15.0, 25.0),
            FruinLevel::D => (10.0, 15.0),
        };
        (lo * SQ_FT_M2, hi * SQ_FT_M2)
    }

    /// The level whose range holds `m2` per person, if it is one of B, C or D.
    pub fn of_area_per_person(m2: f32) -> Option<FruinLevel> {
        Self::ALL.into_iter().find(|l| {
            let (lo, hi) = l.area_per_person_m2();
            (lo..hi).contains(&m2)
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            FruinLevel::B => "B",
            FruinLevel::C => "C",
            FruinLevel::D => "D",
        }
    }
}

impl fmt::Display for FruinLevel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The F-formation a group stands in (the types of Marshall et al. and the RICA annotation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Arrangement {
    /// Two people facing each other.
    VisAVis,
    /// Two people with bodies at 90°, facing a common point.
    LShape,
    /// Two people shoulder to shoulder, facing a point in front of them.
    SideBySide,
    /// 3-6 people evenly around a circle, facing its centre.
    Circular,
    /// Three people at the corners of an acute triangle, facing its circumcentre.
    Triangular,
    /// Four people as two facing pairs at the corners of a rectangle, facing its centre.
    Rectangular,
    /// 3-6 people on a half circle facing its centre, one side open.
    Semicircular,
}

impl Arrangement {
    pub const ALL: [Arrangement; 7] = [
        Arrangement::VisAVis,
        Arrangement::LShape,
        Arrangement::SideBySide,
        Arrangement::Circular,
        Arrangement::Triangular,
        Arrangement::Rectangular,
        Arrangement::Semicircular,
    ];

    /// Group sizes the arrangement is made for, inclusive.
    pub fn sizes(self) -> (usize, usize) {
        match self {
            Arrangement::VisAVis | Arrangement::LShape | Arrangement::SideBySide => (2, 2),
            Arrangement::Triangular => (3, 3),
            Arrangement::Rectangular => (4, 4),
            Arrangement::Circular | Arrangement::Semicircular => (3, 6),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Arrangement::VisAVis => "vis-a-vis",
            Arrangement::LShape => "L-shape",
            Arrangement::SideBySide => "side-by-side",
            Arrangement::Circular => "circular",
            Arrangement::Triangular => "triangular",
            Arrangement::Rectangular => "rectangular",
            Arrangement::Semicircular => "semicircular",
        }
    }

    /// Draws an arrangement for a group of `size` (2..=6), weighted towards the shape most
    /// characteristic of that size.
    fn draw(size: usize, rng: &mut ChaCha8Rng) -> Arrangement {
        use Arrangement::*;
        let choices: &[(Arrangement, f32)] = match size {
            2 => &[(VisAVis, 0.4), (LShape, 0.3), (SideBySide, 0.3)],
            3 => &[(Triangular, 0.4), (Circular, 0.3), (Semicircular, 0.3)],
            4 => &[(Rectangular, 0.4), (Circular, 0.35), (Semicircular, 0.25)],
            _ => &[(Circular, 0.6), (Semicircular, 0.4)],
        };
        let total: f32 = choices.iter().map(|c| c.1).sum();
        let mut u = rng.random::<f32>() * total;
        for &(a, w) in choices {
            if u < w {
                return a;
            }
            u -= w;
        }
        // Rounding can leave `u` a hair above the last weight.
        choices.last().map_or(Circular, |c| c.0)
    }
}

impl fmt::Display for Arrangement {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A configuration the generator cannot satisfy.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("people_min must be at least 1")]
    NoPeople,
    #[error("people_min {min} is larger than people_max {max}")]
    PeopleRange { min: usize, max: usize },
    #[error("people_max {max} exceeds the frame capacity of {capacity}")]
    TooManyPeople { max: usize, capacity: usize },
    #[error(
        "group sizes {min}..={max} must be a non-empty range within {GROUP_SIZE_MIN}..={GROUP_SIZE_MAX}"
    )]
    GroupSizes { min: usize, max: usize },
    #[error("alone_fraction {0} is not within 0..=1")]
    AloneFraction(f32),
    #[error("service_levels is empty")]
    NoServiceLevel,
    #[error("{name} {value} must be finite and non-negative")]
    Noise { name: &'static str, value: f32 },
}

/// What crowds to generate. [`Default`] is a reception: 6 to 24 people, a fifth of them alone,
/// Fruin levels B to D, SALSA-like measurement noise.
#[derive(Debug, Clone, PartialEq)]
pub struct CrowdConfig {
    /// Number of people per scene, drawn uniformly in `people_min..=people_max`.
    pub people_min: usize,
    pub people_max: usize,
    /// Group sizes, within 2..=6. People left over when the rest cannot make a group stand alone.
    pub group_size_min: usize,
    pub group_size_max: usize,
    /// Probability that a person stands alone.
    pub alone_fraction: f32,
    /// Levels drawn from uniformly per scene (a level listed twice is drawn twice as often).
    pub service_levels: Vec<FruinLevel>,
    /// Standard deviation of the position noise per axis, metres.
    pub position_noise_m: f32,
    /// Standard deviation of the body orientation noise, radians.
    pub orientation_noise_rad: f32,
    /// Standard deviation of the head orientation around the (noisy) body orientation, radians.
    pub head_noise_rad: f32,
}

impl Default for CrowdConfig {
    fn default() -> Self {
        Self {
            people_min: 6,
            people_max: 24,
            group_size_min: GROUP_SIZE_MIN,
            group_size_max: GROUP_SIZE_MAX,
            alone_fraction: 0.2,
            service_levels: FruinLevel::ALL.to_vec(),
            position_noise_m: 0.07,
            orientation_noise_rad: 10f32.to_radians(),
            head_noise_rad: 8f32.to_radians(),
        }
    }
}

impl CrowdConfig {
    /// The same configuration with every noise set to zero: exact F-formation geometry.
    pub fn noiseless(mut self) -> Self {
        self.position_noise_m = 0.0;
        self.orientation_noise_rad = 0.0;
        self.head_noise_rad = 0.0;
        self
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.people_min == 0 {
            return Err(ConfigError::NoPeople);
        }
        if self.people_min > self.people_max {
            return Err(ConfigError::PeopleRange { min: self.people_min, max: self.people_max });
        }
        if self.people_max > MAX_PEOPLE {
            return Err(ConfigError::TooManyPeople { max: self.people_max, capacity: MAX_PEOPLE });
        }
        let (gmin, gmax) = (self.group_size_min, self.group_size_max);
        if gmin < GROUP_SIZE_MIN || gmax > GROUP_SIZE_MAX || gmin > gmax {
            return Err(ConfigError::GroupSizes { min: gmin, max: gmax });
        }
        // `contains` is false for NaN, so NaN is rejected too.
        if !(0.0..=1.0).contains(&self.alone_fraction) {
            return Err(ConfigError::AloneFraction(self.alone_fraction));
        }
        if self.service_levels.is_empty() {
            return Err(ConfigError::NoServiceLevel);
        }
        for (name, value) in [
            ("position_noise_m", self.position_noise_m),
            ("orientation_noise_rad", self.orientation_noise_rad),
            ("head_noise_rad", self.head_noise_rad),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ConfigError::Noise { name, value });
            }
        }
        Ok(())
    }
}

/// The o-space of one group before noise: its centre and the radius of the p-space ring the
/// members stand on (their largest distance from the centre; the empty o-space lies within).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OSpace {
    /// Canonical group label (as in [`Grouping::labels`]).
    pub label: usize,
    pub x: f32,
    pub y: f32,
    pub radius: f32,
}

/// The arrangement of every group of two or more, as `(group label, arrangement)` in label order,
/// with each group's [`OSpace`]. Fixed capacity; dereferences to a slice. People alone have none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arrangements {
    count: usize,
    items: [(usize, Arrangement); MAX_GROUPS],
    ospaces: [OSpace; MAX_GROUPS],
}

impl Default for Arrangements {
    fn default() -> Self {
        Self {
            count: 0,
            items: [(0, Arrangement::Circular); MAX_GROUPS],
            ospaces: [OSpace::default(); MAX_GROUPS],
        }
    }
}

impl Arrangements {
    pub fn as_slice(&self) -> &[(usize, Arrangement)] {
        &self.items[..self.count]
    }

    /// O-spaces in the same order as [`Self::as_slice`].
    pub fn ospaces(&self) -> &[OSpace] {
        &self.ospaces[..self.count]
    }

    /// Arrangement of group `label`, `None` for a person alone.
    pub fn get(&self, label: usize) -> Option<Arrangement> {
        self.as_slice().iter().find(|(l, _)| *l == label).map(|&(_, a)| a)
    }

    pub fn ospace(&self, label: usize) -> Option<OSpace> {
        self.ospaces().iter().find(|o| o.label == label).copied()
    }

    /// Appends, ignoring a push beyond capacity (cannot happen: a frame holds at most
    /// `MAX_GROUPS` groups of two or more).
    fn push(&mut self, label: usize, arrangement: Arrangement, ospace: OSpace) {
        if self.count < MAX_GROUPS {
            self.items[self.count] = (label, arrangement);
            self.ospaces[self.count] = ospace;
            self.count += 1;
        }
    }
}

impl core::ops::Deref for Arrangements {
    type Target = [(usize, Arrangement)];
    fn deref(&self) -> &Self::Target {
        self.as_slice()
    }
}

impl<'a> IntoIterator for &'a Arrangements {
    type Item = &'a (usize, Arrangement);
    type IntoIter = core::slice::Iter<'a, (usize, Arrangement)>;
    fn into_iter(self) -> Self::IntoIter {
        self.as_slice().iter()
    }
}

/// One generated scene with its ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyntheticScene {
    /// `index * 0.1` s; also `frame.t`.
    pub t: f64,
    /// People with ids `1..=N`, positions in the hall, body and head orientation (noise applied).
    pub frame: Frame,
    /// Ground truth over `frame.people()` indices; people alone are groups of one.
    pub grouping: Grouping,
    /// The level of service drawn for this scene.
    pub level: FruinLevel,
    /// Hall `(width, depth)`, metres; people stand in `[0, width] x [0, depth]` before noise.
    pub hall: (f32, f32),
    /// F-formation and o-space of every group of two or more.
    pub arrangements: Arrangements,
    /// Placement had to leave the level's density range (a larger hall or the grid fallback).
    pub relaxed: bool,
}

impl SyntheticScene {
    /// The scene's people moved so that their centroid is the origin (ids, orientations and heads
    /// kept): a crowd to place around a sensor. Allocates; for tests and benches.
    pub fn people_about_centroid(&self) -> Vec<Person> {
        let f = self.frame.people();
        let n = f.len().max(1) as f32;
        let (mx, my) = f.iter().fold((0.0, 0.0), |(x, y), p| (x + p.x / n, y + p.y / n));
        f.iter()
            .map(|p| {
                let q = Person::new(p.id, p.x - mx, p.y - my, p.theta);
                if p.has_head() {
                    q.with_head(p.theta_head)
                } else {
                    q
                }
            })
            .collect()
    }

    /// The floor people's centres stand on before noise, `(x_min, y_min, x_max, y_max)`: the hall
    /// less half a body's width on every side. The navigation hall is built around this floor
    /// (`sang_drivers::sim::World::around`) rather than around where this draw's people happen to
    /// stand, so it holds the people at the drawn level of service: built around their bounding
    /// box, the CPP hall was a level denser than drawn (median 1.33 m² per person, a fifth of the
    /// scenes beyond level D).
    pub fn floor(&self) -> [f32; 4] {
        [BODY_RADIUS, BODY_RADIUS, self.hall.0 - BODY_RADIUS, self.hall.1 - BODY_RADIUS]
    }

    /// Hall area per person, m² (what the level of service measures).
    pub fn area_per_person(&self) -> f32 {
        let n = self.frame.len().max(1) as f32;
        self.hall.0 * self.hall.1 / n
    }
}

/// Draws scenes from a validated configuration; scene `k` depends only on the seed and `k`.
#[derive(Debug, Clone)]
pub struct CrowdGenerator {
    config: CrowdConfig,
    seed: u64,
    next: u64,
}

impl CrowdGenerator {
    pub fn new(config: CrowdConfig, seed: u64) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(Self { config, seed, next: 0 })
    }

    pub fn config(&self) -> &CrowdConfig {
        &self.config
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The next scene: index 0, 1, 2, ...
    pub fn next_scene(&mut self) -> SyntheticScene {
        let s = self.scene(self.next);
        self.next = self.next.wrapping_add(1);
        s
    }

    /// Scene `index` of this seed, independent of which scenes were drawn before.
    pub fn scene(&self, index: u64) -> SyntheticScene {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(index);
        build_scene(&self.config, &mut rng, index as f64 * FRAME_PERIOD_S)
    }
}

impl Iterator for CrowdGenerator {
    type Item = SyntheticScene;
    fn next(&mut self) -> Option<SyntheticScene> {
        Some(self.next_scene())
    }
}

/// `frames` scenes of `seed`. An invalid configuration gives no scenes: call
/// [`CrowdConfig::validate`] (or use [`CrowdGenerator::new`]) to learn why.
pub fn generate(config: &CrowdConfig, seed: u64, frames: usize) -> Vec<SyntheticScene> {
    match CrowdGenerator::new(config.clone(), seed) {
        Ok(g) => g.take(frames).collect(),
        Err(_) => Vec::new(),
    }
}

// ---------------------------------------------------------------------------------------------
// Generation internals. Everything is fixed-size: at most MAX_PEOPLE people and entities.

type P2 = [f32; 2];

fn uniform(rng: &mut ChaCha8Rng, lo: f32, hi: f32) -> f32 {
    lo + (hi - lo) * rng.random::<f32>()
}

fn normal(rng: &mut ChaCha8Rng) -> f32 {
    StandardNormal.sample(rng)
}

fn dist(a: P2, b: P2) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Who stands together: entity sizes (1 = alone) with the groups' arrangements, groups first.
#[derive(Clone, Copy)]
struct Composition {
    n_people: usize,
    n_entities: usize,
    size: [usize; MAX_PEOPLE],
    arrangement: [Option<Arrangement>; MAX_PEOPLE],
}

fn draw_composition(config: &CrowdConfig, rng: &mut ChaCha8Rng) -> Composition {
    // u32 ranges keep the draw identical on 32- and 64-bit targets.
    let span = (config.people_max - config.people_min) as u32;
    let n = (config.people_min + rng.random_range(0..=span) as usize).min(MAX_PEOPLE);
    let mut alone = (0..n).filter(|_| rng.random::<f32>() < config.alone_fraction).count();
    let (gmin, gmax) = (config.group_size_min, config.group_size_max);
    let mut c =
        Composition { n_people: n, n_entities: 0, size: [0; MAX_PEOPLE], arrangement: [None; MAX_PEOPLE] };
    let mut rest = n - alone;
    while rest >= gmin && c.n_entities < MAX_PEOPLE {
        let hi = gmax.min(rest);
        let total: f32 = SIZE_WEIGHTS[gmin..=hi].iter().sum();
        let mut u = rng.random::<f32>() * total;
        let mut s = hi;
        for (k, &w) in SIZE_WEIGHTS.iter().enumerate().take(hi + 1).skip(gmin) {
            if u < w {
                s = k;
                break;
            }
            u -= w;
        }
        // Absorb a remainder too small to be a group rather than leave someone alone uninvited.
        let r = rest - s;
        if r > 0 && r < gmin && s + r <= gmax {
            s += r;
        }
        c.size[c.n_entities] = s;
        c.arrangement[c.n_entities] = Some(Arrangement::draw(s, rng));
        c.n_entities += 1;
        rest -= s;
    }
    alone += rest;
    for _ in 0..alone {
        if c.n_entities < MAX_PEOPLE {
            c.size[c.n_entities] = 1;
            c.n_entities += 1;
        }
    }
    c
}

/// An entity in its own frame: members around the o-space centre at the origin.
#[derive(Clone, Copy)]
struct Shape {
    n: usize,
    pts: [P2; GROUP_SIZE_MAX],
    /// p-space ring radius (largest member distance from the centre); 0 for a person alone.
    ring: f32,
    group: bool,
}

impl Shape {
    fn from_points(pts_in: &[P2], group: bool) -> Shape {
        let mut pts = [[0.0; 2]; GROUP_SIZE_MAX];
        let n = pts_in.len().min(GROUP_SIZE_MAX);
        pts[..n].copy_from_slice(&pts_in[..n]);
        let ring = pts[..n].iter().map(|p| p[0].hypot(p[1])).fold(0.0, f32::max);
        Shape { n, pts, ring, group }
    }

    fn on_circle(r: f32, angles: &[f32]) -> Shape {
        let mut pts = [[0.0; 2]; GROUP_SIZE_MAX];
        for (p, &a) in pts.iter_mut().zip(angles) {
            let (s, c) = a.sin_cos();
            *p = [r * c, r * s];
        }
        Shape::from_points(&pts[..angles.len().min(GROUP_SIZE_MAX)], true)
    }
}

/// Geometry of one arrangement. `scale` (1 down to `TIGHTEST_SCALE`) shrinks the conversational
/// distances in tight halls; the floors keep neighbours at least ~0.55-0.6 m apart.
fn draw_shape(arrangement: Arrangement, n: usize, scale: f32, rng: &mut ChaCha8Rng) -> Shape {
    let mut draw = |lo: f32, hi: f32, floor: f32| (uniform(rng, lo, hi) * scale).max(floor);
    match arrangement {
        Arrangement::VisAVis => {
            // Face to face at 0.8-1.2 m: Hall's personal distance, typical of standing talk.
            let d = draw(0.8, 1.2, 0.6);
            Shape::from_points(&[[-d / 2.0, 0.0], [d / 2.0, 0.0]], true)
        }
        Arrangement::LShape => {
            // Each 0.5-0.8 m from the common point, bodies at right angles (0.71-1.13 m apart).
            let a = draw(0.5, 0.8, 0.45);
            let b = draw(0.5, 0.8, 0.45);
            Shape::from_points(&[[a, 0.0], [0.0, b]], true)
        }
        Arrangement::SideBySide => {
            // Shoulder to shoulder 0.6-0.8 m apart, facing a point 0.6-0.9 m in front (each turns
            // in by 18-34°; each stands 0.67-0.98 m from it, about GCFF's 0.7 m stride).
            let w = draw(0.6, 0.8, 0.55);
            let f = draw(0.6, 0.9, 0.5);
            Shape::from_points(&[[-w / 2.0, -f], [w / 2.0, -f]], true)
        }
        Arrangement::Rectangular => {
            // Two pairs facing each other: 0.6-0.8 m within a pair, 0.9-1.3 m across.
            let w = draw(0.6, 0.8, 0.55);
            let h = draw(0.9, 1.3, 0.7);
            let (x, y) = (w / 2.0, h / 2.0);
            Shape::from_points(&[[-x, -y], [x, -y], [x, y], [-x, y]], true)
        }
        Arrangement::Triangular => {
            // An acute triangle: arcs between members 100-140° (the third 80-160°), mean side
            // 0.8-1.2 m, shortest side at least 0.55 m.
            let g1 = uniform(rng, 100.0, 140.0).to_radians();
            let g2 = uniform(rng, 100.0, 140.0).to_radians();
            let g3 = TAU - g1 - g2;
            let chord = |g: f32| 2.0 * (g / 2.0).sin();
            let mean = (chord(g1) + chord(g2) + chord(g3)) / 3.0;
            let shortest = chord(g1).min(chord(g2)).min(chord(g3));
            let d = (uniform(rng, 0.8, 1.2) * scale).max(0.7);
            let r = (d / mean).max(0.55 / shortest);
            Shape::on_circle(r, &[0.0, g1, g1 + g2])
        }
        Arrangement::Circular => {
            // Evenly around the circle (each slot jittered by up to 10 % of the spacing),
            // neighbours 0.8-1.2 m apart: radius 0.46-0.69 m for three, 0.8-1.2 m for six.
            let n = n.clamp(3, GROUP_SIZE_MAX);
            let step = TAU / n as f32;
            let d = (uniform(rng, 0.8, 1.2) * scale).max(0.7);
            let r = d / (2.0 * (step / 2.0).sin());
            let mut angles = [0.0; GROUP_SIZE_MAX];
            for (k, a) in angles.iter_mut().enumerate().take(n) {
                *a = k as f32 * step + uniform(rng, -0.1, 0.1) * step;
            }
            Shape::on_circle(r, &angles[..n])
        }
        Arrangement::Semicircular => {
            // A 170-190° arc, open towards +y before rotation, neighbours 0.7-1.0 m apart:
            // radius about 0.5-0.7 m for three, 1.1-1.6 m for six.
            let n = n.clamp(3, GROUP_SIZE_MAX);
            let span = PI + uniform(rng, -0.15, 0.15);
            let step = span / (n - 1) as f32;
            let d = (uniform(rng, 0.7, 1.0) * scale).max(0.6);
            let r = d / (2.0 * (step / 2.0).sin());
            let mut angles = [0.0; GROUP_SIZE_MAX];
            for (k, a) in angles.iter_mut().enumerate().take(n) {
                *a = -PI / 2.0 - span / 2.0 + k as f32 * step;
            }
            Shape::on_circle(r, &angles[..n])
        }
    }
}

/// How tightly entities may be packed in one placement round.
#[derive(Clone, Copy)]
struct Spacing {
    scale: f32,
    clearance: f32,
    margin: f32,
    rings: f32,
}

impl Spacing {
    /// `tight` from 0 (roomy) to 1 (tightest).
    fn at(tight: f32) -> Spacing {
        let lerp = |(a, b): (f32, f32)| a + (b - a) * tight;
        Spacing {
            scale: lerp((1.0, TIGHTEST_SCALE)),
            clearance: lerp(CLEARANCE),
            margin: lerp(OSPACE_MARGIN),
            rings: lerp(RING_SEPARATION),
        }
    }
}

/// Placed people and o-spaces (before noise).
struct Layout {
    hall: (f32, f32),
    n: usize,
    pos: [P2; MAX_PEOPLE],
    theta: [f32; MAX_PEOPLE],
    entity: [usize; MAX_PEOPLE],
    /// Per entity: o-space centre and ring radius (groups only).
    centre: [P2; MAX_PEOPLE],
    ring: [f32; MAX_PEOPLE],
    group: [bool; MAX_PEOPLE],
}

impl Layout {
    fn new(hall: (f32, f32)) -> Layout {
        Layout {
            hall,
            n: 0,
            pos: [[0.0; 2]; MAX_PEOPLE],
            theta: [0.0; MAX_PEOPLE],
            entity: [0; MAX_PEOPLE],
            centre: [[0.0; 2]; MAX_PEOPLE],
            ring: [0.0; MAX_PEOPLE],
            group: [false; MAX_PEOPLE],
        }
    }

    /// Whether `shape` with its o-space centre at `c` and members at `pts` (world frame) fits with the
    /// entities already `placed`.
    fn fits(&self, shape: &Shape, c: P2, pts: &[P2], placed: &[usize], sp: Spacing) -> bool {
        let (w, d) = self.hall;
        let inside = |p: &P2| {
            (BODY_RADIUS..=w - BODY_RADIUS).contains(&p[0]) && (BODY_RADIUS..=d - BODY_RADIUS).contains(&p[1])
        };
        if !pts.iter().all(inside) {
            return false;
        }
        if shape.group && !((0.0..=w).contains(&c[0]) && (0.0..=d).contains(&c[1])) {
            return false;
        }
        for i in 0..self.n {
            let q = self.pos[i];
            if pts.iter().any(|p| dist(*p, q) < sp.clearance) {
                return false;
            }
            if shape.group && dist(c, q) < shape.ring + sp.margin {
                return false;
            }
        }
        for &e in placed {
            if !self.group[e] {
                continue;
            }
            let ce = self.centre[e];
            if pts.iter().any(|p| dist(*p, ce) < self.ring[e] + sp.margin) {
                return false;
            }
            if shape.group && dist(c, ce) < (shape.ring + self.ring[e]) * sp.rings {
                return false;
            }
        }
        true
    }

    fn add(&mut self, e: usize, shape: &Shape, c: P2, pts: &[P2], rng: &mut ChaCha8Rng) {
        self.centre[e] = c;
        self.ring[e] = shape.ring;
        self.group[e] = shape.group;
        for p in pts {
            if self.n >= MAX_PEOPLE {
                return;
            }
            // Members face the o-space centre; a person alone faces anywhere.
            self.theta[self.n] =
                if shape.group { (c[1] - p[1]).atan2(c[0] - p[0]) } else { uniform(rng, -PI, PI) };
            self.pos[self.n] = *p;
            self.entity[self.n] = e;
            self.n += 1;
        }
    }
}

/// `shape`'s members turned by `phi` around `c`.
fn world_points(shape: &Shape, c: P2, phi: f32) -> [P2; GROUP_SIZE_MAX] {
    let (s, co) = phi.sin_cos();
    let mut out = [[0.0; 2]; GROUP_SIZE_MAX];
    for (o, p) in out.iter_mut().zip(&shape.pts[..shape.n]) {
        *o = [c[0] + co * p[0] - s * p[1], c[1] + s * p[0] + co * p[1]];
    }
    out
}

fn draw_shapes(comp: &Composition, scale: f32, rng: &mut ChaCha8Rng) -> [Shape; MAX_PEOPLE] {
    let alone = Shape::from_points(&[[0.0, 0.0]], false);
    let mut shapes = [alone; MAX_PEOPLE];
    for (e, shape) in shapes.iter_mut().enumerate().take(comp.n_entities) {
        if let Some(a) = comp.arrangement[e] {
            *shape = draw_shape(a, comp.size[e], scale, rng);
        }
    }
    shapes
}

/// Semicircles closed into circles: the same people in about half the floor area.
fn compacted(comp: &Composition) -> Composition {
    let mut c = *comp;
    for a in c.arrangement.iter_mut() {
        if *a == Some(Arrangement::Semicircular) {
            *a = Some(Arrangement::Circular);
        }
    }
    c
}

/// Hall of `area` m² with the given aspect ratio, made less elongated if its short side could not
/// hold an entity of extent `need`; `None` when even a square is too small.
fn hall_for(area: f32, aspect: f32, need: f32) -> Option<(f32, f32)> {
    if need * need > area {
        return None;
    }
    let width = (area * aspect).sqrt();
    let depth = area / width;
    if depth >= need {
        Some((width, depth))
    } else {
        Some((area / need, need))
    }
}

/// One round of rejection sampling; `None` when some entity found no place in `ATTEMPTS` tries.
fn try_round(
    comp: &Composition,
    area_per_person: f32,
    aspect: f32,
    sp: Spacing,
    rng: &mut ChaCha8Rng,
) -> Option<Layout> {
    let shapes = draw_shapes(comp, sp.scale, rng);
    let shapes = &shapes[..comp.n_entities];
    let max_ring = shapes.iter().map(|s| s.ring).fold(0.0, f32::max);
    let hall = hall_for(comp.n_people as f32 * area_per_person, aspect, 2.0 * (max_ring + BODY_RADIUS))?;
    // Largest first: big o-spaces are the hard ones to fit. Ties keep entity order (stable sort).
    let mut order = [0usize; MAX_PEOPLE];
    for (i, o) in order.iter_mut().enumerate() {
        *o = i;
    }
    let order = &mut order[..comp.n_entities];
    order.sort_by(|&a, &b| shapes[b].ring.total_cmp(&shapes[a].ring));
    let mut layout = Layout::new(hall);
    for (k, &e) in order.iter().enumerate() {
        let shape = &shapes[e];
        let mut done = false;
        for _ in 0..ATTEMPTS {
            let c = [uniform(rng, 0.0, hall.0), uniform(rng, 0.0, hall.1)];
            let phi = uniform(rng, -PI, PI);
            let pts = world_points(shape, c, phi);
            if layout.fits(shape, c, &pts[..shape.n], &order[..k], sp) {
                layout.add(e, shape, c, &pts[..shape.n], rng);
                done = true;
                break;
            }
        }
        if !done {
            return None;
        }
    }
    Some(layout)
}

/// Last resort, always succeeds: one entity per square cell, cells large enough that no rule can
/// be broken, the hall at least as large as the level's largest.
fn grid_layout(comp: &Composition, area_per_person: f32, aspect: f32, rng: &mut ChaCha8Rng) -> Layout {
    let sp = Spacing::at(0.0);
    let shapes = draw_shapes(comp, sp.scale, rng);
    let shapes = &shapes[..comp.n_entities];
    let max_ring = shapes.iter().map(|s| s.ring).fold(0.0, f32::max);
    // Neighbouring centres are >= cell apart, so members of different cells are >= cell - 2 max_ring
    // apart and >= cell - max_ring from another o-space centre; walls are >= cell / 2 - max_ring away.
    let cell = 2.0 * max_ring + sp.clearance.max(sp.margin).max(2.0 * BODY_RADIUS) + 0.01;
    let e = comp.n_entities.max(1);
    let mut cols = 1;
    while cols * cols < e {
        cols += 1;
    }
    let rows = e.div_ceil(cols);
    let area = comp.n_people as f32 * area_per_person;
    let width = (area * aspect).sqrt();
    let hall = ((cols as f32 * cell).max(width), (rows as f32 * cell).max(area / width));
    let mut layout = Layout::new(hall);
    for (k, shape) in shapes.iter().enumerate() {
        let c = [((k % cols) as f32 + 0.5) * cell, ((k / cols) as f32 + 0.5) * cell];
        let pts = world_points(shape, c, uniform(rng, -PI, PI));
        layout.add(k, shape, c, &pts[..shape.n], rng);
    }
    layout
}

fn build_scene(config: &CrowdConfig, rng: &mut ChaCha8Rng, t: f64) -> SyntheticScene {
    let levels = &config.service_levels;
    let level = if levels.is_empty() {
        FruinLevel::C
    } else {
        levels[(rng.random_range(0..levels.len() as u32) as usize).min(levels.len() - 1)]
    };
    let comp = draw_composition(config, rng);
    let (lo, hi) = level.area_per_person_m2();
    let a0 = uniform(rng, lo, hi);
    // Stay strictly below the next sparser level's lower bound.
    let a_max = lo + (hi - lo) * 0.999;
    let aspect = uniform(rng, ASPECT.0, ASPECT.1);

    let compact = compacted(&comp);
    let mut found = None;
    for k in 0..LEVEL_ROUNDS {
        let tight = k as f32 / (LEVEL_ROUNDS - 1) as f32;
        let a = a0 + (a_max - a0) * tight;
        let c = if k >= COMPACT_FROM_ROUND { &compact } else { &comp };
        if let Some(l) = try_round(c, a, aspect, Spacing::at(tight), rng) {
            found = Some((l, c, false));
            break;
        }
    }
    if found.is_none() {
        let mut a = a_max;
        for _ in 0..RELAXED_ROUNDS {
            a *= RELAXED_GROWTH;
            if let Some(l) = try_round(&compact, a, aspect, Spacing::at(1.0), rng) {
                found = Some((l, &compact, true));
                break;
            }
        }
    }
    let (layout, comp, relaxed) = match found {
        Some(f) => f,
        None => (grid_layout(&compact, a_max, aspect, rng), &compact, true),
    };
    finish_scene(comp, &layout, config, level, relaxed, rng, t)
}

/// Shuffles the people (so frame order tells nothing about groups), adds noise, numbers them
/// `1..=N` and derives the ground truth.
fn finish_scene(
    comp: &Composition,
    layout: &Layout,
    config: &CrowdConfig,
    level: FruinLevel,
    relaxed: bool,
    rng: &mut ChaCha8Rng,
    t: f64,
) -> SyntheticScene {
    let n = layout.n;
    let mut order = [0usize; MAX_PEOPLE];
    for (i, o) in order.iter_mut().enumerate() {
        *o = i;
    }
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i as u32) as usize;
        order.swap(i, j.min(i));
    }
    let mut frame = Frame::new(t);
    let mut labels = [0usize; MAX_PEOPLE];
    for (slot, &i) in order[..n].iter().enumerate() {
        // Always draw all four so the layout does not depend on the noise levels.
        let (zx, zy, zt, zh) = (normal(rng), normal(rng), normal(rng), normal(rng));
        let [x, y] = layout.pos[i];
        let theta = layout.theta[i] + config.orientation_noise_rad * zt;
        let p = Person::new(
            slot as u32 + 1,
            x + config.position_noise_m * zx,
            y + config.position_noise_m * zy,
            theta,
        )
        .with_head(theta + config.head_noise_rad * zh);
        // Cannot fail: n <= people_max <= MAX_PEOPLE; a refusal would show in the frame's flag.
        if frame.push(p).is_err() {
            break;
        }
        labels[slot] = layout.entity[i];
    }
    let n = frame.len();
    let grouping = Grouping::from_labels(&labels[..n]).unwrap_or_default();

    // Canonical label of each entity = label of its first person in frame order.
    let mut arrangements = Arrangements::default();
    let mut label_entity = [usize::MAX; MAX_PEOPLE];
    for (slot, &l) in grouping.labels().iter().enumerate() {
        let l = usize::from(l);
        if l < MAX_PEOPLE && label_entity[l] == usize::MAX {
            label_entity[l] = labels[slot];
        }
    }
    for (label, &e) in label_entity.iter().enumerate().take(grouping.group_count()) {
        if e >= comp.n_entities {
            continue;
        }
        if let Some(a) = comp.arrangement[e] {
            let [x, y] = layout.centre[e];
            arrangements.push(label, a, OSpace { label, x, y, radius: layout.ring[e] });
        }
    }
    SyntheticScene { t, frame, grouping, level, hall: layout.hall, arrangements, relaxed }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The placement rules, checked independently of `Layout::fits`.
    fn assert_rules(l: &Layout, sp: Spacing) {
        let (w, d) = l.hall;
        for i in 0..l.n {
            let p = l.pos[i];
            assert!(p[0] >= BODY_RADIUS - 1e-4 && p[0] <= w - BODY_RADIUS + 1e-4, "x {p:?} in {w}");
            assert!(p[1] >= BODY_RADIUS - 1e-4 && p[1] <= d - BODY_RADIUS + 1e-4, "y {p:?} in {d}");
            for j in 0..l.n {
                let (ei, ej) = (l.entity[i], l.entity[j]);
                if ei == ej {
                    continue;
                }
                assert!(dist(p, l.pos[j]) >= sp.clearance - 1e-4);
                if l.group[ej] {
                    assert!(dist(p, l.centre[ej]) >= l.ring[ej] + sp.margin - 1e-4);
                    if l.group[ei] {
                        let sep = dist(l.centre[ei], l.centre[ej]);
                        assert!(sep >= (l.ring[ei] + l.ring[ej]) * sp.rings - 1e-4);
                    }
                }
            }
        }
    }

    #[test]
    fn grid_fallback_always_fits_and_keeps_the_rules() {
        let config = CrowdConfig {
            people_min: MAX_PEOPLE,
            people_max: MAX_PEOPLE,
            group_size_min: 5,
            group_size_max: 6,
            alone_fraction: 0.1,
            ..CrowdConfig::default()
        };
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let comp = draw_composition(&config, &mut rng);
            // Far too small an area: the grid grows the hall as it needs.
            let l = grid_layout(&comp, 0.1, 1.3, &mut rng);
            assert_eq!(l.n, MAX_PEOPLE);
            assert_rules(&l, Spacing::at(0.0));
            let s = finish_scene(&comp, &l, &config, FruinLevel::D, true, &mut rng, 0.0);
            assert_eq!(s.grouping.len(), MAX_PEOPLE);
            assert_eq!(s.arrangements.len(), (0..comp.n_entities).filter(|&e| comp.size[e] > 1).count());
        }
    }

    #[test]
    fn rejection_rounds_keep_the_rules_at_every_tightness() {
        let config = CrowdConfig { people_min: 30, people_max: 40, ..CrowdConfig::default() };
        let mut placed = 0;
        for seed in 0..40 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let comp = draw_composition(&config, &mut rng);
            let tight = (seed % 5) as f32 / 4.0;
            let sp = Spacing::at(tight);
            if let Some(l) = try_round(&comp, 1.2, 1.3, sp, &mut rng) {
                assert_eq!(l.n, comp.n_people);
                assert_rules(&l, sp);
                placed += 1;
            }
        }
        assert!(placed > 20, "only {placed} of 40 rounds placed at level D");
    }

    #[test]
    fn impossible_hall_is_refused_not_forced() {
        assert_eq!(hall_for(4.0, 1.5, 2.5), None);
        let (w, d) = hall_for(9.0, 1.6, 2.8).unwrap_or_default();
        assert!((w * d - 9.0).abs() < 1e-4 && d >= 2.8 - 1e-6 && w >= d);
    }

    #[test]
    fn compositions_cover_everyone_once() {
        for seed in 0..200 {
            let config = CrowdConfig { group_size_min: 3, group_size_max: 4, ..CrowdConfig::default() };
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let c = draw_composition(&config, &mut rng);
            let total: usize = c.size[..c.n_entities].iter().sum();
            assert_eq!(total, c.n_people);
            for e in 0..c.n_entities {
                let s = c.size[e];
                assert!(s == 1 || (3..=4).contains(&s), "size {s}");
                assert_eq!(c.arrangement[e].is_some(), s > 1);
            }
        }
    }
}
