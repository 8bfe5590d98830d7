//! The hall: four axis-aligned walls around the crowd.
//!
//! The robot crosses along +x. The hall is the crowd's bounding box (over the whole recording; for a
//! synthetic scene, the floor its people may stand on, so the hall keeps the drawn density) extended by `approach_m` before and after it along x, so the robot starts clear of the crowd and
//! goals may lie beyond it, and by `side_margin_m` on both sides along y: the **navigation width**.
//! With a wide margin ([`WorldConfig::ps`]) the robot may skirt the whole crowd; with a tight one
//! ([`WorldConfig::cpp`], the thesis's narrower CPP setting) the walls hug the outermost people, so
//! it has to pass between groups.

use sang_planner::map::KnownMap;

use super::SimError;

/// How the hall is built around a crowd.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldConfig {
    /// Free floor before and after the crowd along x (start zone and the far goal zone), metres.
    pub approach_m: f32,
    /// Extra width beyond the crowd's bounding box on each side along y, metres (>= 0).
    pub side_margin_m: f32,
    /// The hall is never narrower (along y) than this, metres.
    pub min_width_m: f32,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self::ps()
    }
}

impl WorldConfig {
    /// Poster-session setting: room to go around the crowd.
    pub const fn ps() -> Self {
        Self { approach_m: 2.5, side_margin_m: 1.5, min_width_m: 3.0 }
    }

    /// Cocktail-party setting: the walls leave 0.3 m beside the outermost people's centres, less
    /// than the robot's diameter, so going around is impossible.
    pub const fn cpp() -> Self {
        Self { approach_m: 2.5, side_margin_m: 0.3, min_width_m: 3.0 }
    }

    pub fn validate(&self) -> Result<(), SimError> {
        let ok = |v: f32| v.is_finite() && v >= 0.0;
        if !(ok(self.approach_m) && ok(self.side_margin_m) && ok(self.min_width_m)) {
            return Err(SimError::Config(format!("world margins must be finite and >= 0: {self:?}")));
        }
        if self.approach_m < 1.0 {
            return Err(SimError::Config(format!(
                "approach_m {} leaves no start zone (>= 1 m)",
                self.approach_m
            )));
        }
        Ok(())
    }
}

/// Axis-aligned bounding box `(x_min, y_min, x_max, y_max)`.
pub type Bbox = [f32; 4];

/// The hall's inner wall faces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct World {
    pub x_min: f32,
    pub y_min: f32,
    pub x_max: f32,
    pub y_max: f32,
    /// The crowd's bounding box the hall was built around.
    pub crowd: Bbox,
}

impl World {
    /// A hall with the given inner faces and crowd box.
    pub fn new(x_min: f32, y_min: f32, x_max: f32, y_max: f32, crowd: Bbox) -> Self {
        Self { x_min, y_min, x_max, y_max, crowd }
    }

    /// The hall around a crowd occupying `crowd`.
    pub fn around(crowd: Bbox, config: &WorldConfig) -> Self {
        let [x0, y0, x1, y1] = crowd;
        let mut y_min = y0 - config.side_margin_m;
        let mut y_max = y1 + config.side_margin_m;
        let width = y_max - y_min;
        if width < config.min_width_m {
            let grow = 0.5 * (config.min_width_m - width);
            y_min -= grow;
            y_max += grow;
        }
        Self { x_min: x0 - config.approach_m, y_min, x_max: x1 + config.approach_m, y_max, crowd }
    }

    /// The walls as the robot knows them: the map its observation and route read.
    pub fn map(&self) -> KnownMap {
        KnownMap::new(self.x_min, self.y_min, self.x_max, self.y_max)
    }

    pub fn width(&self) -> f32 {
        self.map().width()
    }

    pub fn depth(&self) -> f32 {
        self.map().depth()
    }

    /// Distance from `(x, y)` to the nearest wall face; negative outside the hall.
    pub fn wall_clearance(&self, x: f32, y: f32) -> f32 {
        self.map().wall_clearance(x, y)
    }

    /// A disc of radius `r` at `(x, y)` touches or crosses a wall.
    pub fn disc_hits_wall(&self, x: f32, y: f32, r: f32) -> bool {
        // NaN counts as a hit.
        self.wall_clearance(x, y).partial_cmp(&r) != Some(core::cmp::Ordering::Greater)
    }

    /// Clamps a disc centre to stay `r` inside the walls.
    pub fn clamp_inside(&self, x: f32, y: f32, r: f32) -> (f32, f32) {
        let cx = if self.x_max - self.x_min > 2.0 * r { x.clamp(self.x_min + r, self.x_max - r) } else { x };
        let cy = if self.y_max - self.y_min > 2.0 * r { y.clamp(self.y_min + r, self.y_max - r) } else { y };
        (cx, cy)
    }
}
